"""Geometry and scoring for the simulator evaluation of the localiser (no bus, no processes).

Frames: the simulator's truth is in the world frame; the localiser works in the map frame of a
map built from the simulator's raw scan, which is the world moved by the scan's random rigid
transform and then by the map pipeline's floor alignment (`services.sim.frames.Rigid2D`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from common.geometry import wrap_angle
from common.gridmap import FREE, OCCUPIED, GridMap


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
        h = wrap_angle(theta + k * math.tau / directions)
        run = free_run_m(free, grid, x, y, h, max_m)
        key = (round(run, 2), -abs(wrap_angle(h - theta)))
        if key > (round(best[0], 2), -best[1]):
            best = (run, abs(wrap_angle(h - theta)), h)
    return best[2], best[0]


def signed_error(
    est: tuple[float, float, float], truth: tuple[float, float, float]
) -> tuple[float, float, float]:
    """(dx, dy, dtheta) = estimate - truth, both in the same frame."""
    return est[0] - truth[0], est[1] - truth[1], wrap_angle(est[2] - truth[2])


def pose_error(
    est: tuple[float, float, float], truth: tuple[float, float, float]
) -> tuple[float, float]:
    """(position error m, heading error rad, absolute), both poses in the same frame."""
    return math.hypot(est[0] - truth[0], est[1] - truth[1]), abs(wrap_angle(est[2] - truth[2]))


def rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else math.nan
