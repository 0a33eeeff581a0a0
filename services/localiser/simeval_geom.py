"""Geometry and scoring for the simulator evaluation of the localiser (no bus, no processes).

Frames: the simulator's truth is in the world frame; the localiser works in the map frame of a
map built from the simulator's raw scan, which is the world moved by the scan's random rigid
transform and then by the map pipeline's floor alignment. `WorldToMap` is that composition,
reduced to the floor plane.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from common.gridmap import FREE, OCCUPIED, GridMap


def wrap(a: float) -> float:
    return math.remainder(a, math.tau)


@dataclass(frozen=True)
class WorldToMap:
    """Rigid 2D transform from the simulator's world frame to the built map's frame."""

    yaw: float  # rad
    tx: float  # m
    ty: float

    @classmethod
    def from_matrix(cls, t: np.ndarray, where: str = "transform") -> WorldToMap:
        """From a 4x4 world -> map matrix whose rotation keeps the floor horizontal."""
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise ValueError(f"{where}: need a finite 4x4 matrix, got shape {t.shape}")
        if abs(t[2, 2]) < 0.999:  # world up must map to map up, or the floor is tilted
            raise ValueError(f"{where}: world z is not the map's z (r22 = {t[2, 2]:.4f})")
        return cls(math.atan2(t[1, 0], t[0, 0]), float(t[0, 3]), float(t[1, 3]))

    @classmethod
    def from_files(cls, map_dir: Path, scan_json: Path) -> WorldToMap:
        """From the map folder's `meta.json` (scan -> map) and the scan sidecar (world -> scan)."""
        try:
            scan_to_map = np.array(json.loads((map_dir / "meta.json").read_text())["transform"])
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"{map_dir / 'meta.json'}: no usable 'transform' ({e})") from None
        try:
            world_to_scan = np.array(json.loads(scan_json.read_text())["transform"])
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"{scan_json}: no usable 'transform' ({e})") from None
        return cls.from_matrix(scan_to_map @ world_to_scan, f"{map_dir} with {scan_json}")

    def to_map(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * x - s * y + self.tx, s * x + c * y + self.ty, wrap(theta + self.yaw)

    def to_world(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.tx, y - self.ty
        return c * dx + s * dy, -s * dx + c * dy, wrap(theta - self.yaw)


def sample_poses(
    truth_map: GridMap, n: int, rng: np.random.Generator
) -> list[tuple[float, float, float]]:
    """`n` poses uniform over the FREE cells of `truth_map` (world frame), uniform heading."""
    iy, ix = np.nonzero(truth_map.occ == FREE)
    if iy.size == 0:
        raise ValueError("ground-truth map has no free cell to start from")
    res = truth_map.resolution_m
    ox, oy = truth_map.origin_xy_m
    out = []
    for _ in range(n):  # one pose at a time: the first k of n poses are the k poses of seed
        k = int(rng.integers(0, iy.size))
        u, v = rng.random(2)
        out.append(
            (
                float(ox + (ix[k] + u) * res),
                float(oy + (iy[k] + v) * res),
                float(rng.uniform(-math.pi, math.pi)),
            )
        )
    return out


def drive_layer(grid: GridMap, robot_radius_m: float = 0.27, margin_m: float = 0.05) -> np.ndarray:
    """Where the robot's centre may drive on a built map: farther than `robot_radius_m` -
    `margin_m` from every OCCUPIED cell. UNKNOWN counts as free here (a built map leaves unseen
    floor grey near furniture and walls, where the robot may well stand), walls do not."""
    occupied = grid.occ == OCCUPIED
    if not occupied.any():
        return np.ones(grid.shape, bool)
    dist_m = ndimage.distance_transform_edt(~occupied) * grid.resolution_m
    return np.asarray(dist_m > robot_radius_m - margin_m)


def free_run_m(
    free: np.ndarray, grid: GridMap, x: float, y: float, heading: float, max_m: float
) -> float:
    """How far the robot's centre can go from (x, y) along `heading` staying in `free`
    (a bool layer of `grid`, row 0 = lowest y), up to `max_m`."""
    step = grid.resolution_m / 2
    res = grid.resolution_m
    ox, oy = grid.origin_xy_m
    h, w = free.shape
    d = 0.0
    c, s = math.cos(heading), math.sin(heading)
    while d < max_m:
        nd = d + step
        i = math.floor((x + c * nd - ox) / res)
        j = math.floor((y + s * nd - oy) / res)
        if not (0 <= i < w and 0 <= j < h) or not free[j, i]:
            return d
        d = nd
    return max_m


def best_heading(
    free: np.ndarray,
    grid: GridMap,
    x: float,
    y: float,
    theta: float,
    max_m: float = 3.0,
    directions: int = 36,
) -> tuple[float, float]:
    """(heading, free run) of the direction with the most free space ahead; among equally
    free directions the one needing the smallest turn from `theta`."""
    best = (-1.0, math.inf, theta)
    for k in range(directions):
        h = wrap(theta + k * math.tau / directions)
        run = free_run_m(free, grid, x, y, h, max_m)
        key = (round(run, 2), -abs(wrap(h - theta)))
        if key > (round(best[0], 2), -best[1]):
            best = (run, abs(wrap(h - theta)), h)
    return best[2], best[0]


class TruthTrack:
    """Truth samples (world frame) by stamp; `at(stamp_ns)` interpolates."""

    def __init__(self, keep: int = 20_000) -> None:
        self.keep = keep
        self.stamps: list[int] = []
        self.poses: list[tuple[float, float, float]] = []

    def add(self, stamp_ns: int, x: float, y: float, theta: float) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return
        self.stamps.append(stamp_ns)
        self.poses.append((x, y, theta))
        if len(self.stamps) > self.keep:
            del self.stamps[: self.keep // 2]
            del self.poses[: self.keep // 2]

    def latest(self) -> tuple[int, tuple[float, float, float]] | None:
        return (self.stamps[-1], self.poses[-1]) if self.stamps else None

    def at(self, stamp_ns: int, max_gap_ns: int = 100_000_000) -> tuple[float, float, float] | None:
        i = bisect_left(self.stamps, stamp_ns)
        if i == 0 or i == len(self.stamps):
            j = min(i, len(self.stamps) - 1)
            if j < 0 or abs(self.stamps[j] - stamp_ns) > max_gap_ns:
                return None
            return self.poses[j]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        if t1 - t0 > max_gap_ns:
            return None
        f = (stamp_ns - t0) / (t1 - t0)
        a, b = self.poses[i - 1], self.poses[i]
        return (
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            wrap(a[2] + f * wrap(b[2] - a[2])),
        )


def signed_error(
    est: tuple[float, float, float], truth: tuple[float, float, float]
) -> tuple[float, float, float]:
    """(dx, dy, dtheta) = estimate - truth, both in the same frame."""
    return est[0] - truth[0], est[1] - truth[1], wrap(est[2] - truth[2])


def pose_error(
    est: tuple[float, float, float], truth: tuple[float, float, float]
) -> tuple[float, float]:
    """(position error m, heading error rad, absolute), both poses in the same frame."""
    return math.hypot(est[0] - truth[0], est[1] - truth[1]), abs(wrap(est[2] - truth[2]))


def rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else math.nan
