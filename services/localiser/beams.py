"""RangeScan dicts -> beam end points in the robot frame.

A RangeScan has angles counter-clockwise from the robot's +x, starting at `angle_min` with step
`angle_increment`; `ranges_m` is float32 with NaN for no return; the scan origin sits
`origin_forward_m` ahead of the rotation centre (the robot pose's point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import RangeScan


class ScanError(ValueError):
    """A RangeScan that cannot be used; the message names the field."""


@dataclass(frozen=True)
class Beams:
    """Valid returns of one scan, robot frame.

    angles (rad), ranges_m, and end points bx, by (m) relative to the rotation centre.
    origin_forward_m is where the rays start.
    """

    angles: np.ndarray
    ranges_m: np.ndarray
    bx: np.ndarray
    by: np.ndarray
    origin_forward_m: float

    @property
    def size(self) -> int:
        return int(self.bx.size)


def beams_from_scan(msg: RangeScan, max_beams: int | None = None) -> Beams:
    """Valid beams of a RangeScan dict, evenly subsampled to at most `max_beams`.

    Ranges that are NaN, non-finite, below range_min_m or at/above range_max_m are dropped
    (a max-range reading carries no end point for a likelihood field).
    """
    for key in ("angle_min", "angle_increment", "range_min_m", "range_max_m", "ranges_m"):
        if key not in msg:
            raise ScanError(f"RangeScan: missing field '{key}'")
    try:
        ranges = np.asarray(msg["ranges_m"], dtype=np.float64).ravel()
        a0 = float(msg["angle_min"])
        da = float(msg["angle_increment"])
        rmin = float(msg["range_min_m"])
        rmax = float(msg["range_max_m"])
        fwd = float(msg.get("origin_forward_m", 0.0))
    except (TypeError, ValueError) as e:
        raise ScanError(f"RangeScan: bad numeric field: {e}") from None
    if not all(math.isfinite(v) for v in (a0, da, rmin, rmax, fwd)):
        raise ScanError("RangeScan: angle_min/angle_increment/range_*_m must be finite")
    if rmax <= rmin:
        raise ScanError(f"RangeScan: range_max_m ({rmax}) must exceed range_min_m ({rmin})")
    angles = a0 + da * np.arange(ranges.size)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ranges) & (ranges >= rmin) & (ranges < rmax)
    idx = np.flatnonzero(ok)
    if max_beams is not None and idx.size > max_beams > 0:
        pick = np.linspace(0, idx.size - 1, max_beams).round().astype(np.int64)
        idx = idx[np.unique(pick)]
    return make_beams(angles[idx], ranges[idx], fwd)


def make_beams(angles: np.ndarray, ranges_m: np.ndarray, origin_forward_m: float = 0.0) -> Beams:
    angles = np.asarray(angles, dtype=np.float64)
    ranges_m = np.asarray(ranges_m, dtype=np.float64)
    bx = origin_forward_m + ranges_m * np.cos(angles)
    by = ranges_m * np.sin(angles)
    return Beams(angles, ranges_m, bx, by, origin_forward_m)
