"""Euclidean clustering of a blocking obstacle and its map patch (thesis 4.4.2).

The blocking points are only the part of an obstacle inside the corridor; the whole obstacle
is every band point connected to them (points closer than `tolerance_m` form one cluster, as
PCL's Euclidean cluster extraction does). Clusters are found as connected components of an
occupancy grid of cell `tolerance_m` (8-neighbours), which links points up to about
2 * tolerance apart and costs one connected-components pass instead of a neighbour search per
point. OpenCV does both that and the hull: the watch needs nothing of scipy (~0.7 s of start-up
and ~50 MB for ndimage and spatial).
"""

from __future__ import annotations

import cv2
import numpy as np


def obstacle_cluster(
    xy: np.ndarray,
    blocking: np.ndarray,
    tolerance_m: float = 0.05,
    max_extent_m: float = 1.5,
    min_points: int = 1,
) -> np.ndarray:
    """Indices into `xy` [N, 2] of the clusters that hold blocking points (`blocking`: bool [N]).

    Only points within `max_extent_m` of the blocking points' bounding box are considered, so a
    box standing against a wall does not pull in the whole wall. Clusters with fewer than
    `min_points` blocking points are noise and left out."""
    if not blocking.any():
        return np.zeros(0, dtype=np.int64)
    b = xy[blocking]
    lo = b.min(axis=0) - max_extent_m
    hi = b.max(axis=0) + max_extent_m
    near = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1))
    cells = np.floor((xy[near] - lo) / tolerance_m).astype(np.int64)
    shape = tuple(int(v) for v in cells.max(axis=0) + 1)
    occ = np.zeros(shape, dtype=bool)
    occ[cells[:, 0], cells[:, 1]] = True
    _, labels = cv2.connectedComponents(occ.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    point_label = labels[cells[:, 0], cells[:, 1]]
    hits = np.bincount(point_label[blocking[near]], minlength=int(labels.max()) + 1)
    keep = np.flatnonzero(hits >= max(1, min_points))
    keep = keep[keep > 0]
    return near[np.isin(point_label, keep)]


def patch_polygon(xy_map: np.ndarray, margin_m: float = 0.05) -> list[list[float]]:
    """Convex hull (counter-clockwise, map frame) of the points grown by `margin_m` in x and y.

    The camera sees only an obstacle's near face, which in 2D is nearly a line: growing every
    point into a small square gives the hull an area and covers the depth noise."""
    if len(xy_map) == 0:
        raise ValueError("no points to make a patch polygon from")
    m = float(margin_m)
    grown = (xy_map[:, None, :] + np.array([[-m, -m], [m, -m], [m, m], [-m, m]])).reshape(-1, 2)
    # indices, not points: OpenCV's points would be float32; counter-clockwise with y up
    at = cv2.convexHull(grown.astype(np.float32), clockwise=False, returnPoints=False)
    hull = grown[at.ravel()]
    x, y = hull[:, 0], hull[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if len(hull) < 3 or area <= 0:  # margin 0 and collinear points
        raise ValueError("the patch points span no area; use a margin > 0")
    return [[float(px), float(py)] for px, py in hull]
