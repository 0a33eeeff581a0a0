"""Virtual laser: a DepthFrame becomes a RangeScan, as depthimage_to_laserscan does.

For every beam (about one per image column), the nearest surface whose height lies inside a
band of `band_m` (full width) centred on the sensor height; range is the horizontal distance
from the camera, the scan origin being `mount.forward_m` ahead of the rotation centre. A beam
holds several pixels (the band's rows): its range is the mean of the returns within
`SURFACE_TOL_M` or `SURFACE_TOL_FRAC` of the nearest one, not the nearest itself, because the
minimum of a few noisy samples is short by one to two sigma (0.5 cm at 1 m, 2.4 cm at 5 m
for the Kinect), a bias that shifts a scan-matched pose towards what it sees ahead. Angles
are counter-clockwise from the robot's +x, so the image's right edge gives `angle_min`. The
mount's pitch is taken into account exactly: each pixel's horizontal bearing, horizontal range
per metre of depth and height per metre of depth are constants of the intrinsics and pitch,
precomputed once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from common.camera import camera_of
from common.messages import DepthFrame, RangeScan

DEFAULT_BAND_M = 0.06  # the thesis measures "the first obstacle in a 6 cm band"
# returns this close behind a beam's nearest one are the same surface (Kinect sigma: 4 cm at
# 5 m); a leg in front of a wall is a separate, nearer surface
SURFACE_TOL_M = 0.05
SURFACE_TOL_FRAC = 0.03


@dataclass(frozen=True)
class LaserGeometry:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pitch_rad: float
    band_m: float
    min_range_m: float
    max_range_m: float
    beams: int = 0  # 0: as many as the columns' bearing spacing allows, so none is empty


class VirtualLaser:
    """Precomputed depth-image-to-scan projection for one camera geometry."""

    def __init__(self, g: LaserGeometry) -> None:
        if g.band_m <= 0 or g.beams == 1 or g.beams < 0:
            raise ValueError(f"band_m must be > 0 and beams >= 2, got {g.band_m}, {g.beams}")
        self.g = g
        u, v = np.meshgrid(
            np.arange(g.width, dtype=np.float64), np.arange(g.height, dtype=np.float64)
        )
        a = (u - g.cx) / g.fx
        b = (v - g.cy) / g.fy
        cp, sp = math.cos(g.pitch_rad), math.sin(g.pitch_rad)
        fwd = cp - b * sp  # robot +x per metre of depth
        left = -a  # robot +y per metre of depth
        up = -sp - b * cp  # height above the camera per metre of depth
        # only pixels that can fall in the band at some depth within range are ever looked at
        zmin = max(g.min_range_m, 1e-3)
        cand = np.flatnonzero(((np.abs(up) * zmin) <= g.band_m / 2).ravel() & (fwd.ravel() > 0))
        if cand.size == 0:
            raise ValueError("no pixel of this camera can see the height band (pitch too steep?)")
        bearing = np.arctan2(left.ravel()[cand], fwd.ravel()[cand])
        self.angle_min = float(bearing.min())
        self.angle_max = float(bearing.max())
        span = self.angle_max - self.angle_min
        beams = g.beams
        if beams == 0:
            # bearing of each column on the horizon row; the widest gap between neighbouring
            # columns (at the image centre) is the finest increment that leaves no beam empty
            col = np.arctan(-(np.arange(g.width) - g.cx) / g.fx * cp)
            beams = math.floor(span / float(np.abs(np.diff(col)).max()) + 1e-9) + 1
        self.beams = beams
        self.angle_increment = span / (beams - 1)
        beam = np.rint((bearing - self.angle_min) / self.angle_increment).astype(np.int64)
        order = np.argsort(beam, kind="stable")
        self._pix = cand[order]
        beam = beam[order]
        self._beams_hit, self._starts = np.unique(beam, return_index=True)
        self._counts = np.diff(np.append(self._starts, beam.size))
        self._k = np.hypot(fwd, left).ravel()[self._pix].astype(np.float32)
        self._up = up.ravel()[self._pix].astype(np.float32)
        self.range_min_m = g.min_range_m
        self.range_max_m = float(g.max_range_m * self._k.max())

    def ranges(self, depth_mm: np.ndarray) -> np.ndarray:
        """float32 [beams] horizontal ranges (m), NaN = no return in the band."""
        g = self.g
        if depth_mm.shape != (g.height, g.width):
            raise ValueError(f"depth_mm shape {depth_mm.shape} != ({g.height}, {g.width})")
        z = depth_mm.ravel()[self._pix].astype(np.float32) * np.float32(0.001)
        r = z * self._k
        ok = (z > 0) & (np.abs(z * self._up) <= g.band_m / 2) & (r >= g.min_range_m)
        r = np.where(ok, r, np.float32(np.inf))
        nearest = np.repeat(np.minimum.reduceat(r, self._starts), self._counts)
        near = ok & (r <= nearest + np.maximum(SURFACE_TOL_M, SURFACE_TOL_FRAC * nearest))
        total = np.add.reduceat(np.where(near, r, np.float32(0)), self._starts)
        n = np.add.reduceat(near.astype(np.int32), self._starts)
        out = np.full(self.beams, np.nan, dtype=np.float32)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[self._beams_hit] = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        return out


@lru_cache(maxsize=16)
def laser_for(g: LaserGeometry) -> VirtualLaser:
    return VirtualLaser(g)


def geometry_of(
    frame: DepthFrame, band_m: float = DEFAULT_BAND_M, beams: int | None = None
) -> LaserGeometry:
    """The laser geometry of a DepthFrame; a missing field raises ValueError naming it."""
    c = camera_of(frame)
    return LaserGeometry(
        c.width,
        c.height,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        c.pitch_rad,
        float(band_m),
        c.min_range_m,
        c.max_range_m,
        int(beams if beams is not None else 0),
    )


def depth_to_scan(
    frame: DepthFrame,
    band_m: float = DEFAULT_BAND_M,
    beams: int | None = None,
    frame_id: str | None = None,
) -> RangeScan:
    """The RangeScan of a DepthFrame.

    By default the beam spacing is the bearing spacing of the image's central columns (about
    0.9 beams per column), so no beam is empty for lack of pixels; a larger `beams` leaves
    some beams NaN, as depthimage_to_laserscan does.
    """
    laser = laser_for(geometry_of(frame, band_m, beams))
    return {
        "stamp_ns": int(frame["stamp_ns"]),
        "seq": int(frame["seq"]),
        "frame_id": frame_id if frame_id is not None else str(frame["frame_id"]),
        "angle_min": laser.angle_min,
        "angle_increment": laser.angle_increment,
        "range_min_m": laser.range_min_m,
        "range_max_m": laser.range_max_m,
        "ranges_m": laser.ranges(np.asarray(frame["depth_mm"])),
        "origin_forward_m": float(frame["mount"]["forward_m"]),
    }
