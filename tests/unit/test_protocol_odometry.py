"""Dead reckoning from wheel counts (the gateway's odometry) and link configuration."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.geometry import wrap_angle
from services.motor_gateway.link import CommandError, LinkConfig, MotorLink
from services.motor_gateway.odometry import CountUnwrapper, DeadReckoning


def test_straight_line_and_turn_in_place() -> None:
    o = DeadReckoning(track_m=0.36)
    o.update(1.0, 1.0)
    assert (o.x, o.y, o.theta) == pytest.approx((1.0, 0.0, 0.0))
    arc = 0.18 * math.pi / 2  # each wheel on a 0.18 m radius for 90 degrees
    o.update(-arc, arc)
    assert (o.x, o.y, o.theta) == pytest.approx((1.0, 0.0, math.pi / 2))
    o.update(0.5, 0.5)
    assert (o.x, o.y) == pytest.approx((1.0, 0.5))
    assert o.left_m == pytest.approx(1.5 - arc) and o.right_m == pytest.approx(1.5 + arc)


def test_arc_matches_circle() -> None:
    """Left wheel on r=1 m, right on r=1.36 m around the same centre: a quarter circle."""
    o = DeadReckoning(track_m=0.36)
    n = 7
    for _ in range(n):
        o.update(1.0 * math.pi / 2 / n, 1.36 * math.pi / 2 / n)
    r = 1.18  # axle midpoint
    assert (o.x, o.y, o.theta) == pytest.approx((r, r, math.pi / 2), abs=1e-9)


@given(st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)), max_size=50))
def test_split_steps_agree_with_whole(steps: list[tuple[float, float]]) -> None:
    """The exact arc update does not depend on how a constant-curvature move is sliced."""
    for dl, dr in steps[:3]:
        whole, parts = DeadReckoning(), DeadReckoning()
        whole.update(dl, dr)
        for _ in range(4):
            parts.update(dl / 4, dr / 4)
        assert (parts.x, parts.y) == pytest.approx((whole.x, whole.y), abs=1e-9)
        assert wrap_angle(parts.theta - whole.theta) == pytest.approx(0, abs=1e-9)


def test_counter_wraparound() -> None:
    u = CountUnwrapper()
    assert u.delta(65530) == 0  # first reading is the baseline
    assert u.delta(4) == 10
    assert u.delta(65534) == -6
    u.reset()
    assert u.delta(100) == 0


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match=r"LinkConfig\.track_m"):
        LinkConfig(track_m=0)
    with pytest.raises(ValueError, match=r"LinkConfig\.max_retries"):
        LinkConfig(max_retries=0)
    link = MotorLink(LinkConfig(port="/nonexistent"))
    with pytest.raises(CommandError, match="kind"):
        link.command("jump")
    with pytest.raises(CommandError, match="magnitude"):
        link.command("left", -1)
