"""Odometry poses by time, and carrying a map-frame pose forward with the odometry since.

Poses are (x, y, theta) in metres / radians; stamps in ns. Odometry poses are in the odom frame,
so only their *differences* mean anything in the map frame (`carry`).
"""

from __future__ import annotations

import bisect
import math
from collections import deque

from common.geometry import wrap_angle

Pose = tuple[float, float, float]


class OdomBuffer:
    """The last `maxlen` odometry poses in stamp order. Not thread-safe (the caller locks)."""

    def __init__(self, maxlen: int = 512) -> None:
        if maxlen < 2:
            raise ValueError(f"OdomBuffer needs maxlen >= 2, got {maxlen}")
        self._stamps: deque[int] = deque(maxlen=maxlen)
        self._poses: deque[Pose] = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, pose: Pose) -> bool:
        """Append a pose; one older than the newest is refused (False): the odometry source
        publishes in order, so an older stamp is a replay or a second source."""
        if self._stamps and stamp_ns < self._stamps[-1]:
            return False
        if self._stamps and stamp_ns == self._stamps[-1]:
            self._poses[-1] = pose  # same instant: the newer message wins
            return True
        self._stamps.append(int(stamp_ns))
        self._poses.append((float(pose[0]), float(pose[1]), float(pose[2])))
        return True

    def newest(self) -> tuple[int, Pose] | None:
        if not self._stamps:
            return None
        return self._stamps[-1], self._poses[-1]

    def at(self, stamp_ns: int, max_gap_ns: int) -> Pose | None:
        """The pose at `stamp_ns`: interpolated between the samples around it when they are at
        most 2 * max_gap_ns apart, else the closest sample if it is within max_gap_ns; None when
        no sample is close enough."""
        if not self._stamps:
            return None
        stamps = self._stamps
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            return self._poses[i]
        if 0 < i < len(stamps):
            s0, s1 = stamps[i - 1], stamps[i]
            if s1 - s0 <= 2 * max_gap_ns:
                return interpolate(self._poses[i - 1], self._poses[i], (stamp_ns - s0) / (s1 - s0))
        best = min(
            (j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - stamp_ns)
        )
        if abs(stamps[best] - stamp_ns) <= max_gap_ns:
            return self._poses[best]
        return None


def interpolate(a: Pose, b: Pose, f: float) -> Pose:
    """Pose a fraction f of the way from a to b (heading along the shorter arc)."""
    dth = float(wrap_angle(b[2] - a[2]))
    return (
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        float(wrap_angle(a[2] + f * dth)),
    )


def carry(pose: Pose, odom_from: Pose, odom_to: Pose) -> Pose:
    """Map-frame `pose` moved by the odometry change odom_from -> odom_to, expressed in the
    robot frame at odom_from (so the odom frame's drift against the map does not matter)."""
    c, s = math.cos(odom_from[2]), math.sin(odom_from[2])
    dx, dy = odom_to[0] - odom_from[0], odom_to[1] - odom_from[1]
    fx, fy = c * dx + s * dy, -s * dx + c * dy  # displacement in the robot frame
    dth = float(wrap_angle(odom_to[2] - odom_from[2]))
    c2, s2 = math.cos(pose[2]), math.sin(pose[2])
    return (
        pose[0] + c2 * fx - s2 * fy,
        pose[1] + s2 * fx + c2 * fy,
        float(wrap_angle(pose[2] + dth)),
    )
