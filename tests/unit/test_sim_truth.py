"""The simulator's truth stream: every sample of a robot that moves and for a second after, then
two a second of one that stands still, so a pose scored against the nearest truth sample is
scored exactly and speeds over a window of samples see the robot come to rest."""

from __future__ import annotations

import math

import pytest

from services.sim.main import TruthGate


def test_a_moving_robot_sends_every_sample_and_a_still_one_two_a_second_after_a_second():
    gate = TruthGate(0.5, hold_s=1.0)
    # driving at 0.35 m/s, sampled at 50 Hz: every sample goes out
    sent = [gate(0.35 * i / 50, 0.0, 0.0, i / 50) for i in range(50)]
    assert all(sent)
    # then standing at the last pose (last move at 0.98 s): every sample for a second, then
    # one every 0.5 s
    x = 0.35 * 49 / 50
    still = [i / 50 for i in range(50, 250) if gate(x, 0.0, 0.0, i / 50)]
    assert still == pytest.approx(
        [i / 50 for i in range(50, 100)] + [2.48, 2.98, 3.48, 3.98, 4.48, 4.98]
    )
    # moving again: at once
    assert gate(x + 0.001, 0.0, 0.0, 5.0)


def test_a_slow_creep_or_turn_goes_out_once_it_adds_up_to_a_tenth_of_a_millimetre():
    gate = TruthGate(10.0, hold_s=0.0)
    assert gate(0.0, 0.0, 0.0, 0.0)
    creep = [gate(i * 3e-5, 0.0, 0.0, i * 0.02) for i in range(1, 11)]
    assert creep == [False, False, False, True, False, False, False, True, False, False]
    # a turn on the spot, across the +-pi seam: only the real change counts
    gate = TruthGate(10.0, hold_s=0.0)
    assert gate(0.0, 0.0, math.pi - 2e-5, 0.0)
    assert not gate(0.0, 0.0, -math.pi + 2e-5, 0.02)  # 4e-5 rad, not 2 pi
    assert gate(0.0, 0.0, -math.pi + 2e-4, 0.04)


def test_a_gate_that_would_never_send_a_still_pose_is_refused():
    with pytest.raises(ValueError, match="truth_still_s must be > 0"):
        TruthGate(0.0)
