"""Dead reckoning from cumulative wheel travel (thesis 2.2.2.1, differential drive).

    d_theta = (d_r - d_l) / W,   d = (d_r + d_l) / 2
    x += d / d_theta * (sin(theta + d_theta) - sin(theta))
    y += d / d_theta * (cos(theta) - cos(theta + d_theta))
with the straight-line limit when d_theta is ~0. Odom frame, metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.geometry import wrap_angle


@dataclass
class DeadReckoning:
    track_m: float = 0.36
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    left_m: float = 0.0  # cumulative wheel travel
    right_m: float = 0.0

    def update(self, d_left_m: float, d_right_m: float) -> None:
        d = 0.5 * (d_left_m + d_right_m)
        dth = (d_right_m - d_left_m) / self.track_m
        if abs(dth) < 1e-9:
            self.x += d * math.cos(self.theta)
            self.y += d * math.sin(self.theta)
        else:
            r = d / dth
            self.x += r * (math.sin(self.theta + dth) - math.sin(self.theta))
            self.y += r * (math.cos(self.theta) - math.cos(self.theta + dth))
        self.theta = wrap_angle(self.theta + dth)
        self.left_m += d_left_m
        self.right_m += d_right_m


class CountUnwrapper:
    """Turns the firmware's 16-bit wrapping counters into unbounded deltas."""

    def __init__(self) -> None:
        self.last: int | None = None

    def delta(self, raw: int) -> int:
        if self.last is None:
            self.last = raw
            return 0
        d = (raw - self.last + 0x8000) % 0x10000 - 0x8000
        self.last = raw
        return d

    def reset(self) -> None:
        self.last = None
