"""Waiting with a time limit on the monotonic clock.

`wait_until(predicate, timeout_s, interval_s)` polls; `Deadline` is for loops that do more than
poll (send something again, wait on an event, share one budget between several waits).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class Deadline:
    """A moment `timeout_s` from now (monotonic clock)."""

    def __init__(self, timeout_s: float) -> None:
        self.at_s = time.monotonic() + timeout_s

    def remaining(self) -> float:
        """Seconds left, 0 once expired."""
        return max(0.0, self.at_s - time.monotonic())

    def expired(self) -> bool:
        return time.monotonic() >= self.at_s


def wait_until(
    predicate: Callable[[], T], timeout_s: float = 10.0, interval_s: float = 0.02
) -> T | None:
    """The first truthy value of `predicate()`, called every `interval_s` for up to `timeout_s`
    (and once more at the end, so a slow machine that overslept still gets its answer);
    None if it never was."""
    deadline = Deadline(timeout_s)
    while not deadline.expired():
        value = predicate()
        if value:
            return value
        time.sleep(min(interval_s, deadline.remaining()))
    return predicate() or None
