"""Depth image → points in the robot frame, keeping only the robot's height band.

Robot frame: x forward, y left, z up from the floor, origin on the floor under the rotation
centre. Camera optical frame: x right, y down, z forward (depth = z). The camera sits
`forward_m` ahead of the rotation centre, `height_m` above the floor, pitched down by
`pitch_rad`.

Per pixel (u, v), a point at depth z (m) lies at
    x = forward_m + z * fwd(u, v),  y = z * left(u, v),  h = height_m + z * up(u, v)
with fwd, left, up constants of the intrinsics and pitch. Because h is linear in z, the test
"floor + z_min_m <= h <= z_max_m and min_range <= z <= max_range" is one depth interval per
pixel: it is precomputed as two uint16 limits, so a frame costs two comparisons on the raw
uint16 image before any float work, which is done only on the kept pixels.

The floor need not be the calibrated z = 0: with a refitted floor z_f = a x + b y + c, the
height above it is (height_m - a forward_m - c) + z (up - a fwd - b left), still linear in z.
The lower bound may grow with depth, z_min_m + z_min_per_m2 * z^2 (depth noise grows with
z^2): the band is then a quadratic inequality in z, still one interval per pixel.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from common.camera import FrameCamera, camera_of
from common.messages import DepthFrame


@dataclass(frozen=True)
class CameraGeometry(FrameCamera):
    """Everything the projection depends on: one DepthFrame's intrinsics, mount and ranges."""

    @classmethod
    def of_frame(cls, frame: DepthFrame) -> CameraGeometry:
        """The geometry of a DepthFrame; a missing field raises ValueError naming it."""
        return cls(**asdict(camera_of(frame)))


Floor = tuple[float, float, float]  # (a, b, c): floor height z_f = a x + b y + c, robot frame, m


class DepthProjector:
    """Precomputed rays of one camera geometry; `points()` maps a depth image to the band
    z_min_m + z_min_per_m2 * depth^2 <= height above `floor` <= z_max_m."""

    def __init__(
        self,
        g: CameraGeometry,
        z_min_m: float,
        z_max_m: float,
        stride: int = 1,
        floor: Floor = (0.0, 0.0, 0.0),
        z_min_per_m2: float = 0.0,
    ) -> None:
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if not z_max_m > z_min_m:
            raise ValueError(f"z_max_m ({z_max_m}) must exceed z_min_m ({z_min_m})")
        if z_min_per_m2 < 0:
            raise ValueError(f"z_min_per_m2 must be >= 0, got {z_min_per_m2}")
        self.g, self.stride = g, stride
        self.z_min_m, self.z_max_m = z_min_m, z_max_m
        u, v = np.meshgrid(
            np.arange(0, g.width, stride, dtype=np.float64),
            np.arange(0, g.height, stride, dtype=np.float64),
        )
        a = (u - g.cx) / g.fx
        b = (v - g.cy) / g.fy
        cp, sp = math.cos(g.pitch_rad), math.sin(g.pitch_rad)
        fwd = (cp - b * sp).ravel()
        left = (-a).ravel()
        fa, fb, fc = (float(f) for f in floor)
        up = (-sp - b * cp).ravel() - fa * fwd - fb * left  # height gain per metre of depth
        h0 = g.height_m - fa * g.forward_m - fc  # camera height above the floor
        lo = np.full(up.shape, g.min_range_m)
        hi = np.full(up.shape, g.max_range_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            z_at_max = (z_max_m - h0) / up  # depth where the ray crosses the top
        rising, falling = up > 1e-12, up < -1e-12
        hi = np.where(rising, np.minimum(hi, z_at_max), hi)
        lo = np.where(falling, np.maximum(lo, z_at_max), lo)
        level = ~(rising | falling)
        outside = level & (h0 > z_max_m)
        lo_b, hi_b, empty_b = _above_floor(up, h0, z_min_m, z_min_per_m2)
        lo, hi = np.maximum(lo, lo_b), np.minimum(hi, hi_b)
        lo_mm = np.ceil(np.clip(lo, 0.0, 65.535) * 1000.0)
        hi_mm = np.floor(np.clip(hi, 0.0, 65.535) * 1000.0)
        empty = outside | empty_b | (hi_mm < lo_mm)
        lo_mm = np.maximum(lo_mm, 1.0)  # 0 = no return
        self._lo = np.where(empty, 65535, lo_mm).astype(np.uint16)
        self._hi = np.where(empty, 0, hi_mm).astype(np.uint16)
        self._fwd = fwd.astype(np.float32)
        self._left = left.astype(np.float32)
        self._up = up.astype(np.float32)
        self._h0 = h0
        self.pixels = int(up.size)

    def mask(self, depth_mm: np.ndarray) -> np.ndarray:
        """bool [rows, cols] over the strided pixel grid: the pixels `points()` keeps (in the
        same row-major order as its points)."""
        d = depth_mm[:: self.stride, :: self.stride]
        return (d >= self._lo.reshape(d.shape)) & (d <= self._hi.reshape(d.shape))

    def points(self, depth_mm: np.ndarray) -> np.ndarray:
        """float32 [N, 3] robot-frame points (x, y, height above the floor) in the band."""
        g = self.g
        if depth_mm.shape != (g.height, g.width):
            raise ValueError(f"depth_mm shape {depth_mm.shape} != ({g.height}, {g.width})")
        d = depth_mm[:: self.stride, :: self.stride].ravel()
        idx = np.flatnonzero((d >= self._lo) & (d <= self._hi))
        z = d[idx].astype(np.float32) * np.float32(0.001)
        out = np.empty((idx.size, 3), dtype=np.float32)
        np.multiply(z, self._fwd[idx], out=out[:, 0])
        out[:, 0] += np.float32(g.forward_m)
        np.multiply(z, self._left[idx], out=out[:, 1])
        np.multiply(z, self._up[idx], out=out[:, 2])
        out[:, 2] += np.float32(self._h0)
        return out


def _above_floor(
    up: np.ndarray, h0: float, m0: float, m2: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ray, the depth interval [lo, hi] where h0 + z up >= m0 + m2 z^2, and where none."""
    n = up.shape
    if m2 == 0.0:
        with np.errstate(divide="ignore", invalid="ignore"):
            z_at = (m0 - h0) / up
        rising, falling = up > 1e-12, up < -1e-12
        lo = np.where(rising, z_at, 0.0)
        hi = np.where(falling, z_at, np.inf)
        empty = ~(rising | falling) & (h0 < m0)
        return lo, hi, empty
    # m2 z^2 - up z + (m0 - h0) <= 0 between its roots; stable form of the two roots
    bq, cq = -up, m0 - h0
    disc = bq * bq - 4.0 * m2 * cq
    empty = disc < 0
    q = -0.5 * (bq + np.copysign(np.sqrt(np.maximum(disc, 0.0)), bq))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / m2
        r2 = np.where(q != 0, cq / q, 0.0)
    lo, hi = np.minimum(r1, r2), np.maximum(r1, r2)
    return np.where(empty, np.inf, lo), np.where(empty, 0.0, hi), empty | np.zeros(n, bool)


@lru_cache(maxsize=8)
def projector_for(
    g: CameraGeometry,
    z_min_m: float,
    z_max_m: float,
    stride: int = 1,
    floor: Floor = (0.0, 0.0, 0.0),
    z_min_per_m2: float = 0.0,
) -> DepthProjector:
    return DepthProjector(g, z_min_m, z_max_m, stride, floor, z_min_per_m2)
