"""Static obstacles the obstacle watch reports while the map is being built.

Each patch is kept as map-frame geometry (a polygon or points, m) and burnt into every grid
built afterwards, since the grid's origin and size change as the map grows.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from common.gridmap import OCCUPIED, GridMap

MAX_POINTS = 200_000
MAX_AREA_M2 = 4.0


class PatchRefused(ValueError):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


def patch_geometry(patch: Mapping[str, Any]) -> tuple[bool, np.ndarray]:
    """(is_polygon, N x 2 map-frame metres) of a MapPatch; raises PatchRefused."""
    has_poly, has_pts = patch.get("polygon") is not None, patch.get("points") is not None
    if has_poly == has_pts:
        raise PatchRefused("BAD_FIELD", "a patch needs exactly one of 'polygon' or 'points'")
    try:
        xy = np.asarray(patch["polygon" if has_poly else "points"], dtype=np.float64)
    except (TypeError, ValueError):
        raise PatchRefused("BAD_FIELD", "the geometry must be a list of [x, y] numbers") from None
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < (3 if has_poly else 1):
        raise PatchRefused("BAD_FIELD", f"geometry of shape {list(xy.shape)} is not [N, 2]")
    if len(xy) > MAX_POINTS or not np.isfinite(xy).all():
        raise PatchRefused("BAD_FIELD", "too many points, or NaN / infinite coordinates")
    if has_poly:
        x, y = xy[:, 0], xy[:, 1]
        area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        if area > MAX_AREA_M2:
            raise PatchRefused("TOO_LARGE", f"polygon area {area:.2f} m^2 > {MAX_AREA_M2}")
    return has_poly, xy


def burn(grid: GridMap, patches: list[tuple[bool, np.ndarray]]) -> None:
    """Mark every patch's cells OCCUPIED in `grid` (in place); parts outside it are clipped."""
    if not patches:
        return
    h, w = grid.shape
    img = np.zeros((h, w), np.uint8)
    o = np.asarray(grid.origin_xy_m)
    for is_poly, xy in patches:
        cells = np.floor((xy - o) / grid.resolution_m).astype(np.int32)
        if is_poly:
            cv2.fillPoly(img, [cells], 1)
        else:
            ok = (cells[:, 0] >= 0) & (cells[:, 1] >= 0) & (cells[:, 0] < w) & (cells[:, 1] < h)
            img[cells[ok, 1], cells[ok, 0]] = 1
    grid.occ[img > 0] = OCCUPIED
    grid.invalidate()
