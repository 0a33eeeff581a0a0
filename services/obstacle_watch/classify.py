"""Static or dynamic: the thesis's "stop and wait 3 s" as a small state machine (4.4.2).

    clear ──seen──▶ blocked ──(in the stop zone, robot stopped, static_after_s)──▶ static
                      │  ▲
     gone clear_after_s  │ seen again in the stop zone
                      ▼  │
           dynamic (if it had stopped the robot, held dynamic_hold_s) ──▶ clear / blocked

"Stopped for it" starts the clock: the obstacle is within the stopping distance and the robot
is not moving. While waiting, the obstacle leaving the stop zone (moving away along the path,
or out of the corridor) for clear_after_s makes it dynamic: the robot may resume. `static` is
kept until `reset()` (a new path) or until the obstacle is gone. All times are seconds of one
monotonic clock passed in, so tests drive it by hand.
"""

from __future__ import annotations

from common.messages import ObstacleEventState

STATES = ("clear", "blocked", "dynamic", "static")


class ObstacleClassifier:
    def __init__(
        self, static_after_s: float = 3.0, clear_after_s: float = 0.3, dynamic_hold_s: float = 0.5
    ) -> None:
        self.static_after_s = static_after_s
        self.clear_after_s = clear_after_s
        self.dynamic_hold_s = dynamic_hold_s
        self.reset()

    def reset(self) -> None:
        self.state: ObstacleEventState = "clear"
        self.stopped_since: float | None = None  # robot stopped for this obstacle since
        self._waited = False
        self._last_blocked = -1e18
        self._last_in_stop = -1e18
        self._dynamic_since = -1e18

    def update(
        self, now: float, blocked: bool, in_stop_zone: bool, moving: bool
    ) -> ObstacleEventState:
        """Feed one frame's result; returns the new state."""
        if blocked:
            self._last_blocked = now
        if in_stop_zone:
            self._last_in_stop = now
        gone = now - self._last_blocked >= self.clear_after_s
        if self.state in ("clear", "dynamic"):
            if in_stop_zone or (blocked and self.state == "clear"):
                self._enter_blocked()
            elif self.state == "dynamic":
                if now - self._dynamic_since >= self.dynamic_hold_s:
                    self.state = "blocked" if blocked else "clear"
                return self.state
            else:
                return self.state
        if self.state == "static":
            if gone:
                self.state = "clear"
            return self.state
        # blocked
        if self.stopped_since is not None and now - self._last_in_stop >= self.clear_after_s:
            self.state, self._dynamic_since = "dynamic", now  # left the stop zone in time
            self.stopped_since = None
            return self.state
        if gone:
            self.state = "dynamic" if self._waited else "clear"
            self._dynamic_since = now
            self.stopped_since = None
            return self.state
        if moving:
            self.stopped_since = None
        elif in_stop_zone and self.stopped_since is None:
            self.stopped_since, self._waited = now, True
        if self.stopped_since is not None and now - self.stopped_since >= self.static_after_s:
            self.state = "static"
        return self.state

    def _enter_blocked(self) -> None:
        self.state = "blocked"
        self.stopped_since = None
        self._waited = False
