"""How well a SLAM map overlays a reference map of the same building (e.g. one built from the
log's corrected poses): the SLAM map's occupied cells are moved by the SE(2) alignment of its
trajectory onto the reference poses, and each is scored by its distance to the nearest occupied
cell of the reference."""

from __future__ import annotations

import math

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap


def _occupied_xy(grid: GridMap) -> np.ndarray:
    iy, ix = np.nonzero(grid.occ == OCCUPIED)
    ox, oy = grid.origin_xy_m
    return np.column_stack(
        [ox + (ix + 0.5) * grid.resolution_m, oy + (iy + 0.5) * grid.resolution_m]
    )


def moved(xy: np.ndarray, rot: float, t: np.ndarray) -> np.ndarray:
    c, s = math.cos(rot), math.sin(rot)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1] + t[0], s * xy[:, 0] + c * xy[:, 1] + t[1]])


def overlay_distances(grid: GridMap, rot: float, t: np.ndarray, ref: GridMap) -> np.ndarray:
    """Distance (m) from each occupied cell of `grid`, moved by (rot, t), to the nearest
    occupied cell of `ref` (cells outside `ref` count as inf)."""
    xy = moved(_occupied_xy(grid), rot, t)
    wall = (ref.occ == OCCUPIED).view(np.uint8)
    dist = cv2.distanceTransform(1 - wall, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * ref.resolution_m
    ix = np.floor((xy[:, 0] - ref.origin_xy_m[0]) / ref.resolution_m).astype(np.int64)
    iy = np.floor((xy[:, 1] - ref.origin_xy_m[1]) / ref.resolution_m).astype(np.int64)
    inside = (ix >= 0) & (ix < ref.shape[1]) & (iy >= 0) & (iy < ref.shape[0])
    out = np.full(len(xy), np.inf)
    out[inside] = dist[iy[inside], ix[inside]]
    return out


def overlay_image(grid: GridMap, rot: float, t: np.ndarray, ref: GridMap) -> np.ndarray:
    """BGR image on the reference's cells (north up): reference walls black, free white, the
    SLAM map's walls red on top."""
    img = np.full((*ref.shape, 3), 200, np.uint8)
    img[ref.occ == FREE] = 255
    img[ref.occ == OCCUPIED] = 0
    xy = moved(_occupied_xy(grid), rot, t)
    ix = np.floor((xy[:, 0] - ref.origin_xy_m[0]) / ref.resolution_m).astype(np.int64)
    iy = np.floor((xy[:, 1] - ref.origin_xy_m[1]) / ref.resolution_m).astype(np.int64)
    ok = (ix >= 0) & (ix < ref.shape[1]) & (iy >= 0) & (iy < ref.shape[0])
    img[iy[ok], ix[ok]] = (0, 0, 230)
    return np.ascontiguousarray(np.flipud(img))
