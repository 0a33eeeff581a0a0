"""Robots of one site meeting head-on, and where the one that gives way waits.

Two robots meet head-on when the parts of their paths still ahead come within `pass_m` of each
other running in opposite directions (headings more than 120 deg apart). In a corridor neither
can pass: each one's obstacle watch stops it in front of the other and neither goes on. The
site planner, which plans for every robot, settles it with one rule:

- Priority is the order of the site's robot list (the first robot ranks highest). Of two
  robots meeting head-on, the lower-ranked one gives way; if it has no place to wait, the
  other one does. A fixed order needs no negotiation, cannot flip while the robots move, and
  the highest-ranked robot that moves always goes on, so the fleet cannot deadlock this way.
- The one giving way drives to a *yield spot*: the nearest navigable cell (by path length,
  8-connected; or one up to `deeper_m` farther that stands farther off the other's path)
  at least `clear_m` from the other robot and from the rest of its path,
  reached without coming within `body_m` of the other robot, and reached first: its path to
  the spot is at least `margin_m` shorter than the other robot's way to the point of its path
  nearest the spot. It waits there until its own path to its goal no longer meets the other's
  path head-on (the other has gone by), then it gets that path.

Plain numpy and scipy; metres in the map frame. Nothing here knows the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.gridmap import GridMap

from .pathcheck import remaining_path


@dataclass(frozen=True)
class YieldOptions:
    # two paths closer than this meet: robot width 0.40 m plus the obstacle watch's corridor
    # margins (2 x 0.03 m) and a little localisation error
    pass_m: float = 0.5
    # a yield spot is this far from the other's path: the watch's corridor half-width 0.23 m,
    # the waiting robot's farthest corner 0.36 m, some heading and pose error
    clear_m: float = 0.7
    body_m: float = 0.6  # the way to the spot keeps this far from the other robot's centre
    margin_m: float = 1.0  # the spot must be this much nearer to us than to the other robot
    opposite_cos: float = -0.5  # headings more than 120 deg apart are opposite
    step_m: float = 0.1  # paths are compared at points this far apart
    search_m: float = 15.0  # yield spots farther away (path length) are not looked for
    # of the spots at most this much farther than the nearest, the one farthest off their
    # path: the nearest lies on the clear_m line, with no room for pose error
    deeper_m: float = 0.5


@dataclass(frozen=True)
class Other:
    """Another robot: where it is and the part of its path still ahead (map frame, m)."""

    name: str
    xy: tuple[float, float]
    ahead: np.ndarray  # float [n, 2], starting at its nearest point to xy; may be one point


def ahead_of(waypoints: list[list[float]], xy: tuple[float, float]) -> np.ndarray:
    """The part of a path still ahead of a robot at xy, from xy itself (float [n, 2])."""
    if not waypoints:
        return np.asarray([xy], np.float64)
    rest = remaining_path(np.asarray(waypoints, np.float64), xy)
    return np.vstack([np.asarray([xy], np.float64), rest])


def sample(polyline: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points [m, 2], unit directions [m, 2], arc length [m]) every `step_m` along a polyline,
    its last point included. Zero-length pieces are skipped; one point gives a zero direction."""
    pts = np.asarray(polyline, np.float64).reshape(-1, 2)
    seg = np.diff(pts, axis=0)
    lens = np.hypot(seg[:, 0], seg[:, 1])
    keep = lens > 1e-9
    seg, lens, starts = seg[keep], lens[keep], pts[:-1][keep]
    if len(lens) == 0:
        return pts[:1].copy(), np.zeros((1, 2)), np.zeros(1)
    s0 = np.concatenate([[0.0], np.cumsum(lens)])
    s = np.append(np.arange(0.0, s0[-1], step_m), s0[-1])
    k = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(lens) - 1)
    t = (s - s0[k]) / lens[k]
    out = starts[k] + t[:, None] * seg[k]
    return out, seg[k] / lens[k][:, None], s


def meets_head_on(
    mine: np.ndarray, theirs: np.ndarray, opts: YieldOptions = YieldOptions()
) -> tuple[float, float] | None:
    """The first point of `mine` (a path ahead of a robot) where `theirs` runs within `pass_m`
    of it in the opposite direction, or None."""
    if len(mine) < 2 or len(theirs) < 2:
        return None
    p, u, _ = sample(mine, opts.step_m)
    q, v, _ = sample(theirs, opts.step_m)
    d2 = ((p[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)
    hit = (d2 < opts.pass_m**2) & (u @ v.T < opts.opposite_cos)
    rows = np.flatnonzero(hit.any(axis=1))
    if len(rows) == 0:
        return None
    x, y = p[rows[0]]
    return float(x), float(y)


def off_way(xy: tuple[float, float], other: Other, step_m: float = 0.1) -> float:
    """How far xy is from `other` and the rest of its path (m)."""
    pts, _, _ = sample(np.vstack([np.asarray([other.xy]), other.ahead]), step_m)
    return float(np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1]).min())


def path_lengths(nav: np.ndarray, sx: int, sy: int, limit_cells: float) -> np.ndarray:
    """Shortest 8-connected path length (cells) from (sx, sy) over `nav` to every cell,
    [H, W], inf where unreachable or beyond `limit_cells`; no diagonal squeeze between two
    blocked cells, as the planner's search."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    h, w = nav.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        ys, xs = slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx))
        yt, xt = slice(max(0, dy), h - max(0, -dy)), slice(max(0, dx), w - max(0, -dx))
        ok = nav[ys, xs] & nav[yt, xt]
        if dx and dy:
            ok = ok & nav[ys, xt] & nav[yt, xs]
        rows.append(idx[ys, xs][ok])
        cols.append(idx[yt, xt][ok])
        vals.append(np.full(int(ok.sum()), math.hypot(dx, dy)))
    graph = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w, h * w)
    ).tocsr()
    dist = dijkstra(graph, directed=True, indices=sy * w + sx, limit=limit_cells)
    return np.asarray(dist).reshape(h, w)


def yield_spot(
    grid: GridMap,
    nav: np.ndarray,
    start: tuple[float, float],
    others: list[Other],
    opts: YieldOptions = YieldOptions(),
    room: np.ndarray | None = None,
) -> tuple[float, float] | None:
    """Where a robot at `start` waits for `others` to go by (a cell centre, m), or None when
    no navigable cell within `search_m` qualifies (see the module docstring). `nav` is where
    it may drive; `room` (default `nav`), where it may wait: it turns in place there to go on,
    so a waiting place needs the footprint's turning room, not just its half-width."""
    from scipy.spatial import cKDTree

    res = grid.resolution_m
    sx, sy = grid.world_to_cell(*start)
    if not grid.in_bounds(sx, sy):
        return None
    ok = np.array(nav, dtype=bool)
    iy, ix = np.indices(ok.shape)
    cx = grid.origin_xy_m[0] + (ix + 0.5) * res
    cy = grid.origin_xy_m[1] + (iy + 0.5) * res
    for o in others:  # no way through the other robots
        ok &= np.hypot(cx - o.xy[0], cy - o.xy[1]) >= opts.body_m
    ok[sy, sx] = True  # the robot stands where it stands
    dist = path_lengths(ok, sx, sy, opts.search_m / res) * res
    cand = np.flatnonzero(np.isfinite(dist.ravel()))
    if len(cand) == 0:
        return None
    xy = np.column_stack([cx.ravel()[cand], cy.ravel()[cand]])
    d_us = dist.ravel()[cand]
    good = np.asarray(nav if room is None else room, bool).ravel()[cand]
    off = np.full(len(cand), np.inf)  # to the nearest of their paths
    for o in others:
        pts, _, s = sample(np.vstack([np.asarray([o.xy]), o.ahead]), opts.step_m)
        d, k = cKDTree(pts).query(xy)
        # off their way, and there before them
        good &= (d >= opts.clear_m) & (d_us + opts.margin_m <= s[k])
        off = np.minimum(off, d)
    if not good.any():
        return None
    near = np.flatnonzero(good & (d_us <= d_us[good].min() + opts.deeper_m))
    best = near[np.argmax(off[near])]
    return float(xy[best, 0]), float(xy[best, 1])
