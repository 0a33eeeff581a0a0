"""PNG picture of a plan: the map, the raw A* path and the smoothed path (OpenCV)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap

# BGR
_FREE = (255, 255, 255)
_UNKNOWN = (160, 160, 160)
_OCCUPIED = (0, 0, 0)
_NAVIGABLE = (215, 245, 215)
_RAW = (40, 40, 220)  # red
_SMOOTH = (40, 170, 40)  # green
_REJECTED = (220, 90, 30)  # blue: a smoothed path that was refused


def draw_plan(
    grid: GridMap,
    path: str | os.PathLike[str],
    *,
    nav: np.ndarray | None = None,
    raw_xy: Sequence[Sequence[float]] = (),
    smooth_xy: Sequence[Sequence[float]] = (),
    rejected_xy: Sequence[Sequence[float]] = (),
    bad_cells: Sequence[tuple[int, int]] = (),
    max_side_px: int = 1600,
) -> None:
    """Write a PNG: free white, unknown grey, occupied black, navigable light green, raw path
    red, smoothed path green with its waypoints, a refused smoothed path blue with the cells it
    touched marked. North (+y) is up."""
    h, w = grid.shape
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _UNKNOWN
    img[grid.occ == FREE] = _FREE
    img[grid.occ == OCCUPIED] = _OCCUPIED
    if nav is not None:
        img[nav] = _NAVIGABLE
    for ix, iy in bad_cells:
        if 0 <= iy < h and 0 <= ix < w:
            img[iy, ix] = (0, 0, 255)
    scale = max(1, min(8, max_side_px // max(h, w)))
    img = np.ascontiguousarray(
        cv2.resize(np.flipud(img), (w * scale, h * scale), interpolation=cv2.INTER_NEAREST),
        dtype=np.uint8,
    )

    def to_px(xy: Sequence[Sequence[float]]) -> np.ndarray:
        a = np.asarray(xy, np.float64).reshape(-1, 2)
        col = (a[:, 0] - grid.origin_xy_m[0]) / grid.resolution_m * scale
        row = (h - (a[:, 1] - grid.origin_xy_m[1]) / grid.resolution_m) * scale
        return np.round(np.stack([col, row], axis=1)).astype(np.int32)

    thick = max(1, scale // 2)
    for xy, colour in ((rejected_xy, _REJECTED), (raw_xy, _RAW), (smooth_xy, _SMOOTH)):
        if len(xy) >= 2:
            cv2.polylines(img, [to_px(xy)], False, colour, thick, cv2.LINE_AA)
    if len(smooth_xy):
        if len(smooth_xy) <= 60:  # turning points; a dense curve (gradient) is drawn as a line
            for p in to_px(smooth_xy):
                cv2.circle(img, (int(p[0]), int(p[1])), thick + 2, _SMOOTH, -1, cv2.LINE_AA)
        ends = to_px([smooth_xy[0], smooth_xy[-1]])
        cv2.circle(img, tuple(int(v) for v in ends[0]), thick + 5, (0, 140, 255), 2)  # start
        cv2.drawMarker(
            img, tuple(int(v) for v in ends[1]), (200, 0, 200), cv2.MARKER_CROSS, thick * 4 + 10, 2
        )  # goal
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
