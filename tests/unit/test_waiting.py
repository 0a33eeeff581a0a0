"""wait_until and Deadline: what a poll returns, when it gives up (milliseconds, no limits on
how long the machine takes)."""

from __future__ import annotations

from common.waiting import Deadline, wait_until


def test_wait_until_returns_the_first_truthy_value():
    calls: list[int] = []

    def third_time() -> str | None:
        calls.append(1)
        return "found" if len(calls) == 3 else None

    assert wait_until(third_time, timeout_s=60.0, interval_s=0.001) == "found"
    assert len(calls) == 3  # no call after the answer


def test_wait_until_gives_none_after_the_timeout_with_one_last_look():
    calls: list[int] = []

    def never() -> int:
        calls.append(1)
        return 0

    assert wait_until(never, timeout_s=0.02, interval_s=0.001) is None
    assert len(calls) >= 2  # polled, then once more at the end
    calls.clear()
    assert wait_until(never, timeout_s=0.0) is None
    assert len(calls) == 1  # no time at all: still asked once


def test_deadline_counts_down_to_zero():
    assert Deadline(0.0).expired() and Deadline(0.0).remaining() == 0.0
    assert Deadline(-5.0).remaining() == 0.0  # never negative
    far = Deadline(3600.0)
    assert not far.expired() and 3500.0 < far.remaining() <= 3600.0
