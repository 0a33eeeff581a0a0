"""A scan's map made to agree with an occupancy grid ray-cast from the same sensor.

A TSDF volume only updates the voxels near the surfaces each frame sees, so nothing clears a
voxel that a later frame sees through: a person who walked past stays in the cloud as a trail
of obstacles, and the smeared edge of a surface seen at a grazing angle stays too. A 2-D
occupancy grid cast from the same depth rays (the mapper's map: each beam clears the cells up
to its first return below robot height) has exactly that evidence. Given one, in the scan's
frame (`GridMap` cells, m):

- `carve`: obstacle points in a cell the rays saw free are dropped (before the floor near
  obstacles is cut away, so a trail does not take its floor with it);
- `fuse`: the map's free cells are those the rays saw free (the floor the scan lost at a
  grazing angle too), but the scan's obstacles; its obstacles are the scan's and the cells the
  rays hit. Floor only the scan has stays unknown: a table leg thinner than a cell that both
  missed is then still kept clear of by the cell beside it the rays never saw.
"""

from __future__ import annotations

import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap


def carve(points_map: np.ndarray, map_to_rays: np.ndarray, rays: GridMap) -> np.ndarray:
    """Mask of the points (float [N, 3], map frame) that lie in a cell `rays` saw free;
    `map_to_rays` (4x4) takes map-frame points into the rays' frame."""
    xy = points_map[:, :3] @ map_to_rays[:2, :3].T + map_to_rays[:2, 3]
    return rays.lookup(rays.occ, xy, UNKNOWN) == FREE


def fuse(grid: GridMap, map_to_rays: np.ndarray, rays: GridMap) -> tuple[GridMap, int, int, int]:
    """`grid` (map frame) fused with the rays, each map cell looked up at its centre: OCCUPIED
    where either has an obstacle, else FREE where the rays saw free, else UNKNOWN. Also the
    counts of cells made occupied, made free, and free in `grid` left unknown."""
    xy = grid.cell_centres() @ map_to_rays[:2, :2].T + map_to_rays[:2, 3]
    seen = rays.lookup(rays.occ, xy, UNKNOWN).reshape(grid.shape)
    occ = np.full(grid.shape, UNKNOWN, np.int8)
    occ[seen == FREE] = FREE
    occ[(grid.occ == OCCUPIED) | (seen == OCCUPIED)] = OCCUPIED
    hit = int(((seen == OCCUPIED) & (grid.occ != OCCUPIED)).sum())
    clear = int(((occ == FREE) & (grid.occ != FREE)).sum())
    unseen = int(((grid.occ == FREE) & (occ == UNKNOWN)).sum())
    return GridMap(occ, grid.resolution_m, grid.origin_xy_m), hit, clear, unseen
