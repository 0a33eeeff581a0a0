"""Is the rest of a path still navigable? Used to decide whether a new map version needs a re-plan.

The robot is somewhere along the path: the part still ahead starts at the point of the path
nearest to the robot and runs through the later waypoints. Only that part is checked, with the
same supercover segment test the smoother uses (`lineofsight.bad_segments`).
"""

from __future__ import annotations

import numpy as np

from common.gridmap import GridMap

from .lineofsight import bad_segments


def nearest_on_path(waypoints: np.ndarray, xy: tuple[float, float]) -> tuple[int, np.ndarray]:
    """(k, point): the segment waypoints[k] -> waypoints[k + 1] nearest to xy (the first one on
    a tie) and the point of it nearest to xy. Metres, any frame; needs >= 1 waypoint."""
    pts = np.asarray(waypoints, np.float64).reshape(-1, 2)
    p = np.asarray(xy, np.float64)
    if len(pts) == 1:
        return 0, pts[0].copy()
    a, b = pts[:-1], pts[1:]
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    t = np.where(len2 > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(len2 > 0, len2, 1), 0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * ab
    d = np.hypot(*(q - p).T)
    k = int(np.argmin(d))
    return k, q[k]


def remaining_path(waypoints: np.ndarray, xy: tuple[float, float]) -> np.ndarray:
    """float [n, 2]: the part of the path ahead of a robot at xy (from its nearest point on)."""
    pts = np.asarray(waypoints, np.float64).reshape(-1, 2)
    k, q = nearest_on_path(pts, xy)
    ahead = pts[k + 1 :]
    if len(ahead) and np.array_equal(ahead[0], q):  # at a waypoint: do not repeat it
        ahead = ahead[1:]
    return np.vstack([q[None, :], ahead])


def first_blocked(
    grid: GridMap, nav: np.ndarray, waypoints: np.ndarray, xy: tuple[float, float]
) -> tuple[float, float] | None:
    """Where the part of the path ahead of xy first touches a non-navigable cell of `nav` (the
    start of the first blocked segment, metres), or None if it is all navigable.

    `nav` is `grid.navigable(radius)`; cells outside the grid count as blocked.
    """
    rest = remaining_path(waypoints, xy)
    if len(rest) < 2:
        rest = np.vstack([rest, rest])
    cells = np.ascontiguousarray(
        (rest - np.asarray(grid.origin_xy_m, np.float64)) / grid.resolution_m
    )
    # bad_segments ignores the penalty (its limit is infinite) but reads it: a map-sized array
    pen = np.zeros(nav.shape, np.float64)
    bad = bad_segments(nav, pen, cells)
    if len(bad) == 0:
        return None
    x, y = rest[int(bad[0])]
    return float(x), float(y)
