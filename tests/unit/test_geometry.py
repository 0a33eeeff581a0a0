"""Angle wrapping: one rule for numbers and arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geometry import wrap_angle


def test_angles_wrap_to_minus_pi_up_to_pi():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == -math.pi  # the half-open range: pi is -pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7 * math.tau + 0.25) == pytest.approx(0.25)
    # the shorter way from 170° to -170° is +20°
    assert math.degrees(wrap_angle(math.radians(-170) - math.radians(170))) == pytest.approx(20)


def test_an_array_wraps_element_by_element_like_numbers():
    a = np.linspace(-20.0, 20.0, 401)
    got = wrap_angle(a)
    assert isinstance(got, np.ndarray) and got.shape == a.shape
    assert np.all((got >= -math.pi) & (got < math.pi))
    assert got == pytest.approx([wrap_angle(float(v)) for v in a], abs=1e-12)
    assert np.cos(got) == pytest.approx(np.cos(a)) and np.sin(got) == pytest.approx(np.sin(a))
