"""Clearance penalty: how much a navigable cell costs for being close to non-navigable space.

`clearance_m` of a navigable cell is the distance from its centre to the edge of the nearest
non-navigable cell (cells outside the grid count as non-navigable). Navigability already keeps
the robot's radius from obstacles, so this is clearance *beyond* the minimum. The penalty falls
linearly from 1 at the navigable border to 0 at `range_m` and beyond, so paths move to the middle
of passages narrower than 2 * range_m and run `range_m` from walls in wider ones.
"""

from __future__ import annotations

import cv2
import numpy as np


def clearance_m(nav: np.ndarray, resolution_m: float) -> np.ndarray:
    """float32 [H, W]: metres from each navigable cell centre to the nearest blocked cell edge;
    0 on non-navigable cells."""
    padded = np.zeros((nav.shape[0] + 2, nav.shape[1] + 2), np.uint8)
    padded[1:-1, 1:-1] = nav
    # exact Euclidean distance (in cells) to the nearest zero pixel, between cell centres
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    out = (dist - 0.5) * float(resolution_m)
    out[~nav] = 0.0
    return out.astype(np.float32, copy=False)


def clearance_penalty(nav: np.ndarray, resolution_m: float, range_m: float) -> np.ndarray:
    """float64 [H, W] in [0, 1]: 1 - clearance/range_m, clipped; 0 everywhere if range_m <= 0."""
    if range_m <= 0:
        return np.zeros(nav.shape, np.float64)
    pen = 1.0 - clearance_m(nav, resolution_m).astype(np.float64) / range_m
    np.clip(pen, 0.0, 1.0, out=pen)
    pen[~nav] = 1.0
    return pen
