"""Plain Python A*: the baseline the compiled search (`astar.py`) is tested and timed against.

Same cost model, neighbour rules and tie-breaking as `astar.astar` (see that module).
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from .astar import EUCLIDEAN, OCTILE

_SQRT2 = math.sqrt(2.0)
_STEPS = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, _SQRT2),
    (1, -1, _SQRT2),
    (-1, 1, _SQRT2),
    (-1, -1, _SQRT2),
]


def astar_reference(
    nav: np.ndarray,
    pen: np.ndarray,
    weight: float,
    sx: int,
    sy: int,
    gx: int,
    gy: int,
    kind: int = OCTILE,
) -> tuple[np.ndarray, float, int]:
    """Same contract as `astar.astar`: (cells [n, 2] as (ix, iy), cost in cells, expansions)."""
    if kind not in (OCTILE, EUCLIDEAN):
        raise ValueError(f"unknown heuristic kind {kind}")
    h_cells, w_cells = nav.shape
    navl = nav.tolist()
    penl = pen.tolist()

    def heur(x: int, y: int) -> float:
        dx, dy = abs(x - gx), abs(y - gy)
        if kind == OCTILE:
            return max(dx, dy) + (_SQRT2 - 1.0) * min(dx, dy)
        return math.hypot(dx, dy)

    g: dict[tuple[int, int], float] = {(sx, sy): 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    closed: set[tuple[int, int]] = set()
    h0 = heur(sx, sy)
    heap: list[tuple[float, float, int, int]] = [(h0, h0, sx, sy)]
    expansions = 0
    while heap:
        _, _, x, y = heapq.heappop(heap)
        if (x, y) in closed:
            continue
        closed.add((x, y))
        expansions += 1
        if x == gx and y == gy:
            cells = [(x, y)]
            while cells[-1] != (sx, sy):
                cells.append(parent[cells[-1]])
            cells.reverse()
            return np.array(cells, np.int64), g[(x, y)], expansions
        g_here = g[(x, y)]
        pen_here = penl[y][x]
        for dx, dy, step in _STEPS:
            nx, ny = x + dx, y + dy
            if not (0 <= nx < w_cells and 0 <= ny < h_cells) or not navl[ny][nx]:
                continue
            if (nx, ny) in closed:
                continue
            if dx and dy and not (navl[y][nx] and navl[ny][x]):
                continue
            cost = g_here + step * (1.0 + weight * 0.5 * (pen_here + penl[ny][nx]))
            if cost < g.get((nx, ny), math.inf):
                g[(nx, ny)] = cost
                parent[(nx, ny)] = (x, y)
                h = heur(nx, ny)
                heapq.heappush(heap, (cost + h, h, nx, ny))
    return np.empty((0, 2), np.int64), math.inf, expansions


def dijkstra_costs(nav: np.ndarray, pen: np.ndarray, weight: float, sx: int, sy: int) -> np.ndarray:
    """Optimal cost (cells) from (sx, sy) to every cell, [H, W], inf where unreachable.

    An independent check of both searches: the same cost model built as a sparse graph and
    solved by scipy's Dijkstra.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    h, w = nav.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dx, dy, step in _STEPS:
        # cells (x, y) with a navigable neighbour (x + dx, y + dy) inside the grid
        ys = slice(max(0, -dy), h - max(0, dy))
        xs = slice(max(0, -dx), w - max(0, dx))
        yt = slice(max(0, dy), h - max(0, -dy))
        xt = slice(max(0, dx), w - max(0, -dx))
        ok = nav[ys, xs] & nav[yt, xt]
        if dx and dy:
            side_x = nav[ys, xt]  # (x + dx, y)
            side_y = nav[yt, xs]  # (x, y + dy)
            ok = ok & side_x & side_y
        cost = step * (1.0 + weight * 0.5 * (pen[ys, xs] + pen[yt, xt]))
        rows.append(idx[ys, xs][ok])
        cols.append(idx[yt, xt][ok])
        vals.append(cost[ok])
    graph = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    ).tocsr()
    dist = dijkstra(graph, directed=True, indices=sy * w + sx)
    return np.asarray(dist).reshape(h, w)
