"""Depth capture at rest: a robot standing still with no goal passes on idle_rate_hz frames;
any sign of work (a goal, a motion, an obstacle pause, a state gone quiet) passes every one."""

from __future__ import annotations

import itertools

import pytest

from services.depth_capture.rest import RestGate

FRAME_S = 1 / 30


def admitted(gate: RestGate, t0: float, seconds: float, nav: str, motor: str) -> int:
    """Frames passed over `seconds` of a 30 Hz source, both states heard every frame."""
    n = 0
    for i in range(round(seconds / FRAME_S)):
        t = t0 + i * FRAME_S
        gate.on_nav(nav, t)
        gate.on_motor(motor, t)
        n += gate.admit(t)
    return n


def test_a_robot_at_rest_passes_the_idle_rate_and_every_frame_once_it_has_work():
    gate = RestGate(idle_rate_hz=4.0, state_timeout_s=1.0)
    assert admitted(gate, 0.0, 3.0, "idle", "idle") == pytest.approx(12, abs=1)
    assert admitted(gate, 3.0, 1.0, "planning", "idle") == 30  # a goal: at once
    assert admitted(gate, 4.0, 1.0, "driving", "moving") == 30
    assert admitted(gate, 5.0, 1.0, "paused", "paused") == 30  # waiting for a clear corridor
    assert admitted(gate, 6.0, 1.0, "arrived", "done") == pytest.approx(4, abs=1)
    assert admitted(gate, 7.0, 1.0, "idle", "moving") == 30  # someone drives it by hand
    assert gate.skipped > 0


def test_the_first_frame_of_rest_goes_out_and_no_gap_exceeds_the_idle_period():
    gate = RestGate(idle_rate_hz=4.0, state_timeout_s=1.0)
    times = []
    for i in range(120):
        t = i * FRAME_S
        gate.on_nav("idle", t)
        gate.on_motor("done", t)
        if gate.admit(t):
            times.append(t)
    assert times[0] == 0.0
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps) < 0.25 + FRAME_S + 1e-9  # within the obstacle watch's 0.5 s stale limit


def test_unknown_or_quiet_states_pass_every_frame():
    gate = RestGate(idle_rate_hz=4.0, state_timeout_s=1.0)
    assert all(gate.admit(i * FRAME_S) for i in range(30))  # nothing heard yet
    gate.on_nav("idle", 1.0)
    assert all(gate.admit(1.0 + i * FRAME_S) for i in range(30))  # no motor state
    gate.on_nav("idle", 2.0)
    gate.on_motor("idle", 2.0)
    gate.admit(2.0)
    assert not gate.admit(2.0 + FRAME_S)
    # the navigator went quiet (crashed?): not known to be at rest
    assert all(gate.admit(3.1 + i * FRAME_S) for i in range(30))


def test_rate_zero_never_idles_and_bad_values_are_refused():
    gate = RestGate(idle_rate_hz=0.0, state_timeout_s=1.0)
    gate.on_nav("idle", 0.0)
    gate.on_motor("idle", 0.0)
    assert all(gate.admit(i * FRAME_S) for i in range(30))
    for rate, timeout in ((-1.0, 1.0), (4.0, 0.0)):
        with pytest.raises(ValueError):
            RestGate(rate, timeout)
