"""Fast A* on an 8-connected grid, compiled with numba.

Why numba and our own search rather than a library (evaluated for this grid and cost model):

- `pyastar2d` (C++) charges a diagonal step the same as a straight one and has no rule against
  cutting corners between two blocked cells, so its paths are neither metric-shortest nor safe.
- scikit-image `MCP` / `route_through_array` and `scipy.sparse.csgraph.dijkstra` are Dijkstra:
  no heuristic, they settle the whole reachable map (≈70,000 cells on the Willow Garage map)
  for every query, and csgraph also needs the edge graph rebuilt whenever the map changes.
  Neither forbids corner cutting.
- numba compiles this plain loop (binary heap, lazy deletion) to machine code; `cache=True`
  stores the compiled code beside the module, so a new process loads it instead of compiling.

Cost model, shared with `reference.py` (the plain Python baseline), in cell units:
a step to one of the 4 side neighbours has length 1, to a diagonal neighbour √2, and a diagonal
step is allowed only if both side cells it passes between are navigable. A step costs
`length * (1 + weight * (pen[a] + pen[b]) / 2)` where `pen` in [0, 1] is the clearance penalty
of the two cells (`costmap.py`); weight 0 gives the pure shortest path. Because every factor is
>= 1, the octile and Euclidean distances are admissible and consistent heuristics, so the first
time the goal leaves the heap its cost is optimal. Ties on f are broken towards smaller h.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OCTILE = 0
EUCLIDEAN = 1
HEURISTICS = {"octile": OCTILE, "euclidean": EUCLIDEAN}

SQRT2 = math.sqrt(2.0)
# the 4 side neighbours first, then the 4 diagonals
DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], np.int64)
DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], np.int64)


@njit(cache=True, inline="always")
def heuristic(x: int, y: int, gx: int, gy: int, kind: int) -> float:
    dx = abs(x - gx)
    dy = abs(y - gy)
    if kind == OCTILE:
        lo = min(dx, dy)
        hi = max(dx, dy)
        return hi + (SQRT2 - 1.0) * lo
    return math.sqrt(dx * dx + dy * dy)


# Binary heap of (f, h, cell) in three arrays, ordered by f then h. The sifts move a hole and
# write the entry once; inlined, they cost about half of swapping entries level by level.


@njit(cache=True)
def heap_grow(
    hf: np.ndarray, hh: np.ndarray, hi: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The heap arrays with twice the room, the first `size` entries kept."""
    cap = 2 * len(hf)
    hf2 = np.empty(cap)
    hh2 = np.empty(cap)
    hi2 = np.empty(cap, np.int64)
    hf2[:size] = hf[:size]
    hh2[:size] = hh[:size]
    hi2[:size] = hi[:size]
    return hf2, hh2, hi2


@njit(cache=True, inline="always")
def heap_push(
    hf: np.ndarray, hh: np.ndarray, hi: np.ndarray, size: int, f: float, h: float, item: int
) -> None:
    """Insert at position `size` (the caller grows the arrays and the size)."""
    pos = size
    while pos > 0:
        up = (pos - 1) >> 1
        uf = hf[up]
        if f < uf or (f == uf and h < hh[up]):
            hf[pos] = uf
            hh[pos] = hh[up]
            hi[pos] = hi[up]
            pos = up
        else:
            break
    hf[pos] = f
    hh[pos] = h
    hi[pos] = item


@njit(cache=True, inline="always")
def heap_pop(hf: np.ndarray, hh: np.ndarray, hi: np.ndarray, size: int) -> int:
    """Remove and return the top item of a heap of `size` > 0 entries (caller decrements)."""
    top = hi[0]
    size -= 1
    if size > 0:
        kf = hf[size]
        kh = hh[size]
        ki = hi[size]
        pos = 0
        while True:
            c = 2 * pos + 1
            if c >= size:
                break
            cf = hf[c]
            ch = hh[c]
            r = c + 1
            if r < size:
                rf = hf[r]
                if rf < cf or (rf == cf and hh[r] < ch):
                    c = r
                    cf = rf
                    ch = hh[r]
            if cf < kf or (cf == kf and ch < kh):
                hf[pos] = cf
                hh[pos] = ch
                hi[pos] = hi[c]
                pos = c
            else:
                break
        hf[pos] = kf
        hh[pos] = kh
        hi[pos] = ki
    return top


@njit(cache=True)
def astar(
    nav: np.ndarray,
    pen: np.ndarray,
    weight: float,
    sx: int,
    sy: int,
    gx: int,
    gy: int,
    kind: int,
) -> tuple[np.ndarray, float, int]:
    """A* from cell (sx, sy) to (gx, gy) over `nav` (bool [H, W], True = navigable).

    Returns (cells int64 [n, 2] as (ix, iy) from start to goal, cost in cells, expansions);
    cells is empty and cost inf when the goal cannot be reached. Start and goal must be
    navigable (the caller checks, to give the right error).
    """
    h_cells, w_cells = nav.shape
    n = h_cells * w_cells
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
    h0 = heuristic(sx, sy, gx, gy, kind)
    heap_push(hf, hh, hi, 0, h0, h0, start)
    size = 1
    expansions = 0
    found = False
    while size > 0:
        idx = heap_pop(hf, hh, hi, size)
        size -= 1
        if closed[idx]:
            continue  # a stale entry: this cell was reached more cheaply before
        closed[idx] = True
        expansions += 1
        if idx == goal:
            found = True
            break
        y = idx // w_cells
        x = idx - y * w_cells
        g_here = g[idx]
        pen_here = pen[y, x]
        for k in range(8):
            nx = x + DX[k]
            ny = y + DY[k]
            if nx < 0 or ny < 0 or nx >= w_cells or ny >= h_cells or not nav[ny, nx]:
                continue
            nidx = ny * w_cells + nx
            if closed[nidx]:
                continue
            if k >= 4:
                if not (nav[y, nx] and nav[ny, x]):
                    continue  # no corner cutting between two cells
                step = SQRT2
            else:
                step = 1.0
            cost = g_here + step * (1.0 + weight * 0.5 * (pen_here + pen[ny, nx]))
            if cost < g[nidx]:
                g[nidx] = cost
                parent[nidx] = idx
                if size == len(hf):
                    hf, hh, hi = heap_grow(hf, hh, hi, size)
                h = heuristic(nx, ny, gx, gy, kind)
                heap_push(hf, hh, hi, size, cost + h, h, nidx)
                size += 1
    if not found:
        return np.empty((0, 2), np.int64), np.inf, expansions
    return trace_cells(parent, start, goal, w_cells), g[goal], expansions


@njit(cache=True)
def trace_cells(parent: np.ndarray, start: int, goal: int, w_cells: int) -> np.ndarray:
    """The (ix, iy) cells from start to goal, following `parent` (flat indices) back from goal."""
    count = 1
    cur = goal
    while cur != start:
        cur = parent[cur]
        count += 1
    cells = np.empty((count, 2), np.int64)
    cur = goal
    for i in range(count - 1, -1, -1):
        cells[i, 0] = cur % w_cells
        cells[i, 1] = cur // w_cells
        cur = parent[cur]
    return cells
