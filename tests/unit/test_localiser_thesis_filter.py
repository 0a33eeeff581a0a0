"""The thesis' 6-heading particle filter on a tiny map, over a simulated robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geometry import wrap_angle
from common.gridmap import FREE, OCCUPIED, GridMap
from evaluation.localiser.raysim import SimRobot
from evaluation.localiser.thesis_filter import ThesisConfig, gaussian_eq41, run_thesis_localisation


def tiny_room() -> GridMap:
    """3 m x 2 m room, 0.05 m cells, a box in one corner and a pillar to break symmetry."""
    occ = np.full((44, 64), OCCUPIED, np.int8)
    occ[2:42, 2:62] = FREE
    occ[2:14, 2:20] = OCCUPIED  # box, lower-left
    occ[28:32, 44:48] = OCCUPIED  # pillar
    return GridMap(occ, 0.05, (0.0, 0.0))


def test_equation_4_1():
    assert float(gaussian_eq41(np.array(1.0), np.array(1.0), 0.1)) == pytest.approx(
        1 / math.sqrt(2 * math.pi * 0.01)
    )
    assert float(gaussian_eq41(np.array(1.0), np.array(1.2), 0.1)) == pytest.approx(
        math.exp(-2.0) / math.sqrt(2 * math.pi * 0.01)
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thesis_filter_localises_in_a_tiny_room(seed):
    grid = tiny_room()
    rng = np.random.default_rng(seed)
    start = np.array(
        [1.6 + 0.4 * rng.random(), 0.9 + 0.3 * rng.random(), rng.uniform(-math.pi, math.pi)]
    )
    robot = SimRobot(grid, start.copy(), rng)
    cfg = ThesisConfig(particles=2_000, zone=(0.3, 0.3, 2.9, 1.9), robot_radius_m=0.2)
    r = run_thesis_localisation(grid, robot, cfg, seed)
    assert r.accepted and r.weight > 0.8
    assert math.hypot(r.x - robot.pose[0], r.y - robot.pose[1]) < 0.2
    assert abs(wrap_angle(r.theta - robot.pose[2])) < math.radians(8)
    est = r.estimate(5)
    assert est["mode"] == "thesis" and est["converged"] and est["stamp_ns"] == 5
    assert robot.time_s >= 6 * 1.0  # six measurements at least


def test_thesis_filter_rejects_an_empty_zone():
    with pytest.raises(ValueError, match="start zone"):
        run_thesis_localisation(
            tiny_room(),
            SimRobot(tiny_room(), np.array([1.5, 1.0, 0.0]), np.random.default_rng(0)),
            ThesisConfig(zone=(10, 10, 11, 11)),
        )
