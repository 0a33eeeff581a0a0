"""The fleet's other robots in a scan: the beams that end on one are left out of the filter.

A robot is not in the map the filter matches the scan against. Another robot filling the
camera's view close up (stopped in front of it in a corridor) pulls the estimate towards
wherever the map has a wall at that range, by 10-20 cm. So a fleet's localiser follows the
other robots' poses (`kinbot/<peer>/pose`, `common.robots.RobotsOnSite`) and, with the robot's
own pose in the map, drops each beam whose end lies within `body_m` of one of them.

    robots = RobotsOnSite(body_m=0.45, fresh_s=1.0)
    scan, dropped = without_peers(scan, (x, y, theta), robots, me="r1")
"""

from __future__ import annotations

import math

import numpy as np

from common.messages import RangeScan
from common.robots import RobotsOnSite
from services.localiser.beams import make_beams


def without_peers(
    scan: RangeScan, pose: tuple[float, float, float], robots: RobotsOnSite, me: str
) -> tuple[RangeScan, int]:
    """`scan` with the ranges that end on another robot set to NaN (no return), and how many;
    `pose` is the robot's (x, y m, theta rad) in the map frame at the scan. The scan itself is
    never changed: a copy goes out when a beam is dropped."""
    ranges = np.asarray(scan["ranges_m"], dtype=np.float32).ravel()
    angles = float(scan["angle_min"]) + float(scan["angle_increment"]) * np.arange(ranges.size)
    ends = make_beams(angles, ranges, float(scan.get("origin_forward_m", 0.0)))  # robot frame
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    with np.errstate(invalid="ignore"):
        ex, ey = x + c * ends.bx - s * ends.by, y + s * ends.bx + c * ends.by
        hit = robots.near(ex, ey, me) & np.isfinite(ranges)
    n = int(np.count_nonzero(hit))
    if n == 0:
        return scan, 0
    out = ranges.copy()
    out[hit] = np.nan
    return {**scan, "ranges_m": out}, n  # type: ignore[typeddict-item]
