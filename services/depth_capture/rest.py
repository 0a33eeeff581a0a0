"""Fewer frames while the robot stands still with nothing to do.

A robot at rest needs its camera only to keep its pose and its view of the world fresh: every
frame costs depth capture, the obstacle watch, the localiser, the router and the recorder their
share (most of the stack's CPU at rest). So while the navigator has no goal (idle, arrived,
failed) and the wheels are not moving (nor paused by the obstacle watch, which waits for its
corridor to clear), frames go out at `idle_rate_hz`; every frame goes out again at the first
sign of work: a goal (the navigator plans), a motion (the motor state), or either state not
heard for `state_timeout_s` (nothing known: the safe side).

    gate = RestGate(idle_rate_hz=4.0, state_timeout_s=1.0)
    gate.on_nav("idle", now_s); gate.on_motor("idle", now_s)
    if gate.admit(now_s): publish(frame)
"""

from __future__ import annotations

REST_NAV = frozenset({"idle", "arrived", "failed"})
REST_MOTOR = frozenset({"idle", "done", "stopped", "fault"})


class RestGate:
    """Times are time.monotonic() seconds."""

    def __init__(self, idle_rate_hz: float, state_timeout_s: float) -> None:
        if idle_rate_hz < 0 or state_timeout_s <= 0:
            raise ValueError(
                f"idle_rate_hz ({idle_rate_hz}) must be >= 0 (0: never idle) and "
                f"state_timeout_s ({state_timeout_s}) > 0"
            )
        self.period_s = 1.0 / idle_rate_hz if idle_rate_hz > 0 else 0.0
        self.timeout_s = state_timeout_s
        self.nav: tuple[str, float] | None = None  # state, when heard
        self.motor: tuple[str, float] | None = None
        self.last_s: float | None = None  # the last frame admitted
        self.skipped = 0

    def on_nav(self, state: str, now_s: float) -> None:
        self.nav = (state, now_s)

    def on_motor(self, state: str, now_s: float) -> None:
        self.motor = (state, now_s)

    def resting(self, now_s: float) -> bool:
        """Both states heard within the timeout, and both at rest."""
        if not self.period_s or self.nav is None or self.motor is None:
            return False
        fresh = now_s - min(self.nav[1], self.motor[1]) <= self.timeout_s
        return fresh and self.nav[0] in REST_NAV and self.motor[0] in REST_MOTOR

    def admit(self, now_s: float) -> bool:
        """Whether the frame arriving now goes out."""
        if self.resting(now_s) and self.last_s is not None and now_s - self.last_s < self.period_s:
            self.skipped += 1
            return False
        self.last_s = now_s
        return True
