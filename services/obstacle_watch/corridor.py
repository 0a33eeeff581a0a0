"""The robot corridor along the upcoming path, and the first blocking point in it.

Thesis 4.4.1 checks a box of robot width x robot height ahead of the robot, shifted back by the
distance already travelled on the segment, then transforms the local map onto the next
segment (P_n+1 heading to P_n+2: rotation alpha, eq. 4.4; translation d1, eq. 4.5; length d2,
eq. 4.6; eq. 4.7) and checks again, up to the sensor range. Here the same boxes are built once
per frame in the robot frame and every point is expressed in each box's own frame (along s,
across l) — the inverse of moving the cloud, and the same test.

`check` runs as one compiled pass over the points (numba, `cache=True`): about 20 numpy
array operations per box over every point cost several times more at 640x480 than reading each
point once; `check_numpy` is the array version it is tested against.

The first box runs from the robot's own position to the end of its current segment (the robot
aims at that waypoint from where it is, so that is where it will sweep); the following boxes are
the path's segments. Heights were already cut by the projector, so the test here is 2D.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

Pose2 = tuple[float, float, float]  # x, y, theta (map frame, m / rad)


@dataclass(frozen=True)
class Corridor:
    """Boxes in the robot frame: box k starts at `starts[k]`, runs `lengths[k]` along `dirs[k]`
    and is `2 * half_width_m` wide; `offsets[k]` is the path distance from the robot to its
    start and `segments[k]` the index of the path segment it covers."""

    starts: np.ndarray  # [K, 2]
    dirs: np.ndarray  # [K, 2] unit vectors
    lengths: np.ndarray  # [K]
    offsets: np.ndarray  # [K]
    segments: np.ndarray  # [K] int
    half_width_m: float

    @property
    def length_m(self) -> float:
        return float(self.offsets[-1] + self.lengths[-1]) if len(self.lengths) else 0.0


@dataclass(frozen=True)
class Hit:
    """Outcome of one corridor check. `mask` marks the blocking points of the input."""

    blocked: bool
    distance_m: float  # along the path from the robot to the front of the obstacle
    segment: int  # path segment index of that point
    points: int  # blocking points counted (all boxes)
    mask: np.ndarray


def straight(length_m: float, half_width_m: float, segment: int = 0) -> Corridor:
    """One box straight ahead (no path known: the robot can only go where it faces)."""
    return Corridor(
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.array([float(length_m)]),
        np.zeros(1),
        np.array([segment]),
        half_width_m,
    )


def locate(waypoints: np.ndarray, xy: Sequence[float], first: int = 0, window: int = 3) -> int:
    """Index of the segment the robot at `xy` is on: the nearest of segments first..first+window
    (later ones win ties, so a robot standing on a waypoint is on the segment leaving it)."""
    n_seg = len(waypoints) - 1
    if n_seg < 1:
        return 0
    p = np.asarray(xy, dtype=np.float64)
    best, best_d = min(first, n_seg - 1), math.inf
    for k in range(min(first, n_seg - 1), min(n_seg, first + window + 1)):
        a, b = waypoints[k], waypoints[k + 1]
        ab = b - a
        L2 = float(ab @ ab)
        t = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - a) @ ab) / L2))
        d = float(np.hypot(*(a + t * ab - p)))
        if d <= best_d + 1e-9:
            best, best_d = k, d
    return best


def along_path(
    waypoints: np.ndarray, pose: Pose2, segment: int, range_m: float, half_width_m: float
) -> Corridor:
    """Boxes from the robot (map pose) through waypoints segment+1, segment+2, ... up to
    `range_m` of path length, in the robot frame."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    rel = np.asarray(waypoints, dtype=np.float64) - (x, y)
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
    pts = [np.zeros(2)] + [local[k] for k in range(segment + 1, len(local))]
    segs = list(range(segment, len(local) - 1))
    starts, dirs, lengths, offsets, index = [], [], [], [], []
    done = 0.0
    for k in range(len(pts) - 1):
        if done >= range_m:
            break
        d = pts[k + 1] - pts[k]
        L = float(np.hypot(*d))
        if L < 1e-9:
            continue
        starts.append(pts[k])
        dirs.append(d / L)
        lengths.append(min(L, range_m - done))
        offsets.append(done)
        index.append(segs[k])
        done += L
    if not starts:  # at the end of the path: nothing ahead to watch
        return Corridor(
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
            half_width_m,
        )
    return Corridor(
        np.array(starts),
        np.array(dirs),
        np.array(lengths),
        np.array(offsets),
        np.array(index),
        half_width_m,
    )


def check_numpy(
    corridor: Corridor, xy: np.ndarray, min_points: int, depth_window_m: float, bin_m: float = 0.01
) -> Hit:
    """The same as `check`, in numpy array operations: the reference it is tested against.

    Which of the robot-frame points `xy` [N, 2] lie in the corridor, and where is the first
    obstacle: the nearest path distance d such that at least `min_points` blocking points lie
    within [d, d + depth_window_m] (isolated noise points never make an obstacle).

    Distances are binned at `bin_m` for that search (no sort: linear in the points); the
    reported distance is the exact nearest point of the first dense bin."""
    n = len(xy)
    mask = np.zeros(n, dtype=bool)
    if n == 0 or len(corridor.lengths) == 0:
        return Hit(False, 0.0, 0, 0, mask)
    hw = np.float32(corridor.half_width_m)
    x = np.ascontiguousarray(xy[:, 0], dtype=np.float32)
    y = np.ascontiguousarray(xy[:, 1], dtype=np.float32)
    # one bounding box of all boxes first: most points are far from the corridor
    corners = []
    for a, u, L in zip(corridor.starts, corridor.dirs, corridor.lengths, strict=True):
        nrm = np.array([-u[1], u[0]])
        corners += [a + hw * nrm, a - hw * nrm, a + L * u + hw * nrm, a + L * u - hw * nrm]
    cmin, cmax = np.min(corners, axis=0), np.max(corners, axis=0)
    near = np.flatnonzero((x >= cmin[0]) & (x <= cmax[0]) & (y >= cmin[1]) & (y <= cmax[1]))
    if near.size == 0:
        return Hit(False, 0.0, 0, 0, mask)
    px, py = x[near], y[near]
    d_near = np.full(near.size, np.inf, dtype=np.float32)
    s_near = np.zeros(near.size, dtype=np.int64)
    for a, u, L, off, k in zip(
        corridor.starts,
        corridor.dirs,
        corridor.lengths,
        corridor.offsets,
        corridor.segments,
        strict=True,
    ):
        qx, qy = px - np.float32(a[0]), py - np.float32(a[1])
        ux, uy = np.float32(u[0]), np.float32(u[1])
        along = qx * ux + qy * uy
        across = qy * ux - qx * uy
        inside = np.flatnonzero((along >= 0) & (along <= np.float32(L)) & (np.abs(across) <= hw))
        if inside.size == 0:
            continue
        d = along[inside] + np.float32(off)
        better = d < d_near[inside]
        d_near[inside[better]] = d[better]
        s_near[inside[better]] = k
    hit = np.flatnonzero(np.isfinite(d_near))
    mask[near[hit]] = True
    count = int(hit.size)
    if count < min_points or count == 0:
        return Hit(False, 0.0, 0, count, mask)
    d = d_near[hit]
    b = (d / np.float32(bin_m)).astype(np.int64)
    counts = np.bincount(b)
    w = max(1, round(depth_window_m / bin_m))
    cs = np.concatenate([[0], np.cumsum(counts)])
    ahead = cs[np.minimum(np.arange(len(counts)) + w, len(counts))] - cs[:-1]
    dense = np.flatnonzero((counts > 0) & (ahead >= max(1, min_points)))
    if dense.size == 0:
        return Hit(False, 0.0, 0, count, mask)
    in_bin = np.flatnonzero(b == dense[0])
    first = in_bin[np.argmin(d[in_bin])]
    return Hit(True, float(d[first]), int(s_near[hit][first]), count, mask)


def check(
    corridor: Corridor, xy: np.ndarray, min_points: int, depth_window_m: float, bin_m: float = 0.01
) -> Hit:
    """Which of the robot-frame points `xy` [N, 2] lie in the corridor, and where is the first
    obstacle: the nearest path distance d such that at least `min_points` blocking points lie
    within [d, d + depth_window_m] (isolated noise points never make an obstacle).

    Distances are binned at `bin_m` for that search (no sort: linear in the points); the
    reported distance is the exact nearest point of the first dense bin."""
    n = len(xy)
    mask = np.zeros(n, dtype=bool)
    if n == 0 or len(corridor.lengths) == 0:
        return Hit(False, 0.0, 0, 0, mask)
    hw = float(corridor.half_width_m)
    corners = []
    for a, u, L in zip(corridor.starts, corridor.dirs, corridor.lengths, strict=True):
        nrm = np.array([-u[1], u[0]])
        corners += [a + hw * nrm, a - hw * nrm, a + L * u + hw * nrm, a + L * u - hw * nrm]
    cmin, cmax = np.min(corners, axis=0), np.max(corners, axis=0)
    nbins = int(corridor.length_m / bin_m) + 2
    counts = np.zeros(nbins, dtype=np.int64)
    dmin = np.full(nbins, np.inf)
    smin = np.zeros(nbins, dtype=np.int64)
    st = np.ascontiguousarray(corridor.starts, dtype=np.float64)
    di = np.ascontiguousarray(corridor.dirs, dtype=np.float64)
    total = _scan(
        xy[:, 0],
        xy[:, 1],
        st[:, 0].copy(),
        st[:, 1].copy(),
        di[:, 0].copy(),
        di[:, 1].copy(),
        corridor.lengths.astype(np.float64),
        corridor.offsets.astype(np.float64),
        corridor.segments.astype(np.int64),
        hw,
        float(cmin[0]),
        float(cmax[0]),
        float(cmin[1]),
        float(cmax[1]),
        1.0 / bin_m,
        mask,
        counts,
        dmin,
        smin,
    )
    if total < min_points or total == 0:
        return Hit(False, 0.0, 0, int(total), mask)
    w = max(1, round(depth_window_m / bin_m))
    cs = np.concatenate([[0], np.cumsum(counts)])
    ahead = cs[np.minimum(np.arange(nbins) + w, nbins)] - cs[:-1]
    dense = np.flatnonzero((counts > 0) & (ahead >= max(1, min_points)))
    if dense.size == 0:
        return Hit(False, 0.0, 0, int(total), mask)
    b = int(dense[0])
    return Hit(True, float(dmin[b]), int(smin[b]), int(total), mask)


def warm_up() -> None:
    """Load (or compile, on a fresh checkout) the compiled check before the first frame."""
    check(straight(1.0, 0.2), np.zeros((1, 2), dtype=np.float32), 1, 0.3)
    check(straight(1.0, 0.2), np.zeros((1, 2), dtype=np.float64), 1, 0.3)


@njit(cache=True)
def _scan(
    x, y, ax, ay, ux, uy, length, off, seg, hw, x0, x1, y0, y1, inv_bin, mask, counts, dmin, smin
):  # type: ignore[no-untyped-def]
    """Mark points inside any box; histogram their path distance (count, nearest, segment)."""
    total = 0
    nb = counts.size
    for i in range(x.size):
        xi, yi = float(x[i]), float(y[i])
        if xi < x0 or xi > x1 or yi < y0 or yi > y1:
            continue
        best, bs = np.inf, 0
        for k in range(ax.size):
            qx, qy = xi - ax[k], yi - ay[k]
            s = qx * ux[k] + qy * uy[k]
            if s < 0.0 or s > length[k]:
                continue
            if abs(qy * ux[k] - qx * uy[k]) > hw:
                continue
            d = off[k] + s
            if d < best:
                best, bs = d, seg[k]
        if best < np.inf:
            mask[i] = True
            total += 1
            b = min(int(best * inv_bin), nb - 1)
            counts[b] += 1
            if best < dmin[b]:
                dmin[b], smin[b] = best, bs
    return total
