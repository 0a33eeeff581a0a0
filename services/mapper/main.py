"""`serve`: the mapper service, online SLAM on the bus.

Inputs: `kinbot/<robot>/scan` (RangeScan), `kinbot/<robot>/odom` (Odometry).
Outputs: `kinbot/<robot>/pose` (PoseEstimate, mode `slam`, the map frame being the first
odometry pose's) and a queryable answering the latest; the growing grid as the site's map:
queryable `kinbot/site/<site>/map` (MapRequest -> Map), `kinbot/site/<site>/map/version`
(MapVersion) on every rebuild; queryable `kinbot/site/<site>/map/patch` (MapPatch ->
PatchReply): the obstacle watch's static obstacles, burnt into every later grid.

Threads (zenoh callbacks only store the message and wake one):
- tracking: the latest scan, once odometry at or after its stamp has come (an older scan
  still waiting is dropped and counted), goes through `Slam.update`; between scans each new
  odometry reading moves the last corrected pose by the odometry's motion, so the pose stays
  as fresh as the odometry;
- loops: every `loop_period_s` the keyframes added since are matched against older ones and,
  when a loop edge is due, a copy of the pose graph is optimised; only taking the work and
  applying the result hold the lock the tracking holds;
- map: every `map_period_s`, when keyframes were added or moved, the occupancy grid is rebuilt
  from every keyframe's scan at its current pose and announced as a new version.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import multiprocessing
import threading
import time
from collections import deque
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from common import schemas
from common.bus import Publisher
from common.config import require_positive
from common.geometry import wrap_angle
from common.gridmap import GridMap
from common.mapreply import map_reply
from common.messages import (
    Map,
    MapPatch,
    MapRequest,
    MapVersion,
    Odometry,
    PatchReply,
    PoseEstimate,
    RangeScan,
)
from common.service import Context
from common.waiting import Deadline

from .occupancy import occupancy_grid
from .patches import PatchRefused, burn, patch_geometry
from .posegraph import compose, relative, solve
from .scanmatch import Pose
from .slam import TRACK_WINDOW, Slam, SlamConfig, grid_rays, scan_points

# reported with every pose: a scan-matched pose is good to a few cm and about a degree
IDLE_LOOP_PERIODS = 4  # loop periods without a keyframe: waiting loop edges are optimised
POSE_COV = (0.03**2, 0.0, 0.0, 0.0, 0.03**2, 0.0, 0.0, 0.0, math.radians(1.5) ** 2)


@dataclass(frozen=True)
class MapperConfig:
    """The `mapper:` block of deploy/params.yaml."""

    site: str = "lab"
    max_range_m: float = 5.5  # returns beyond are not used (the Kinect's useful range)
    resolution_m: float = 0.05  # grid cell
    # keyframes are the map's scans too: a look-around turn makes one every keyframe_rot_deg
    # (at 45 degrees the grid kept only narrow wedges of each 57 degree scan round the start);
    # the optimisation's time grows with the square of the keyframes (Open3D's dense Hessian)
    keyframe_dist_m: float = 0.5
    keyframe_rot_deg: float = 20.0
    optimise_every_keyframes: int = 10
    # loop closures: off on the simulated robot, where the 57 degree laser's matches against
    # older keyframes were wrong often enough to make things worse (a 9-minute exploration:
    # ATE 0.35-0.58 m with loops at scores >= 0.6 or 0.8, 0.09 m without, 0.044 m for the
    # wheel odometry alone)
    loops: bool = False
    loop_min_score: float = 0.6
    # how far scan matching may move a pose from the odometry's motion (sd of the prior): the
    # 57 degree laser from depth alone slid along corridors with the offline 0.5 m / 0.3 rad
    # (0.8 m ATE on a 5 m drive where the simulator's wheel odometry erred by 4 mm)
    prior_sd_xy_m: float = 0.05
    prior_sd_theta_deg: float = 2.0
    # a match's correction is kept only along the directions its scan pins down (scanmatch.py's
    # `observable`): the 57 degree laser sees a corridor's side walls and nothing of where along
    # it the robot is. On a recorded 9 m drive of the virtual Kinect (bench_slam): ATE 0.026 m
    # against 0.058 m with all of each match, and 0.066 m for the drifting odometry
    min_curvature_ratio: float = 0.1
    # scan matching in tracking: off on the simulated robot, whose wheel odometry beat every
    # matching setting tried on a recorded 9-minute exploration (ATE 0.044 m; matching with a
    # 2 degree prior 0.248 m, with 0.5 degrees 0.079 m): the match's small bias on a 57 degree
    # scan adds up over the keyframes of each look-around turn. Without it keyframes are placed
    # by the odometry alone
    match_scans: bool = False
    map_period_s: float = 1.0  # the grid is rebuilt at most this often
    # unknown cells this close to the robot's path are free: it was there (room to turn in
    # place: its footprint's far corner is 0.361 m from the centre)
    footprint_m: float = 0.37
    loop_period_s: float = 0.5  # the loop search runs this often
    odom_keep: int = 256  # odometry readings kept to interpolate a scan's stamp in

    def __post_init__(self) -> None:
        require_positive(
            self,
            "max_range_m",
            "resolution_m",
            "map_period_s",
            "loop_period_s",
            "prior_sd_xy_m",
            "prior_sd_theta_deg",
        )
        if not 0.0 <= self.min_curvature_ratio < 1.0:
            raise ValueError(
                f"min_curvature_ratio must be in [0, 1), got {self.min_curvature_ratio}"
            )
        if self.odom_keep < 2:
            raise ValueError(f"odom_keep must be >= 2, got {self.odom_keep}")

    def slam(self) -> SlamConfig:
        return SlamConfig(
            resolution_m=self.resolution_m,
            keyframe_dist_m=self.keyframe_dist_m,
            keyframe_rot_rad=math.radians(self.keyframe_rot_deg),
            track_window=dataclasses.replace(
                TRACK_WINDOW,
                prior_sd_xy_m=self.prior_sd_xy_m,
                prior_sd_theta_rad=math.radians(self.prior_sd_theta_deg),
                min_curvature_ratio=self.min_curvature_ratio,
            ),
            optimise_every_keyframes=self.optimise_every_keyframes,
            loop_min_score=self.loop_min_score,
            min_track_score=0.3 if self.match_scans else math.inf,
            deferred_loops=True,
        )


def odom_at(stamps: list[int], poses: list[Pose], t_ns: int) -> Pose | None:
    """The odometry pose at `t_ns`, interpolated between the readings around it; None when
    `t_ns` is outside the readings."""
    i = bisect.bisect_left(stamps, t_ns)
    if i >= len(stamps) or (i == 0 and stamps[0] != t_ns):
        return None
    if stamps[i] == t_ns:
        return poses[i]
    a, b = poses[i - 1], poses[i]
    f = (t_ns - stamps[i - 1]) / (stamps[i] - stamps[i - 1])
    dth = float(wrap_angle(b[2] - a[2]))
    return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), float(wrap_angle(a[2] + f * dth)))


class MapperNode:
    def __init__(self, cfg: MapperConfig, ctx: Context, solver: Executor | None = None) -> None:
        """`solver`: where the pose graph is optimised (a process of its own in the service;
        None: on the calling thread)."""
        self.cfg, self.ctx, self.bus = cfg, ctx, ctx.bus
        self.solver = solver
        self.slam = Slam(cfg.slam())
        self.lock = threading.Lock()  # guards slam and everything below
        self.wake = threading.Condition(self.lock)
        self.odom: deque[tuple[int, Pose]] = deque(maxlen=cfg.odom_keep)
        self.scan: RangeScan | None = None  # the latest scan not yet tracked
        self.scan_odom: Pose | None = None  # odometry at the last tracked scan
        self.pose: PoseEstimate | None = None
        self.posed_ns = 0  # the latest odometry reading the pose has taken in
        self.revision = 0  # keyframes added or moved
        self.grid: GridMap | None = None
        self.patches: list[tuple[bool, np.ndarray]] = []
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "scans",
                "scans_dropped",
                "scans_tracked",
                "scans_no_odom",
                "odom",
                "poses",
                "loop_edges",
                "optimisations",
                "maps",
                "patches",
            ),
            0,
        )
        self.ms: dict[str, float] = {"optimise_last": 0.0, "optimise_max": 0.0, "map_last": 0.0}
        self._empty = schemas.get("MapPatch").validate({})  # what a request with no field is
        site = f"kinbot/site/{cfg.site}"
        self.pose_pub: Publisher[PoseEstimate] = self.bus.publisher(
            self.bus.key("pose"), "PoseEstimate"
        )
        self.version_pub: Publisher[MapVersion] = self.bus.publisher(
            f"{site}/map/version", "MapVersion"
        )
        self.bus.subscribe(self.bus.key("scan"), "RangeScan", self.on_scan)
        self.bus.subscribe(self.bus.key("odom"), "Odometry", self.on_odom)
        self.bus.queryable(self.bus.key("pose"), "PoseEstimate", self.on_pose_query)
        self.bus.queryable(f"{site}/map", "Map", self.on_map, request_schema="MapRequest")
        self.bus.queryable(
            f"{site}/map/patch", "PatchReply", self.on_patch, request_schema="MapPatch"
        )

    # ---- callbacks ---------------------------------------------------------------------------
    def on_scan(self, msg: RangeScan, _key: str) -> None:
        with self.wake:
            self.counts["scans"] += 1
            if self.scan is not None:
                self.counts["scans_dropped"] += 1
            self.scan = msg
            self.wake.notify_all()

    def on_odom(self, msg: Odometry, _key: str) -> None:
        with self.wake:
            self.counts["odom"] += 1
            if self.odom and msg["stamp_ns"] <= self.odom[-1][0]:
                return  # out of order: interpolation needs rising stamps
            self.odom.append((int(msg["stamp_ns"]), (msg["x"], msg["y"], msg["theta"])))
            self.wake.notify_all()

    def on_pose_query(self, _req: Any, _key: str, _params: dict[str, str]) -> PoseEstimate | None:
        with self.lock:
            return self.pose  # none yet: no reply

    def on_map(self, req: MapRequest | None, _key: str, _params: dict[str, str]) -> Map | None:
        assert req is not None
        with self.lock:
            grid = self.grid
        return None if grid is None else map_reply(grid, self.cfg.site, req)

    def on_patch(self, req: MapPatch | None, _key: str, _params: dict[str, str]) -> PatchReply:
        with self.lock:
            version = self.grid.version if self.grid is not None else 0
        if not req or req == self._empty:  # a readiness probe
            return _patch_reply(False, version, "EMPTY", "the request holds no patch")
        try:
            geom = patch_geometry(req)
        except PatchRefused as e:
            return _patch_reply(False, version, e.code, str(e))
        with self.lock:
            self.patches.append(geom)
            self.counts["patches"] += 1
            grid = self.grid
        if grid is None:
            return _patch_reply(True, 0, "OK", "")
        new = GridMap(grid.occ.copy(), grid.resolution_m, grid.origin_xy_m, grid.version + 1)
        burn(new, [geom])
        self._publish_grid(new, f"patch from {req.get('robot', '')}: {req.get('reason', '')}")
        return _patch_reply(True, new.version, "OK", "")

    # ---- tracking ----------------------------------------------------------------------------
    def tracker(self) -> None:
        while self.ctx.running():
            with self.wake:
                self.wake.wait_for(
                    lambda: self._scan_ready() or self._new_odom() or self.ctx.stop.is_set(),
                    timeout=0.5,
                )
                if self._scan_ready():
                    self._track()
                elif self._new_odom():
                    self._follow_odom()
                else:
                    continue
                self.posed_ns = self.odom[-1][0]
                pose = self.pose
            if pose is not None:
                self.pose_pub.put(pose)

    def _scan_ready(self) -> bool:
        return (
            self.scan is not None and bool(self.odom) and self.odom[-1][0] >= self.scan["stamp_ns"]
        )

    def _new_odom(self) -> bool:
        return bool(self.odom) and self.odom[-1][0] > self.posed_ns and self.scan_odom is not None

    def _track(self) -> None:
        """Slam.update on the waiting scan (under the lock)."""
        scan, self.scan = self.scan, None
        assert scan is not None
        stamps = [t for t, _ in self.odom]
        odom = odom_at(stamps, [p for _, p in self.odom], scan["stamp_ns"])
        if odom is None:
            self.counts["scans_no_odom"] += 1  # older than every reading kept
            return
        try:
            pts = scan_points(scan, self.cfg.max_range_m)
            rays = grid_rays(scan, self.cfg.max_range_m)
        except (ValueError, TypeError, KeyError) as e:  # a scan the schema let through oddly
            self.bus.counters.error("mapper scan", e)
            return
        keyframes = len(self.slam.keyframes)
        pose = self.slam.update(scan["stamp_ns"] / 1e9, pts, odom)
        if len(self.slam.keyframes) != keyframes:
            self.slam.keyframes[-1].grid = rays
            self.revision += 1
        self.counts["scans_tracked"] += 1
        self.scan_odom = odom
        self._set_pose(pose, int(scan["stamp_ns"]))

    def _follow_odom(self) -> None:
        """Move the last corrected pose by the odometry's motion since its scan."""
        assert self.scan_odom is not None
        t, now = self.odom[-1]
        self._set_pose(compose(self.slam.pose, relative(self.scan_odom, now)), t)

    def _set_pose(self, pose: Pose, stamp_ns: int) -> None:
        self.counts["poses"] += 1
        self.pose = {
            "stamp_ns": stamp_ns,
            "x": float(pose[0]),
            "y": float(pose[1]),
            "theta": float(pose[2]),
            "cov": list(POSE_COV),
            "converged": True,
            "confidence": 1.0,
            "particles": 0,
            "mode": "slam",
        }

    # ---- loop closing ------------------------------------------------------------------------
    def looper(self) -> None:
        idle, keyframes = 0, 0
        while not self.ctx.wait(self.cfg.loop_period_s):
            with self.lock:
                idle = idle + 1 if len(self.slam.keyframes) == keyframes else 0
                keyframes = len(self.slam.keyframes)
            try:
                # loop edges waiting for optimise_every_keyframes are optimised anyway once
                # no keyframe came for a few periods (the robot stands: turning, done)
                self.close_loops(force=idle >= IDLE_LOOP_PERIODS)
            except Exception as e:  # noqa: BLE001 - one failed search must not end the thread
                self.bus.counters.error("mapper loop closing", e)

    def close_loops(self, force: bool = False) -> None:
        """Search loops for the keyframes added since the last call; optimise when an
        optimisation is due, or (`force`) whenever loop edges wait for one."""
        with self.lock:
            work = self.slam.take_loop_work()
        found = self.slam.find_loops(work) if work is not None and self.cfg.loops else []
        with self.lock:
            due = self.slam.add_loops(found) or (force and self.slam.loops_pending())
            self.counts["loop_edges"] += len(found)
            snap = self.slam.graph.snapshot() if due else None
        if snap is None:
            return
        poses, ms = self.solver.submit(solve, snap).result() if self.solver else solve(snap)
        with self.lock:
            self.slam.apply_optimised(poses)
            self.revision += 1
            self.counts["optimisations"] += 1
            self.ms["optimise_last"] = ms
            self.ms["optimise_max"] = max(self.ms["optimise_max"], ms)

    # ---- map ---------------------------------------------------------------------------------
    def mapping(self) -> None:
        built = -1
        while not self.ctx.wait(self.cfg.map_period_s):
            with self.lock:
                revision = self.revision
            if revision == built:
                continue
            try:
                grid = self.build_map()
            except Exception as e:  # noqa: BLE001 - the next rebuild may succeed
                self.bus.counters.error("mapper grid", e)
                continue
            built = revision
            if grid is not None:
                self.ctx.ready()  # a pose and a map to serve

    def build_map(self) -> GridMap | None:
        """Rebuild the grid from every keyframe at its current pose, burn the patches in, serve
        and announce it as the next version; None before the first keyframe."""
        with self.lock:
            if not self.slam.keyframes:
                return None
            poses = self.slam.keyframe_poses()
            scans = [(p, *kf.rays()) for p, kf in zip(poses, self.slam.keyframes, strict=False)]
            path = self.slam.trajectory()[:, 1:3]
            patches = list(self.patches)
            version = (self.grid.version if self.grid is not None else 0) + 1
        t0 = time.perf_counter()
        g = occupancy_grid(
            scans, self.cfg.resolution_m, footprint_m=self.cfg.footprint_m, path=path
        )
        grid = GridMap(g.occ, g.resolution_m, g.origin_xy_m, version)
        burn(grid, patches)
        self.ms["map_last"] = (time.perf_counter() - t0) * 1e3
        self._publish_grid(grid, f"{len(scans)} keyframes")
        return grid

    def _publish_grid(self, grid: GridMap, reason: str) -> None:
        with self.lock:
            if self.grid is not None and grid.version <= self.grid.version:
                grid.version = self.grid.version + 1  # a patch came in between
            self.grid = grid
            self.counts["maps"] += 1
        self.version_pub.put(
            {
                "stamp_ns": time.time_ns(),
                "site": self.cfg.site,
                "version": grid.version,
                "reason": reason,
            }
        )

    def stats(self) -> dict[str, Any]:
        with self.lock:
            out: dict[str, Any] = dict(self.counts)
            out.update({f"{k}_ms": v for k, v in self.ms.items()})
            upd = self.slam.stats.update_ms[-500:]
            out["keyframes"] = len(self.slam.keyframes)
            out["weak_matches"] = self.slam.stats.weak_matches
            out["map_version"] = self.grid.version if self.grid is not None else 0
        out["update_ms_mean"] = float(np.mean(upd)) if upd else 0.0
        out["update_ms_p95"] = float(np.percentile(upd, 95)) if upd else 0.0
        return out


def _patch_reply(ok: bool, version: int, code: str, reason: str) -> PatchReply:
    return {
        "stamp_ns": time.time_ns(),
        "ok": ok,
        "version": version,
        "code": code,
        "reason": reason,
    }


def run(cfg: MapperConfig, ctx: Context) -> None:
    # a fresh interpreter (spawn): no zenoh session or thread is forked into it
    solver = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    try:
        serve(cfg, ctx, solver)
    finally:
        solver.shutdown(wait=False, cancel_futures=True)


def serve(cfg: MapperConfig, ctx: Context, solver: Executor) -> None:
    node = MapperNode(cfg, ctx, solver)
    ctx.extra_stats = node.stats
    ctx.waiting_for(f"a scan on {ctx.bus.key('scan')} and odometry on {ctx.bus.key('odom')}")
    threads = [
        threading.Thread(target=node.tracker, name="mapper-track", daemon=True),
        threading.Thread(target=node.looper, name="mapper-loops", daemon=True),
        threading.Thread(target=node.mapping, name="mapper-map", daemon=True),
    ]
    for t in threads:
        t.start()
    ctx.log.info(
        "mapping site %s (range %.1f m, grid %.2f m)", cfg.site, cfg.max_range_m, cfg.resolution_m
    )
    ctx.wait()
    with node.wake:
        node.wake.notify_all()
    deadline = Deadline(1.2)  # an optimisation in flight ends on its own: the threads are daemons
    for t in threads:
        t.join(deadline.remaining())
