"""The watch's view drawn on the depth image: floor, height band and corridor hits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

FLOOR_BGR = (60, 160, 60)  # green: the floor under the band
BAND_BGR = (0, 200, 255)  # amber: in the height band (could block), outside every corridor
HIT_BGR = (40, 40, 255)  # red: in the band and in a corridor
NO_RETURN_BGR = (80, 0, 40)  # dark blue: no depth


def full_size(mask: np.ndarray, stride: int, shape: tuple[int, int]) -> np.ndarray:
    """A mask over the strided grid as a full-size image mask (each sample a stride block)."""
    big = np.repeat(np.repeat(mask, stride, axis=0), stride, axis=1)
    return big[: shape[0], : shape[1]]


def draw(
    depth_mm: np.ndarray,
    floor: np.ndarray,
    band: np.ndarray,
    hits: np.ndarray,
    out: Path,
    max_range_m: float = 5.5,
) -> None:
    """Write a PNG of the depth image (grey, near is bright) with the full-size bool masks
    `floor`, `band` and `hits` tinted over it; raises OSError when it cannot be written."""
    import cv2

    grey = 255.0 - np.clip(depth_mm / (max_range_m * 1000.0), 0.0, 1.0) * 200.0
    img = np.repeat(grey.astype(np.uint8)[..., None], 3, axis=2)
    img[depth_mm == 0] = NO_RETURN_BGR
    for mask, bgr in ((floor, FLOOR_BGR), (band, BAND_BGR), (hits, HIT_BGR)):
        img[mask] = (0.35 * img[mask] + 0.65 * np.array(bgr)).astype(np.uint8)
    if not cv2.imwrite(str(out), img):
        raise OSError(f"{out}: cannot write the image")
