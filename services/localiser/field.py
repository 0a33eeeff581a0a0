"""Likelihood-field measurement model (Probabilistic Robotics 6.4) on a `GridMap`.

For a beam end point at distance d (metres) from the nearest obstacle,

    p = z_hit * N(d; 0, sigma_hit) + z_rand / max_range_m

and a scan's log-likelihood is the sum of log p over its (subsampled) beams. Beams with no
return are skipped by the caller (`scan.Beams` keeps only valid ones).

Obstacles are the map's OCCUPIED cells and, when `unknown_edges` is on (default), UNKNOWN cells
that touch a FREE cell: maps built by a laser robot often leave walls grey (unknown) with the
free space ending at them, and a range sensor returns there. An end point outside the map
counts as `max_dist_m` away from everything.

Distances are measured to the obstacle *boundary* from both sides, on a lattice finer than the
map (`table_res_m`): the field is ~zero on a wall's surface and grows on both sides of it, so an
end point that went through a wall scores low and the estimate has no bias towards or away
from walls (a plain per-cell field is flat inside the wall and lets the pose slide by up to a
wall's thickness). The log p table is precomputed once per map; a lookup is one gather.

A cell is occupied when a surface runs through it, so the surface lies on average half a cell
inside the boundary of the occupied region, not on it. `surface_inset_m` moves the zero of
the field that far into the obstacles; without it a scan matches at poses where every wall is
half a cell nearer than it really is (about 2 cm of pose error at 5 cm cells).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap


class LikelihoodField:
    def __init__(
        self,
        grid: GridMap,
        sigma_hit_m: float = 0.1,
        z_hit: float = 0.9,
        z_rand: float = 0.1,
        max_range_m: float = 5.5,
        max_dist_m: float = 2.0,
        unknown_edges: bool = True,
        table_res_m: float = 0.0125,
        max_table_cells: int = 8_000_000,
        surface_inset_m: float = 0.0,
    ) -> None:
        for name, v in (
            ("sigma_hit_m", sigma_hit_m),
            ("max_range_m", max_range_m),
            ("max_dist_m", max_dist_m),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LikelihoodField.{name} must be > 0, got {v}")
        if not (z_hit >= 0 and z_rand >= 0 and z_hit + z_rand > 0):
            raise ValueError(f"z_hit ({z_hit}) and z_rand ({z_rand}) must be >= 0, not both 0")
        self.grid = grid
        self.sigma_hit_m = sigma_hit_m
        self.z_hit = z_hit
        self.z_rand = z_rand
        self.max_range_m = max_range_m
        self.max_dist_m = max_dist_m
        self.obstacles = obstacle_mask(grid, unknown_edges)
        self.dist_m = edge_distance(
            grid, self.obstacles, max_dist_m, table_res_m, max_table_cells, surface_inset_m
        )
        # lookups use a table finer than the map so that the field is smooth at walls
        self.res = grid.resolution_m * grid.shape[1] / self.dist_m.shape[1]
        self.ox, self.oy = grid.origin_xy_m
        self.h, self.w = self.dist_m.shape
        flat = np.append(self.dist_m.ravel(), np.float32(max_dist_m))
        self._dist_flat = flat
        self.logp = np.log(self.prob(flat)).astype(np.float32)  # [h*w + 1]; last: outside
        self.log_outside = float(self.logp[-1])
        self.log_best = float(self.logp.max())

    def prob(self, dist_m: np.ndarray) -> np.ndarray:
        """p for end points at distances `dist_m` from the nearest obstacle."""
        s = self.sigma_hit_m
        gauss = np.exp(-0.5 * (dist_m / s) ** 2) / (math.sqrt(2 * math.pi) * s)
        return self.z_hit * gauss + self.z_rand / self.max_range_m

    def flat_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Index into `logp` of the cells holding points (x, y); outside the map -> H*W."""
        ix = np.floor((x - self.ox) / self.res).astype(np.int64)
        iy = np.floor((y - self.oy) / self.res).astype(np.int64)
        inside = (ix >= 0) & (ix < self.w) & (iy >= 0) & (iy < self.h)
        return np.where(inside, iy * self.w + ix, self.h * self.w)

    def log_prob(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """log p of end points at (x, y), any shape."""
        return self.logp[self.flat_index(x, y)]

    def distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance (m, capped at max_dist_m) from points to the nearest obstacle edge."""
        return self._dist_flat[self.flat_index(x, y)]

    def scan_log_likelihood(
        self, particles: np.ndarray, bx: np.ndarray, by: np.ndarray
    ) -> np.ndarray:
        """Sum of log p over beams for each particle.

        particles [N, 3] (x, y, theta, map frame); bx, by [K] beam end points in the robot
        frame (metres). Returns [N] float64. Work is chunked to bound memory at 20 000+
        particles.
        """
        n = particles.shape[0]
        out = np.empty(n, np.float64)
        if bx.size == 0:
            out[:] = 0.0
            return out
        bx32 = bx.astype(np.float32)[None, :]
        by32 = by.astype(np.float32)[None, :]
        inv_res = np.float32(1.0 / self.res)
        chunk = max(1, 400_000 // bx.size)
        for s in range(0, n, chunk):
            p = particles[s : s + chunk]
            c = np.cos(p[:, 2]).astype(np.float32)[:, None]
            si = np.sin(p[:, 2]).astype(np.float32)[:, None]
            px = ((p[:, 0] - self.ox) * inv_res).astype(np.float32)[:, None]
            py = ((p[:, 1] - self.oy) * inv_res).astype(np.float32)[:, None]
            gx = px + (c * bx32 - si * by32) * inv_res
            gy = py + (si * bx32 + c * by32) * inv_res
            ix = np.floor(gx).astype(np.int32)
            iy = np.floor(gy).astype(np.int32)
            inside = (ix >= 0) & (ix < self.w) & (iy >= 0) & (iy < self.h)
            idx = np.where(inside, iy * self.w + ix, self.h * self.w)
            out[s : s + chunk] = self.logp[idx].sum(axis=1, dtype=np.float64)
        return out


def obstacle_mask(grid: GridMap, unknown_edges: bool = True) -> np.ndarray:
    """OCCUPIED cells, plus UNKNOWN cells 4-adjacent to FREE ones when `unknown_edges`."""
    occ = grid.occ == OCCUPIED
    if not unknown_edges:
        return occ
    free = grid.occ == FREE
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))  # the 4 neighbours
    near_free = cv2.dilate(free.view(np.uint8), cross).view(bool)
    return occ | ((grid.occ == UNKNOWN) & near_free)


def _distance_cells(mask: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (cells, float64) from each True cell to the nearest False one:
    OpenCV's transform, as gridmap's navigable uses (scipy.ndimage would cost the localiser
    ~0.3 s of start-up and ~20 MB)."""
    return cv2.distanceTransform(
        np.ascontiguousarray(mask).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    ).astype(np.float64)


def edge_distance(
    grid: GridMap,
    obstacles: np.ndarray,
    max_dist_m: float,
    table_res_m: float,
    max_table_cells: int = 8_000_000,
    surface_inset_m: float = 0.0,
) -> np.ndarray:
    """|signed distance| (m) to the obstacle boundary on a lattice `k` times finer than the
    map (k = ceil(res / table_res_m), lowered so the table stays within max_table_cells),
    capped at max_dist_m; float32 [H*k, W*k]. Each map cell becomes k x k lattice cells and the
    distance is measured between lattice cell centres, less half a lattice cell, on both
    sides of the boundary (so a thin wall's middle is as far from free space as it really is),
    with the zero moved `surface_inset_m` inside the obstacles."""
    res = grid.resolution_m
    k = max(1, math.ceil(res / table_res_m - 1e-9))
    k = max(1, min(k, math.isqrt(max(1, max_table_cells // obstacles.size))))
    if not obstacles.any():
        h, w = obstacles.shape
        return np.full((h * k, w * k), max_dist_m, np.float32)
    obs = np.repeat(np.repeat(obstacles, k, axis=0), k, axis=1) if k > 1 else obstacles
    fres = res / k
    outside = _distance_cells(~obs) * fres - 0.5 * fres
    inside = _distance_cells(obs) * fres - 0.5 * fres
    d = np.abs(np.where(obs, -inside, outside) + surface_inset_m)
    return np.minimum(d, max_dist_m).astype(np.float32)
