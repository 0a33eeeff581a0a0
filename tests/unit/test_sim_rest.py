"""A robot standing still sends its truth sparsely, but every sample while it moves and for
the first second of a stop (the scoring's speeds are taken over 0.2 s windows)."""

from __future__ import annotations

import pytest

from services.sim.rest import RestThinning

MS = 1_000_000


def sent(thin: RestThinning, poses: list[tuple[int, float]]) -> list[int]:
    return [t for t, x in poses if thin.due(t * MS, (x, 0.0, 0.0))]


def test_moving_and_the_first_second_of_a_stop_at_full_rate_then_two_a_second():
    thin = RestThinning(after_s=1.0, rate_hz=2.0)
    moving = [(t, t * 3e-4) for t in range(0, 1000, 20)]  # 0.3 m/s at 50 Hz
    still = [(t, 0.3) for t in range(1000, 4000, 20)]
    out = sent(thin, moving + still)
    assert out[: len(moving)] == [t for t, _ in moving]
    assert [t for t in out if 1000 <= t <= 2000] == list(range(1000, 2001, 20))
    assert [t for t in out if t > 2000] == [2500, 3000, 3500]
    assert thin.due(4010 * MS, (0.31, 0.0, 0.0))  # moving again: at once


def test_a_drift_below_a_tenth_of_a_millimetre_a_sample_is_still_standing():
    thin = RestThinning(after_s=0.0, rate_hz=1.0)
    out = sent(thin, [(t, 1.0 + t * 1e-8) for t in range(0, 3000, 20)])
    assert out == [0, 1000, 2000]


def test_nonsense_settings_are_refused():
    with pytest.raises(ValueError):
        RestThinning(after_s=1.0, rate_hz=0.0)
