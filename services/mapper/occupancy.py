"""Log-odds occupancy grid from scans at known poses.

Each scan adds `hit` to the cells its returns end in and `miss` to the cells its beams cross
before them (each cell once per scan; an end cell counts as a hit only). A beam clears only up
to `clear_short_cells` cells before its return: a wall hit at a grazing angle by one scan is
otherwise crossed by the next one's beams through the neighbouring cell, and the misses win. A cell is OCCUPIED
above `occupied_logodds`, FREE below `free_logodds`, UNKNOWN otherwise or never seen. Beams
without a return clear nothing (the sensor's maximum says nothing certain). A scan may say
where its beams end apart from its hits, as a third item (`slam.grid_rays`: the nearest
obstacle to robot height, or where the floor was last seen); its beams then clear to those
ends instead, again `clear_short_cells` short (the foot of a low obstacle reads as floor for
a few cm beyond it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from services.mapper.scanmatch import Pose, transform

HIT = math.log(0.7 / 0.3)
MISS = math.log(0.4 / 0.6)


def occupancy_grid(
    scans: Iterable[tuple[Pose, np.ndarray] | tuple[Pose, np.ndarray, np.ndarray]],
    resolution_m: float = 0.05,
    margin_m: float = 1.0,
    occupied_logodds: float = HIT,
    free_logodds: float = 2 * MISS,
    clear_short_cells: float = 2.0,
    footprint_m: float = 0.0,
    path: np.ndarray | None = None,
) -> GridMap:
    """Grid of (pose, robot-frame hits N x 2 m[, clear ends N x 2 m; default: the hits]) scans;
    the grid covers every point.

    `footprint_m` > 0: unknown cells within this radius of the robot's path (rows of x, y m;
    default: the scans' poses) become FREE: the robot was there, where a camera with a minimum
    range never sees the floor round it."""
    items = [(p, _world(pts, p), _world(rest[0] if rest else pts, p)) for p, pts, *rest in scans]
    if not items:
        raise ValueError("no scans to build a map from")
    allpts = np.concatenate(
        [w for _, w, _ in items]
        + [c for _, _, c in items]
        + [np.array([p[:2] for p, _, _ in items])]
    )
    lo = np.floor((allpts.min(axis=0) - margin_m) / resolution_m) * resolution_m
    hi = allpts.max(axis=0) + margin_m
    w, h = (np.ceil((hi - lo) / resolution_m).astype(int) + 1).tolist()
    logodds = np.zeros((h, w), np.float32)
    seen = np.zeros((h, w), bool)
    rays = np.zeros((h, w), np.uint8)
    for pose, world, clear in items:
        if len(world) == 0 and len(clear) == 0:
            continue
        end = np.floor((world - lo) / resolution_m).astype(np.int32)
        o = np.array(pose[:2])
        org = np.floor((o - lo) / resolution_m).astype(np.int32)
        ends = _short(o, clear, clear_short_cells * resolution_m, lo, resolution_m)
        lines = [np.array([org, e], np.int32) for e in ends]
        rays[:] = 0
        cv2.polylines(rays, lines, False, 1)
        hit = np.zeros((h, w), bool)
        hit[end[:, 1], end[:, 0]] = True
        crossed = (rays > 0) & ~hit
        logodds[crossed] += MISS
        logodds[hit] += HIT
        seen |= crossed | hit
    occ = np.full((h, w), UNKNOWN, np.int8)
    occ[seen & (logodds <= free_logodds)] = FREE
    occ[seen & (logodds >= occupied_logodds - 1e-3)] = OCCUPIED
    if footprint_m > 0:
        body = np.zeros((h, w), np.uint8)
        r = max(1, round(footprint_m / resolution_m))
        where = np.array([p[:2] for p, _, _ in items]) if path is None else np.asarray(path)[:, :2]
        cells = np.floor((where - lo) / resolution_m).astype(np.int32)
        inside = (cells >= 0).all(axis=1) & (cells[:, 0] < w) & (cells[:, 1] < h)
        for cx, cy in np.unique(cells[inside], axis=0):  # a scan a frame: many per cell
            cv2.circle(body, (int(cx), int(cy)), r, 1, -1)
        occ[(body > 0) & (occ == UNKNOWN)] = FREE
    return GridMap(occ, resolution_m, (float(lo[0]), float(lo[1])))


def _world(points: np.ndarray, pose: Pose) -> np.ndarray:
    return transform(np.asarray(points, dtype=np.float64).reshape(-1, 2), pose)


def _short(
    origin: np.ndarray, ends: np.ndarray, short_m: float, lo: np.ndarray, res: float
) -> np.ndarray:
    """Cells (N x 2 int) of the points `short_m` before `ends` on the rays from `origin`."""
    ray = ends - origin
    r = np.maximum(np.hypot(ray[:, 0], ray[:, 1]), 1e-9)
    keep = np.maximum(r - short_m, 0.0) / r
    return np.floor((origin + ray * keep[:, None] - lo) / res).astype(np.int32)
