"""Which truth samples of a robot standing still are worth sending.

    thin = RestThinning(after_s=1.0, rate_hz=2.0)
    if thin.due(stamp_ns, (x, y, theta)): publish(...)

Every sample while the pose changes and for `after_s` after it last changed (a stop's first
second: what the scoring's speeds look at); then one every 1 / `rate_hz` with the same pose.
"""

from __future__ import annotations

STILL_M = 1e-4  # moved less than this (m, and rad for the heading): the same pose


class RestThinning:
    def __init__(self, after_s: float, rate_hz: float) -> None:
        if after_s < 0 or rate_hz <= 0:
            raise ValueError(
                f"rest thinning needs after_s >= 0 and rate_hz > 0, got {after_s}, {rate_hz}"
            )
        self.after_ns = round(after_s * 1e9)
        self.period_ns = round(1e9 / rate_hz)
        self._pose: tuple[float, float, float] | None = None
        self._changed_ns = 0
        self._sent_ns = 0

    def due(self, stamp_ns: int, pose: tuple[float, float, float]) -> bool:
        last = self._pose
        if last is None or max(abs(a - b) for a, b in zip(pose, last, strict=True)) > STILL_M:
            self._pose, self._changed_ns = pose, stamp_ns
        if (
            stamp_ns - self._changed_ns > self.after_ns
            and stamp_ns - self._sent_ns < self.period_ns
        ):
            return False
        self._sent_ns = stamp_ns
        return True
