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

The floor tells what the band cannot: a beam without a return (the wall beyond the depth
range) is still clear as far as the floor is seen along it. A pixel below the horizon sees
the floor at a depth fixed by the mount (`height_m`); `floor_ranges` gives, per beam, the
farthest horizontal range at which one of its pixels returns that depth (within
`FLOOR_TOL_M` plus the noise's growth with depth), NaN where none does. A line of sight to
the floor passes below the band everywhere before it, so whatever stands on the floor as high
as the band blocks it.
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
# a return within this of the floor's depth (plus FLOOR_TOL_QUAD * depth^2, the Kinect's noise
# growth) is the floor: 6-8 mm in height at 1-2 m, so the foot of a face standing on the floor
# reads as floor for a few cm beyond it
FLOOR_TOL_M = 0.03
FLOOR_TOL_QUAD = 0.005
# a beam must see the floor within this of the nearest floor it can see, or it has no floor
# range: an obstacle inside the depth range's blind zone hides that floor, and nothing else
# tells it is there (a low one, under the band, would be cleared over)
FLOOR_NEAR_M = 0.3
# obstacles to robot height: a return this high above the floor (plus OBSTACLE_QUAD * depth^2)
# up to `LaserGeometry.top_m`, seen by at least OBSTACLE_MIN_PIXELS pixels of a beam; both
# passes look at that many of the image's rows, whatever its resolution (an obstacle is many
# rows tall; the floor's far end thins out anyway)
OBSTACLE_MIN_M = 0.05
OBSTACLE_QUAD = 0.0015
OBSTACLE_MIN_PIXELS = 2
OBSTACLE_ROWS = 120
FLOOR_ROWS = 240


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
    height_m: float = 0.0  # the camera above the floor; 0: no floor or obstacle ranges
    top_m: float = 0.33  # obstacles up to this height above the floor (robot 0.28 m + margin)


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
        k = np.hypot(fwd, left).ravel()
        self._fwd, self._left = fwd.ravel(), left.ravel()
        self.band = self._by_beam(cand)
        self._k = k[self.band[0]].astype(np.float32)
        self._up = up.ravel()[self.band[0]].astype(np.float32)
        self.range_min_m = g.min_range_m
        self.range_max_m = float(g.max_range_m * self._k.max())
        self._floor(g, k, up)
        rows = _rows(g, OBSTACLE_ROWS)
        self.obstacle = self._by_beam(np.flatnonzero(rows & (self._fwd > 0) & (g.height_m > 0)))
        self._obst_k = k[self.obstacle[0]].astype(np.float32)
        self._obst_up = up.ravel()[self.obstacle[0]].astype(np.float32)

    def _by_beam(self, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`pix` (flat pixel indices) sorted by beam, those outside the beams dropped: (pixels,
        the beams that have any, where each beam's run starts, its length)."""
        bearing = np.arctan2(self._left[pix], self._fwd[pix])
        beam = np.rint((bearing - self.angle_min) / self.angle_increment).astype(np.int64)
        inside = (beam >= 0) & (beam < self.beams)
        order = np.argsort(beam[inside], kind="stable")
        pix, beam = pix[inside][order], beam[inside][order]
        hit, starts = np.unique(beam, return_index=True)
        return pix, hit, starts, np.diff(np.append(starts, beam.size))

    def _floor(self, g: LaserGeometry, k: np.ndarray, up: np.ndarray) -> None:
        """The pixels that can see the floor within the depth range, by beam."""
        with np.errstate(divide="ignore"):
            z = np.where(up < 0, g.height_m / -up, np.inf).ravel()  # the floor's depth, m
        ok = (z >= g.min_range_m) & (z <= g.max_range_m) & (self._fwd > 0) & (g.height_m > 0)
        ok &= _rows(g, FLOOR_ROWS)
        self._floor_pix, self._floor_beams, self._floor_starts, _ = self._by_beam(
            np.flatnonzero(ok)
        )
        zf = z[self._floor_pix]
        self._floor_mm = (zf * 1000).astype(np.float32)
        self._floor_tol_mm = ((FLOOR_TOL_M + FLOOR_TOL_QUAD * zf**2) * 1000).astype(np.float32)
        self._floor_r = (zf * k[self._floor_pix]).astype(np.float32)
        if self._floor_pix.size:  # the nearest floor each beam can see
            self._floor_first = np.minimum.reduceat(self._floor_r, self._floor_starts)

    def ranges(self, depth_mm: np.ndarray) -> np.ndarray:
        """float32 [beams] horizontal ranges (m), NaN = no return in the band."""
        g = self.g
        if depth_mm.shape != (g.height, g.width):
            raise ValueError(f"depth_mm shape {depth_mm.shape} != ({g.height}, {g.width})")
        z = depth_mm.ravel()[self.band[0]].astype(np.float32) * np.float32(0.001)
        r = z * self._k
        ok = (z > 0) & (np.abs(z * self._up) <= g.band_m / 2) & (r >= g.min_range_m)
        return self._nearest(self.band, r, ok, 1)

    def obstacle_ranges(self, depth_mm: np.ndarray) -> np.ndarray:
        """float32 [beams]: the nearest return from OBSTACLE_MIN_M above the floor up to
        `top_m` (horizontal m), NaN = none (or no mount height): what the robot would hit."""
        g = self.g
        z = depth_mm.ravel()[self.obstacle[0]].astype(np.float32) * np.float32(0.001)
        r = z * self._obst_k
        above = np.float32(g.height_m) + z * self._obst_up  # height above the floor, m
        low = np.float32(OBSTACLE_MIN_M) + np.float32(OBSTACLE_QUAD) * z * z
        ok = (z > 0) & (r >= g.min_range_m) & (above >= low) & (above <= g.top_m)
        return self._nearest(self.obstacle, r, ok, OBSTACLE_MIN_PIXELS)

    def _nearest(
        self, beams: tuple[np.ndarray, ...], r: np.ndarray, ok: np.ndarray, min_pixels: int
    ) -> np.ndarray:
        """Per beam, the mean of the `ok` ranges near its nearest (SURFACE_TOL_*), NaN where
        fewer than `min_pixels` are."""
        _, hit, starts, counts = beams
        out = np.full(self.beams, np.nan, dtype=np.float32)
        if hit.size == 0:
            return out
        r = np.where(ok, r, np.float32(np.inf))
        nearest = np.repeat(np.minimum.reduceat(r, starts), counts)
        near = ok & (r <= nearest + np.maximum(SURFACE_TOL_M, SURFACE_TOL_FRAC * nearest))
        total = np.add.reduceat(np.where(near, r, np.float32(0)), starts)
        n = np.add.reduceat(near.astype(np.int32), starts)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[hit] = np.where(n >= min_pixels, total / np.maximum(n, 1), np.nan)
        return out

    def floor_ranges(self, depth_mm: np.ndarray) -> np.ndarray:
        """float32 [beams]: the farthest floor seen along each beam (horizontal m); NaN: none,
        or none within FLOOR_NEAR_M of the nearest floor the beam can see."""
        out = np.full(self.beams, np.nan, dtype=np.float32)
        if self._floor_pix.size == 0:
            return out
        z = depth_mm.ravel()[self._floor_pix].astype(np.float32)
        seen = np.abs(z - self._floor_mm) <= self._floor_tol_mm
        far = np.maximum.reduceat(np.where(seen, self._floor_r, np.float32(0)), self._floor_starts)
        near = np.minimum.reduceat(np.where(seen, self._floor_r, np.inf), self._floor_starts)
        # no floor just beyond the blind range: something nearer than it may stand there
        ok = (far > 0) & (near <= self._floor_first + np.float32(FLOOR_NEAR_M))
        out[self._floor_beams] = np.where(ok, far, np.nan)
        return out


def _rows(g: LaserGeometry, rows: int) -> np.ndarray:
    """Flat mask of the pixels on every (height // rows)-th image row."""
    stride = max(1, g.height // rows)
    return (np.arange(g.height * g.width) // g.width) % stride == 0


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
        c.height_m,
    )


def depth_to_scan(
    frame: DepthFrame,
    band_m: float = DEFAULT_BAND_M,
    beams: int | None = None,
    frame_id: str | None = None,
    map_fields: bool = True,
) -> RangeScan:
    """The RangeScan of a DepthFrame.

    By default the beam spacing is the bearing spacing of the image's central columns (about
    0.9 beams per column), so no beam is empty for lack of pixels; a larger `beams` leaves
    some beams NaN, as depthimage_to_laserscan does. `map_fields`: with `floor_m` and
    `obstacle_m`, which only the mapper reads (0.6 ms and 2.3 kB a 320 px frame).
    """
    laser = laser_for(geometry_of(frame, band_m, beams))
    depth = np.asarray(frame["depth_mm"])
    scan: RangeScan = {
        "stamp_ns": int(frame["stamp_ns"]),
        "seq": int(frame["seq"]),
        "frame_id": frame_id if frame_id is not None else str(frame["frame_id"]),
        "angle_min": laser.angle_min,
        "angle_increment": laser.angle_increment,
        "range_min_m": laser.range_min_m,
        "range_max_m": laser.range_max_m,
        "ranges_m": laser.ranges(depth),
        "origin_forward_m": float(frame["mount"]["forward_m"]),
    }
    if map_fields:
        scan["floor_m"] = laser.floor_ranges(depth)
        scan["obstacle_m"] = laser.obstacle_ranges(depth)
    return scan
