"""Segment checks on the grid and the thesis' line-of-sight smoother (4.3.2).

Coordinates here are in cell units: cell (ix, iy) is the square [ix, ix+1] x [iy, iy+1], so its
centre is (ix + 0.5, iy + 0.5). A segment *touches* every cell whose closed square it meets
(a supercover): when it passes through a cell corner both cells beside the corner are touched,
which forbids the diagonal squeeze between two blocked cells, as the search does. An end point
lying exactly on a grid line belongs to the cell `floor` gives it, not to both.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# two grid-line crossings closer than this (cells, along the segment) count as one corner
_CORNER_TOL_CELLS = 1e-7


@njit(cache=True, inline="always")
def _cell_ok(nav: np.ndarray, pen: np.ndarray, ix: int, iy: int, pen_limit: float) -> bool:
    if ix < 0 or iy < 0 or iy >= nav.shape[0] or ix >= nav.shape[1]:
        return False
    return nav[iy, ix] and pen[iy, ix] <= pen_limit


@njit(cache=True)
def segment_ok(
    nav: np.ndarray,
    pen: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    pen_limit: float,
) -> bool:
    """True if every cell the segment touches is navigable with penalty <= pen_limit
    (pass np.inf to check navigability only)."""
    ix = math.floor(x0)
    iy = math.floor(y0)
    if not _cell_ok(nav, pen, ix, iy, pen_limit):
        return False
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0.0:
        return True
    eps_t = _CORNER_TOL_CELLS / length
    # Amanatides-Woo traversal: t of the next vertical (x) and horizontal (y) grid line crossing
    if dx > 0:
        sx, tdx, tmx = 1, 1.0 / dx, (ix + 1 - x0) / dx
    elif dx < 0:
        sx, tdx, tmx = -1, -1.0 / dx, (x0 - ix) / -dx
    else:
        sx, tdx, tmx = 0, np.inf, np.inf
    if dy > 0:
        sy, tdy, tmy = 1, 1.0 / dy, (iy + 1 - y0) / dy
    elif dy < 0:
        sy, tdy, tmy = -1, -1.0 / dy, (y0 - iy) / -dy
    else:
        sy, tdy, tmy = 0, np.inf, np.inf
    while True:
        t = min(tmx, tmy)
        if t > 1.0:
            return True
        if abs(tmx - tmy) <= eps_t:
            # through a corner: the two cells beside it are touched as well
            if not _cell_ok(nav, pen, ix + sx, iy, pen_limit):
                return False
            if not _cell_ok(nav, pen, ix, iy + sy, pen_limit):
                return False
            ix += sx
            iy += sy
            tmx += tdx
            tmy += tdy
        elif tmx < tmy:
            ix += sx
            tmx += tdx
        else:
            iy += sy
            tmy += tdy
        if not _cell_ok(nav, pen, ix, iy, pen_limit):
            return False


@njit(cache=True)
def los_smooth(
    nav: np.ndarray, pen: np.ndarray, pts: np.ndarray, keep_clearance: bool, slack: float
) -> np.ndarray:
    """Indices of the points of `pts` (float [n, 2], cell units) the smoothed path keeps.

    First the thesis' pass: from each kept point the path runs straight to the last following
    point it can reach before the first one it cannot see (extend while the segment stays
    navigable). Then waypoints whose neighbours see each other are dropped until none can be;
    this removes the clusters the first pass leaves where the search's staircase rounds a
    corner. Both only drop points, so the path never gets longer.

    With `keep_clearance` a segment must also not touch a cell whose clearance penalty exceeds
    the worst penalty on the stretch of search path it replaces by more than `slack`, so
    smoothing does not give away the clearance the search bought.
    """
    n = pts.shape[0]
    keep = np.empty(n, np.int64)
    keep[0] = 0
    count = 1
    anchor = 0
    while anchor < n - 1:
        j = anchor + 1
        worst = max(_pen_at(pen, pts, anchor), _pen_at(pen, pts, j))
        while j + 1 < n:
            worst = max(worst, _pen_at(pen, pts, j + 1))
            limit = worst + slack if keep_clearance else np.inf
            if not segment_ok(
                nav,
                pen,
                pts[anchor, 0],
                pts[anchor, 1],
                pts[j + 1, 0],
                pts[j + 1, 1],
                limit + 1e-12,
            ):
                break
            j += 1
        keep[count] = j
        count += 1
        anchor = j
    # drop any waypoint whose neighbours see each other, until none can be dropped
    changed = True
    while changed and count > 2:
        changed = False
        i = 1
        while i < count - 1:
            a = keep[i - 1]
            b = keep[i + 1]
            limit = np.inf
            if keep_clearance:
                worst = 0.0
                for k in range(a, b + 1):
                    worst = max(worst, _pen_at(pen, pts, k))
                limit = worst + slack + 1e-12
            if segment_ok(nav, pen, pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], limit):
                keep[i : count - 1] = keep[i + 1 : count]
                count -= 1
                changed = True
            else:
                i += 1
    return keep[:count]


@njit(cache=True, inline="always")
def _pen_at(pen: np.ndarray, pts: np.ndarray, i: int) -> float:
    return pen[math.floor(pts[i, 1]), math.floor(pts[i, 0])]


@njit(cache=True)
def bad_segments(nav: np.ndarray, pen: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Indices i of segments pts[i] -> pts[i+1] that touch a non-navigable cell."""
    bad = np.empty(max(pts.shape[0] - 1, 0), np.int64)
    count = 0
    for i in range(pts.shape[0] - 1):
        if not segment_ok(nav, pen, pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1], np.inf):
            bad[count] = i
            count += 1
    return bad[:count]


def touched_cells(x0: float, y0: float, x1: float, y1: float) -> list[tuple[int, int]]:
    """Every cell (ix, iy) the segment touches, in order (pure Python; for reports and tests)."""
    out: list[tuple[int, int]] = []
    ix, iy = math.floor(x0), math.floor(y0)
    out.append((ix, iy))
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    if length == 0.0:
        return out
    eps_t = _CORNER_TOL_CELLS / length
    sx = 1 if dx > 0 else (-1 if dx < 0 else 0)
    sy = 1 if dy > 0 else (-1 if dy < 0 else 0)
    tdx = abs(1.0 / dx) if dx else math.inf
    tdy = abs(1.0 / dy) if dy else math.inf
    tmx = ((ix + 1 - x0) / dx if dx > 0 else (x0 - ix) / -dx) if dx else math.inf
    tmy = ((iy + 1 - y0) / dy if dy > 0 else (y0 - iy) / -dy) if dy else math.inf
    while min(tmx, tmy) <= 1.0:
        if abs(tmx - tmy) <= eps_t:
            out += [(ix + sx, iy), (ix, iy + sy)]
            ix, iy, tmx, tmy = ix + sx, iy + sy, tmx + tdx, tmy + tdy
        elif tmx < tmy:
            ix, tmx = ix + sx, tmx + tdx
        else:
            iy, tmy = iy + sy, tmy + tdy
        out.append((ix, iy))
    return out


def keep_turn_room(
    nav: np.ndarray, pts: np.ndarray, turnable: np.ndarray, search_cells: int
) -> np.ndarray:
    """Move each interior waypoint (float [n, 2], cell units) that lacks room to turn in place
    to the nearest `turnable` cell centre within `search_cells` from which both of its segments
    stay navigable; a waypoint with no such cell stays where it is."""
    out = pts.copy()
    h, w = nav.shape
    offsets = [
        (dx, dy)
        for dy in range(-search_cells, search_cells + 1)
        for dx in range(-search_cells, search_cells + 1)
        if dx * dx + dy * dy <= search_cells**2
    ]
    offsets.sort(key=lambda d: d[0] * d[0] + d[1] * d[1])
    pen = np.zeros(nav.shape)
    for i in range(1, len(out) - 1):
        cx, cy = math.floor(out[i, 0]), math.floor(out[i, 1])
        if turnable[cy, cx]:
            continue
        for dx, dy in offsets:
            x, y = cx + dx, cy + dy
            if not (0 <= x < w and 0 <= y < h and turnable[y, x]):
                continue
            px, py = x + 0.5, y + 0.5
            if segment_ok(nav, pen, out[i - 1, 0], out[i - 1, 1], px, py, np.inf) and segment_ok(
                nav, pen, px, py, out[i + 1, 0], out[i + 1, 1], np.inf
            ):
                out[i] = (px, py)
                break
    return out
