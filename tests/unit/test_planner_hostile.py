"""The planning library on coordinates and options at the extremes: OUT_OF_MAP or a plan,
never an exception, and messages a person can read."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, GridMap
from services.planner import PlanError, PlanOptions, plan


def ring() -> GridMap:
    occ = np.full((60, 120), FREE, np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    occ[18:42, 25:95] = OCCUPIED
    return GridMap(occ, 0.1, (0.0, 0.0), 1)


@pytest.mark.parametrize("x", [1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 1e5])
def test_world_to_cell_takes_any_finite_coordinate(x):
    g = ring()
    ix, iy = g.world_to_cell(x, -x)
    assert isinstance(ix, int) and abs(ix) <= 2**62 and abs(iy) <= 2**62
    assert not g.in_bounds(ix, iy) or abs(x) < 1.0
    with pytest.raises(ValueError):
        g.world_to_cell(math.nan, 0.0)


@pytest.mark.parametrize(
    "start, goal",
    [
        ((1.2, 3.0), (1e308, -1e308)),
        ((-1e308, 1e308), (10.8, 3.0)),
        ((1.2, 3.0), (-5e-324, 3.0)),
        ((1.2, 3.0), (12.0, 3.0)),
    ],
)
def test_points_outside_the_map_are_out_of_map_with_a_short_message(start, goal):
    with pytest.raises(PlanError) as e:
        plan(ring(), start, goal, PlanOptions(snap_tolerance_m=1e308))
    assert e.value.code == "OUT_OF_MAP" and "outside the map" in e.value.message
    assert "spans x 0.00...12.00 m" in e.value.message and len(e.value.message) < 200


def test_extreme_options_plan_or_fail_with_a_code():
    g = ring()
    for opts, code in (
        (PlanOptions(clearance_weight=1e308), "OK"),
        (PlanOptions(snap_tolerance_m=1e308, robot_radius_m=0.2), "OK"),
        (PlanOptions(robot_radius_m=1e308, snap_tolerance_m=1e308), "START_OCCUPIED"),
        (PlanOptions(robot_radius_m=0.0, clearance_range_m=1e308), "OK"),
    ):
        try:
            got = plan(g, (1.2, 3.0), (10.8, 3.0), opts).to_dict()["status"]
        except PlanError as e:
            got = e.code
        assert got == code, opts


def test_navigable_layers_cached_per_map_are_bounded():
    g = ring()
    for i in range(50):
        g.navigable(0.01 * i)
    assert len(g._nav_cache) <= 8
    assert g.navigable(0.2) is g.navigable(0.2)  # the latest stay cached
