"""Online 2-D SLAM: scan-to-submap matching, keyframes, loop closures and pose-graph
optimisation. Knows nothing of the bus; `update` takes one scan's points and the odometry at
its stamp and returns the corrected pose.

- Tracking: the odometry change since the last scan moves the pose (the prior); the scan is
  matched against the local submap (the last `submap_keyframes` keyframes, as the graph places
  them) within `track_window` of the prior. A weak match (score below `min_track_score`)
  keeps the prior (counted).
- Keyframes: a scan `keyframe_dist_m` or `keyframe_rot_rad` away from the last keyframe
  becomes one: a graph node with a sequential edge from the scan-matched relative pose.
- Loop closures: older keyframes (at least `loop_min_travel_m` back along the path) within
  `loop_radius_m` of a new keyframe are candidates, nearest first; the keyframe is matched
  against a candidate's neighbourhood within `loop_window`, and a score of `loop_min_score` or
  more adds a loop edge. A loop edge triggers an optimisation, at most one per
  `optimise_every_keyframes`; `finish()` runs the last one.
- Each scan is remembered as (keyframe, pose relative to it), so the whole trajectory follows
  every optimisation.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common.messages import RangeScan
from services.mapper.posegraph import PoseGraph, angle_diff, compose, information, relative
from services.mapper.scanmatch import (
    Field,
    Pose,
    Window,
    match,
    transform,
)

TRACK_WINDOW = Window(0.3, math.radians(8), math.radians(0.5), 0.5, 0.3, subcell=True)
LOOP_WINDOW = Window(1.0, math.radians(15), math.radians(0.5))


@dataclass(frozen=True)
class SlamConfig:
    resolution_m: float = 0.05
    sigma_m: float = 0.05  # likelihood field spread
    point_spacing_m: float = 0.05  # scan points thinned to one per cell of this size
    min_points: int = 20  # fewer valid points: the scan is not matched
    keyframe_dist_m: float = 1.0
    keyframe_rot_rad: float = math.radians(30)
    submap_keyframes: int = 10
    submap_scans: int = 3  # the latest scans too: the submap reaches as far as the scan
    track_window: Window = TRACK_WINDOW
    min_track_score: float = 0.3
    loop_radius_m: float = 3.0
    loop_min_travel_m: float = 10.0
    loop_window: Window = LOOP_WINDOW
    loop_min_score: float = 0.6
    loop_neighbours: int = 2  # keyframes either side of a candidate in its submap
    loop_tries: int = 2  # candidates matched per keyframe
    optimise_every_keyframes: int = 3
    edge_sigma_xy_m: float = 0.05
    edge_sigma_theta_rad: float = math.radians(1.0)
    # the loop search and the optimisation are left to the caller's other thread
    # (`take_loop_work`, `find_loops`, `add_loops`, `apply_optimised`), off the update path
    deferred_loops: bool = False


@dataclass
class Keyframe:
    node: int
    points: np.ndarray  # thinned robot-frame points (N x 2, m) for matching
    full: np.ndarray  # every valid robot-frame point in beam order, for the occupancy grid
    travel_m: float  # path length at this keyframe
    t_s: float
    # the occupancy grid's hits and clear ends (`grid_rays`, set by the caller when the scan
    # made a keyframe; None: `full` for both)
    grid: tuple[np.ndarray, np.ndarray] | None = None

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.grid if self.grid is not None else (self.full, self.full)


@dataclass
class LoopWork:
    """New keyframes to search loops for, with every keyframe's pose when it was taken."""

    keyframes: list[int]
    poses: list[Pose]


@dataclass
class SlamStats:
    scans: int = 0
    scans_unmatched: int = 0  # too few points
    weak_matches: int = 0  # prior kept
    loop_tries: int = 0
    update_ms: list[float] = field(default_factory=list)


def scan_points(scan: RangeScan, max_range_m: float | None = None) -> np.ndarray:
    """Robot-frame points (N x 2, m) of a scan's valid returns (NaN, out of range dropped)."""
    r = np.asarray(scan["ranges_m"], dtype=np.float64)
    hi = scan["range_max_m"] if max_range_m is None else min(max_range_m, scan["range_max_m"])
    ok = np.isfinite(r) & (r > max(scan["range_min_m"], 0.0)) & (r <= hi)
    return _beam_points(scan, np.where(ok, r, np.nan))


def _beam_points(scan: RangeScan, rng: np.ndarray) -> np.ndarray:
    """Robot-frame points (N x 2, m) at the finite ranges `rng` (m, one per beam of `scan`)."""
    a = scan["angle_min"] + scan["angle_increment"] * np.arange(rng.size)
    ok = np.isfinite(rng)
    fwd = float(scan.get("origin_forward_m", 0.0))
    return np.column_stack([fwd + rng[ok] * np.cos(a[ok]), rng[ok] * np.sin(a[ok])])


def grid_rays(scan: RangeScan, max_range_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(hits, clear ends) of a scan for the occupancy grid, robot frame, N x 2 m each.

    Hits: the band's returns and the nearest obstacle to robot height (`obstacle_m`). Each
    beam clears to its nearest of those, or, with neither, to where the floor was last seen
    (`floor_m`, capped at the range limit): so a low box the band passes over is not cleared
    and a wall beyond the depth range still leaves the floor before it free. A beam with no
    floor range clears nothing: the floor just past the blind range was not seen, so
    something may stand nearer than the depth range. A scan without those fields (an older
    recording, a CARMEN log) gives its returns for both."""
    r = np.asarray(scan["ranges_m"], dtype=np.float64)
    hi = scan["range_max_m"] if max_range_m is None else min(max_range_m, scan["range_max_m"])
    lo = max(scan["range_min_m"], 0.0)

    def field_of(name: str) -> np.ndarray:
        v = scan.get(name)
        if v is None:
            return np.full(r.size, np.nan)
        f = np.asarray(v, dtype=np.float64)
        if f.shape != r.shape:
            raise ValueError(f"{name} has {f.size} beams, ranges_m {r.size}")
        return f

    def valid(x: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(x) & (x > lo) & (x <= hi), x, np.nan)

    band, obstacle = valid(r), valid(field_of("obstacle_m"))
    floor = field_of("floor_m")
    with np.errstate(invalid="ignore"):
        floor = np.where(np.isfinite(floor) & (floor > lo), np.minimum(floor, hi), np.nan)
    end = np.fmin(band, obstacle)
    end = np.where(np.isnan(end), floor, end)
    if "floor_m" in scan:  # no floor seen near: something may stand in the blind range
        end = np.where(np.isnan(floor), np.nan, end)
    hits = np.concatenate([_beam_points(scan, band), _beam_points(scan, obstacle)])
    return hits, _beam_points(scan, end)


def thin(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """One point (the mean) per square cell of `spacing_m`."""
    if len(points) == 0:
        return points
    cells = np.floor(points / spacing_m).astype(np.int64)
    _, inv, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    out = np.empty((len(counts), 2))
    out[:, 0] = np.bincount(inv, points[:, 0]) / counts
    out[:, 1] = np.bincount(inv, points[:, 1]) / counts
    return out


class Slam:
    def __init__(self, cfg: SlamConfig | None = None) -> None:
        self.cfg = cfg or SlamConfig()
        self.graph = PoseGraph()
        self.keyframes: list[Keyframe] = []
        self.stats = SlamStats()
        self.pose: Pose = (0.0, 0.0, 0.0)
        self._odom: Pose | None = None
        self._travel_m = 0.0
        self._submap: Field | None = None
        self._scans: list[tuple[float, int, Pose]] = []  # (t s, keyframe, pose in its frame)
        self._early: list[tuple[float, Pose]] = []  # scans before the first keyframe (map frame)
        self._recent: deque[np.ndarray] = deque(maxlen=self.cfg.submap_scans)  # world points
        self._pending_loops = 0
        self._last_opt_kf = 0
        self._unchecked: list[int] = []  # keyframes whose loop search is deferred
        self._info = information(self.cfg.edge_sigma_xy_m, self.cfg.edge_sigma_theta_rad)

    def update(self, t_s: float, points: np.ndarray, odom: Pose) -> Pose:
        """Add one scan (robot-frame points, m) with the odometry pose at its stamp; returns
        the corrected pose in the map frame (the first odometry pose's frame)."""
        t0 = time.perf_counter()
        cfg = self.cfg
        self.stats.scans += 1
        pts = thin(np.asarray(points, dtype=np.float64).reshape(-1, 2), cfg.point_spacing_m)
        if self._odom is None:
            self.pose = odom
        else:
            prior = compose(self.pose, relative(self._odom, odom))  # odometry's motion
            pose = prior
            if cfg.min_track_score > 1.0:  # no score reaches it: tracking by odometry only
                pass
            elif len(pts) < cfg.min_points or self._submap is None:
                self.stats.scans_unmatched += 1
            else:
                m = match(self._submap, pts, prior, cfg.track_window)
                if m.score >= cfg.min_track_score:
                    pose = m.pose
                else:
                    self.stats.weak_matches += 1
            self._travel_m += math.hypot(pose[0] - self.pose[0], pose[1] - self.pose[1])
            self.pose = pose
        self._odom = odom
        if len(pts) >= cfg.min_points and cfg.submap_scans:
            self._recent.append(transform(np.asarray(points, dtype=np.float64), self.pose))
        if self._is_keyframe(len(pts)):
            self._add_keyframe(t_s, pts, np.asarray(points, dtype=np.float64).reshape(-1, 2))
        elif self._recent and self.keyframes:
            self._rebuild_submap()
        kf = len(self.keyframes) - 1
        if kf < 0:
            self._early.append((t_s, self.pose))
        else:
            if self._early:  # kept until there is a keyframe to hang them on
                first = self.graph.pose(0)
                self._scans += [(t, 0, relative(first, p)) for t, p in self._early]
                self._early.clear()
            self._scans.append((t_s, kf, relative(self.graph.pose(kf), self.pose)))
        self.stats.update_ms.append((time.perf_counter() - t0) * 1e3)
        return self.pose

    def finish(self) -> None:
        """Optimise once more if loop edges arrived since the last optimisation."""
        if self._pending_loops:
            self._optimise()

    def trajectory(self) -> np.ndarray:
        """Every scan's pose after the latest optimisation: rows of t s, x m, y m, theta rad."""
        poses = self.graph.poses()
        rows = [(t, *compose(poses[kf], rel)) for t, kf, rel in self._scans]
        rows += [(t, *p) for t, p in self._early]  # no keyframe yet: as tracked
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4)

    def keyframe_poses(self) -> list[Pose]:
        return self.graph.poses()

    def _is_keyframe(self, n_points: int) -> bool:
        if n_points < self.cfg.min_points:
            return False
        if not self.keyframes:
            return True
        last = self.graph.pose(len(self.keyframes) - 1)
        return (
            math.hypot(self.pose[0] - last[0], self.pose[1] - last[1]) >= self.cfg.keyframe_dist_m
            or angle_diff(self.pose[2], last[2]) >= self.cfg.keyframe_rot_rad
        )

    def _add_keyframe(self, t_s: float, pts: np.ndarray, full: np.ndarray) -> None:
        node = self.graph.add_node(self.pose)
        if node > 0:
            prev = self.graph.pose(node - 1)
            self.graph.add_edge(node, node - 1, relative(prev, self.pose), self._info, loop=False)
        kf = Keyframe(node, pts, full, self._travel_m, t_s)
        self.keyframes.append(kf)
        if self.cfg.deferred_loops:
            self._unchecked.append(node)
        elif self._close_loops(node) and self._optimise_due():
            self._optimise()
        self._rebuild_submap()

    def _optimise_due(self) -> bool:
        return len(self.keyframes) - 1 - self._last_opt_kf >= self.cfg.optimise_every_keyframes

    def _close_loops(self, k: int) -> bool:
        found = self._match_loop(k, self.graph.poses())
        if found is not None:
            self.add_loops([found])
        return found is not None

    # ---- deferred loop closing: the caller holds its lock for all but `find_loops` ---------
    def take_loop_work(self) -> LoopWork | None:
        """The keyframes added since the last call, or None."""
        if not self._unchecked:
            return None
        work = LoopWork(self._unchecked, self.graph.poses())
        self._unchecked = []
        return work

    def find_loops(self, work: LoopWork) -> list[tuple[int, int, Pose]]:
        """Loop edges (keyframe, candidate, keyframe's matched pose) for `work`; reads only
        keyframes (never changed once added) and the work's poses, so needs no lock."""
        out = []
        for k in work.keyframes:
            found = self._match_loop(k, work.poses)
            if found is not None:
                out.append(found)
        return out

    def add_loops(self, found: list[tuple[int, int, Pose]]) -> bool:
        """Add the loop edges; True when an optimisation is due."""
        poses = self.graph.poses()
        for k, j, pose in found:
            self.graph.add_edge(k, j, relative(poses[j], pose), self._info, loop=True)
            self._pending_loops += 1
        return self._pending_loops > 0 and self._optimise_due()

    def loops_pending(self) -> bool:
        return self._pending_loops > 0

    def apply_optimised(self, poses: list[Pose]) -> None:
        """Take the optimised poses of the first len(poses) keyframes; keyframes added while
        the optimisation ran follow the last of them rigidly, as does the current pose."""
        n = len(poses)
        last_before = self.graph.pose(n - 1)
        for i in range(n, len(self.keyframes)):
            self.graph.set_pose(i, compose(poses[-1], relative(last_before, self.graph.pose(i))))
        for i, p in enumerate(poses):
            self.graph.set_pose(i, p)
        self.pose = compose(poses[-1], relative(last_before, self.pose))
        self._pending_loops = 0
        self._last_opt_kf = n - 1
        self._recent.clear()  # placed before the correction
        self._rebuild_submap()

    def _match_loop(self, k: int, poses: list[Pose]) -> tuple[int, int, Pose] | None:
        cfg = self.cfg
        here = poses[k]
        travel = self.keyframes[k].travel_m
        cands = [
            (math.hypot(p[0] - here[0], p[1] - here[1]), j)
            for j, p in enumerate(poses[:k])
            if travel - self.keyframes[j].travel_m >= cfg.loop_min_travel_m
        ]
        cands = sorted(c for c in cands if c[0] <= cfg.loop_radius_m)[: cfg.loop_tries]
        for _, j in cands:
            self.stats.loop_tries += 1
            near = [
                i
                for i in range(j - cfg.loop_neighbours, j + cfg.loop_neighbours + 1)
                if 0 <= i < k and travel - self.keyframes[i].travel_m >= cfg.loop_min_travel_m
            ]
            world = np.concatenate([transform(self.keyframes[i].points, poses[i]) for i in near])
            outlines = [transform(self.keyframes[i].full, poses[i]) for i in near]
            fld = Field(
                world, cfg.resolution_m, cfg.sigma_m, cfg.loop_window.xy_m + 0.5, outlines=outlines
            )
            m = match(fld, self.keyframes[k].points, here, cfg.loop_window, 10)
            if m.score >= cfg.loop_min_score:
                return k, j, m.pose
        return None

    def _optimise(self) -> None:
        last = len(self.keyframes) - 1
        before = self.graph.pose(last)
        self.graph.optimise()
        self.pose = compose(self.graph.pose(last), relative(before, self.pose))
        self._pending_loops = 0
        self._last_opt_kf = last
        self._recent.clear()  # placed before the correction

    def _rebuild_submap(self) -> None:
        cfg = self.cfg
        if cfg.min_track_score > 1.0:  # nothing is matched against it
            return
        recent = range(max(0, len(self.keyframes) - cfg.submap_keyframes), len(self.keyframes))
        poses = [self.graph.pose(i) for i in recent]
        world = np.concatenate(
            [transform(self.keyframes[i].points, p) for i, p in zip(recent, poses, strict=True)]
        )
        outlines = [
            transform(self.keyframes[i].full, p) for i, p in zip(recent, poses, strict=True)
        ] + list(self._recent)
        self._submap = Field(
            world,
            cfg.resolution_m,
            cfg.sigma_m,
            cfg.track_window.xy_m + 1.0,
            outlines=outlines,
        )
