"""Theta*: any-angle search, used to estimate how close the smoothed path comes to the shortest
path that is not tied to grid directions (the benchmark's yardstick, not the product's planner).

Like A* on the 8-connected grid, except that a cell may take its parent's parent as its own
parent when the straight segment between them touches only navigable cells (`segment_ok`).
Its paths are within a few per cent of the true any-angle optimum and never longer than the
grid path smoothed afterwards by line of sight in practice (not guaranteed).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .astar import DX, DY, heap_grow, heap_pop, heap_push, trace_cells
from .lineofsight import segment_ok


@njit(cache=True)
def theta_star(
    nav: np.ndarray, sx: int, sy: int, gx: int, gy: int
) -> tuple[np.ndarray, float, int]:
    """(path cells [n, 2] as (ix, iy) from start to goal, length in cells, expansions);
    an empty path and inf when unreachable. Segments join cell centres."""
    h_cells, w_cells = nav.shape
    n = h_cells * w_cells
    pen_full = np.zeros(nav.shape)  # no penalty limit: navigability only
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    cap = 4096
    hf = np.empty(cap)
    hh = np.empty(cap)
    hi = np.empty(cap, np.int64)
    start = sy * w_cells + sx
    goal = gy * w_cells + gx
    g[start] = 0.0
    parent[start] = start
    h0 = math.hypot(sx - gx, sy - gy)
    heap_push(hf, hh, hi, 0, h0, h0, start)
    size = 1
    expansions = 0
    found = False
    while size > 0:
        idx = heap_pop(hf, hh, hi, size)
        size -= 1
        if closed[idx]:
            continue
        closed[idx] = True
        expansions += 1
        if idx == goal:
            found = True
            break
        y = idx // w_cells
        x = idx - y * w_cells
        p = parent[idx]
        py = p // w_cells
        px = p - py * w_cells
        for k in range(8):
            nx = x + DX[k]
            ny = y + DY[k]
            if nx < 0 or ny < 0 or nx >= w_cells or ny >= h_cells or not nav[ny, nx]:
                continue
            nidx = ny * w_cells + nx
            if closed[nidx]:
                continue
            if k >= 4 and not (nav[y, nx] and nav[ny, x]):
                continue
            if segment_ok(nav, pen_full, px + 0.5, py + 0.5, nx + 0.5, ny + 0.5, np.inf):
                cand_parent = p
                cost = g[p] + math.hypot(nx - px, ny - py)
            else:
                cand_parent = idx
                cost = g[idx] + math.hypot(nx - x, ny - y)
            if cost < g[nidx]:
                g[nidx] = cost
                parent[nidx] = cand_parent
                if size == len(hf):
                    hf, hh, hi = heap_grow(hf, hh, hi, size)
                h = math.hypot(nx - gx, ny - gy)
                heap_push(hf, hh, hi, size, cost + h, h, nidx)
                size += 1
    if not found:
        return np.empty((0, 2), np.int64), np.inf, expansions
    return trace_cells(parent, start, goal, w_cells), g[goal], expansions
