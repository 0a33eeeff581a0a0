"""What an ObstacleEvent carries for people watching: the corridor as one polygon and a few
of the points in it, both small enough to send with every frame.

Both work in the robot frame (x forward, y left, m); the watch moves them to the map frame.
"""

from __future__ import annotations

import numpy as np

from .corridor import Corridor

MAX_BOXES = 16  # the polygon has 4 vertices a box: 64 at most (the schema's maxItems)
MAX_POINTS = 64  # blocking points sent (the schema's maxItems)
CELL_M = 0.10  # at most one blocking point per cell of this size
SAMPLE = 2048  # blocking points looked at, evenly spaced over all of them


def corridor_polygon(corridor: Corridor, max_boxes: int = MAX_BOXES) -> np.ndarray:
    """[V, 2] vertices: the left edge of each box from the robot out along the path, then the
    right edges back. Boxes beyond `max_boxes` (the far end of a path with many short
    segments) are left out. Empty when the corridor has no box."""
    n = min(len(corridor.lengths), max_boxes)
    if n == 0:
        return np.zeros((0, 2))
    a = corridor.starts[:n]
    u = corridor.dirs[:n]
    b = a + corridor.lengths[:n, None] * u
    side = corridor.half_width_m * np.stack([-u[:, 1], u[:, 0]], axis=1)  # to the left
    left = np.stack([a + side, b + side], axis=1).reshape(-1, 2)
    right = np.stack([a - side, b - side], axis=1).reshape(-1, 2)
    return np.concatenate([left, right[::-1]])


def thin_points(
    xy: np.ndarray,
    mask: np.ndarray,
    cell_m: float = CELL_M,
    max_points: int = MAX_POINTS,
    sample: int = SAMPLE,
) -> np.ndarray:
    """Of the points `xy` [N, 2] where `mask` is set, one per `cell_m` grid cell, the
    `max_points` nearest the robot (origin) first. A wall close ahead marks tens of thousands
    of points: only `sample` of them, evenly spaced, are gridded (the cells stay covered)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return np.zeros((0, 2))
    if idx.size > sample:
        idx = idx[:: -(-idx.size // sample)]
    p = np.asarray(xy[idx, :2], dtype=np.float64)
    cells = np.floor(p / cell_m).astype(np.int64)
    # one int64 a cell: np.unique over rows (axis=0) costs some 40 times more
    _, first = np.unique(cells[:, 0] * (1 << 32) + cells[:, 1], return_index=True)
    p = p[first]
    r = np.hypot(p[:, 0], p[:, 1])
    if len(p) > max_points:
        keep = np.argpartition(r, max_points - 1)[:max_points]
        p, r = p[keep], r[keep]
    return p[np.argsort(r, kind="stable")]
