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
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from common.camera import FrameCamera, camera_of
from common.messages import DepthFrame


@dataclass(frozen=True)
class CameraGeometry(FrameCamera):
    """Everything the projection depends on: one DepthFrame's intrinsics, mount and ranges."""

    @classmethod
    def of_frame(cls, frame: DepthFrame) -> CameraGeometry:
        """The geometry of a DepthFrame; a missing field raises ValueError naming it."""
        return cls(**vars(camera_of(frame)))  # asdict deep-copies: 0.4 ms a frame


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
        cp, sp = math.cos(g.pitch_rad), math.sin(g.pitch_rad)
        fa, fb, fc = (float(f) for f in floor)
        h0 = g.height_m - fa * g.forward_m - fc  # camera height above the floor
        rows, cols = len(range(0, g.height, stride)), len(range(0, g.width, stride))
        self._lo = np.empty(rows * cols, np.uint16)
        self._hi = np.empty(rows * cols, np.uint16)
        self._fwd = np.empty(rows * cols, np.float32)
        self._left = np.empty(rows * cols, np.float32)
        self._up = np.empty(rows * cols, np.float32)
        _band_table(
            np.arange(0, g.width, stride, dtype=np.float64),
            np.arange(0, g.height, stride, dtype=np.float64),
            (g.cx, g.cy, g.fx, g.fy, cp, sp, fa, fb, h0),
            (g.min_range_m, g.max_range_m, z_min_m, z_min_per_m2, z_max_m),
            self._lo,
            self._hi,
            self._fwd,
            self._left,
            self._up,
        )
        self._h0 = h0
        self.pixels = rows * cols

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


def warm_up() -> None:
    """Load (or compile, on a fresh checkout) the compiled band table before the first frame."""
    DepthProjector(CameraGeometry(4, 3, 2.0, 2.0, 1.5, 1.0, 0.25, 0.0, 0.0, 0.5, 5.5), 0.02, 0.33)


@njit(cache=True)
def _band_table(us, vs, ray, limits, lo_out, hi_out, fwd_out, left_out, up_out):  # type: ignore[no-untyped-def]
    """Per pixel of the grid `vs` x `us` (row-major): its ray (robot +x, +y and height gain per
    metre of depth, float32) and the uint16 depth interval [lo, hi] (mm) of the band
    z_min + m2 z^2 <= h0 + z up <= z_max within [min_range, max_range]; lo 65535, hi 0 where
    none. One compiled pass (float64): a new floor costs ~1 ms, not the ~30 numpy passes."""
    cx, cy, fx, fy, cp, sp, fa, fb, h0 = ray
    zmin_range, zmax_range, m0, m2, z_max = limits
    i = 0
    for v in vs:
        b = (v - cy) / fy
        fwd = cp - b * sp
        up_row = (-sp - b * cp) - fa * fwd
        for u in us:
            left = -((u - cx) / fx)
            up = up_row - fb * left
            lo, hi = zmin_range, zmax_range
            empty = False
            # the top of the band: z_max
            if up > 1e-12:
                hi = min(hi, (z_max - h0) / up)
            elif up < -1e-12:
                lo = max(lo, (z_max - h0) / up)
            elif h0 > z_max:
                empty = True
            # its bottom, above the floor: h0 + z up >= m0 + m2 z^2
            if m2 == 0.0:
                if up > 1e-12:
                    lo = max(lo, (m0 - h0) / up)
                elif up < -1e-12:
                    hi = min(hi, (m0 - h0) / up)
                elif h0 < m0:
                    empty = True
            else:  # between the roots of m2 z^2 - up z + (m0 - h0); their stable form
                bq, cq = -up, m0 - h0
                disc = bq * bq - 4.0 * m2 * cq
                if disc < 0:
                    empty = True
                else:
                    q = -0.5 * (bq + math.copysign(math.sqrt(disc), bq))
                    r1 = q / m2
                    r2 = cq / q if q != 0 else 0.0
                    lo, hi = max(lo, min(r1, r2)), min(hi, max(r1, r2))
            lo_mm = math.ceil(min(max(lo, 0.0), 65.535) * 1000.0)
            hi_mm = math.floor(min(max(hi, 0.0), 65.535) * 1000.0)
            if empty or hi_mm < lo_mm:
                lo_out[i], hi_out[i] = 65535, 0
            else:
                lo_out[i], hi_out[i] = max(lo_mm, 1), hi_mm  # 0 = no return
            fwd_out[i], left_out[i], up_out[i] = fwd, left, up
            i += 1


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
