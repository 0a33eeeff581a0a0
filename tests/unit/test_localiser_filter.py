"""The particle filter on seeded raysim runs: wide prior, global start, tracking, kidnapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.geometry import wrap_angle
from common.gridmap import load_map_server
from evaluation.localiser.scenarios import (
    GRID_WORLD,
    World,
    global_trial,
    random_start,
    route_trial,
)
from evaluation.localiser.synthmap import ROUTE, rooms_and_corridor
from services.localiser.mcl import Localiser, LocaliserConfig
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"


@pytest.fixture(scope="module")
def synth():
    return rooms_and_corridor()


def test_converges_from_a_wide_prior(synth):
    rng = np.random.default_rng(7)
    start = np.array([2.0, 1.8, 0.4])
    world = World(synth, start, rng)
    loc = Localiser(synth, GRID_WORLD, seed=7)
    loc.set_pose_hint(2.5, 1.5, 0.4 + math.radians(25), std_xy_m=0.6, std_theta=math.radians(30))
    assert loc.estimate()["mode"] == "hint" and not loc.estimate()["converged"]
    for odom, scan in world.turn(2 * math.pi):
        est = loc.on_scan(scan, (odom["x"], odom["y"], odom["theta"]))
    assert est["converged"] and est["mode"] == "tracking"
    assert math.hypot(est["x"] - world.truth[0], est["y"] - world.truth[1]) < 0.1
    assert abs(wrap_angle(est["theta"] - world.truth[2])) < math.radians(3)
    assert 0.5 < est["confidence"] <= 1.0
    cov = np.array(est["cov"]).reshape(3, 3)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-12) and math.sqrt(cov[0, 0]) < 0.15
    assert set(est) == {
        "stamp_ns",
        "x",
        "y",
        "theta",
        "cov",
        "converged",
        "confidence",
        "particles",
        "mode",
    }


def test_not_converged_before_a_sweep(synth):
    rng = np.random.default_rng(2)
    world = World(synth, random_start(synth, rng), rng)
    loc = Localiser(synth, GRID_WORLD, seed=2)
    for odom, scan in list(world.turn(math.pi / 2)):
        est = loc.on_scan(scan, (odom["x"], odom["y"], odom["theta"]))
    assert est["mode"] == "global" and not est["converged"] and est["confidence"] == 0.0
    assert est["particles"] == LocaliserConfig().global_particles


def _pose(odom):
    return (odom["x"], odom["y"], odom["theta"])


def test_standing_still_leaves_the_filter_alone_until_the_robot_moves(synth):
    rng = np.random.default_rng(7)
    world = World(synth, np.array([2.0, 1.8, 0.4]), rng)
    loc = Localiser(synth, GRID_WORLD, seed=7)
    odom, scan = next(world.drive(0.0))  # standing: no motion
    loc.on_scan(scan, _pose(odom))
    odom, scan = next(world.drive(0.0))
    assert loc.at_rest(_pose(odom)) and len(loc.sweep) == 1  # a sweep keeps one scan a pose
    loc.on_scan(scan, _pose(odom))
    assert len(loc.sweep) == 1
    loc.set_pose_hint(2.0, 1.8, 0.4, 0.1, math.radians(5))
    assert not loc.at_rest(_pose(odom))  # a hint's first scan is weighed standing still too
    loc.on_scan(scan, _pose(odom))
    for odom, scan in world.turn(math.pi):
        est = loc.on_scan(scan, _pose(odom))
    assert est["converged"]
    particles = loc.particles.copy()
    for _ in range(5):
        odom, scan = next(world.drive(0.0))
        assert loc.at_rest(_pose(odom))
        still = loc.on_scan(scan, _pose(odom))
        assert {**still, "stamp_ns": 0} == {**est, "stamp_ns": 0}
    np.testing.assert_array_equal(loc.particles, particles)
    odom, scan = next(world.drive(0.05))
    assert not loc.at_rest(_pose(odom))
    moved = loc.on_scan(scan, _pose(odom))
    assert moved["converged"] and moved["x"] != est["x"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_global_localisation_on_the_synthetic_site(synth, seed):
    r = global_trial(synth, seed)
    assert r.success, (r.final_err_m, math.degrees(r.final_err_theta))
    assert r.converge_s is not None and r.converge_s < 15.0  # one turn takes 10.5 s


@pytest.mark.parametrize("seed", [10, 11])
def test_global_localisation_on_willow(seed):
    grid = load_map_server(WILLOW)
    r = global_trial(grid, seed)
    assert r.success, (r.final_err_m, math.degrees(r.final_err_theta))


def test_tracking_along_a_long_drive_with_slip(synth):
    samples = route_trial(synth, ROUTE, seed=3, slip=0.02)
    assert samples[-1].t_s > 100
    err = np.array([s.err_m for s in samples])
    eth = np.array([s.err_theta for s in samples])
    assert all(s.estimate["mode"] == "tracking" for s in samples[20:])
    assert math.sqrt(np.mean(err**2)) <= 0.05
    assert math.degrees(math.sqrt(np.mean(eth**2))) <= 2.0


def test_kidnapped_robot_is_detected_and_relocalised(synth):
    target = np.array([2.0, 2.2, 2.0])  # lower-left room, robot was in the corridor
    samples = route_trial(synth, ROUTE, seed=4, kidnap_at_s=20.0, kidnap_to=target)
    lost = next(s.t_s for s in samples if s.t_s >= 20.0 and s.estimate["mode"] == "lost")
    back = next(s.t_s for s in samples if s.t_s > lost and s.estimate["converged"] and s.correct)
    assert back - 20.0 <= 30.0
    assert samples[-1].correct and samples[-1].estimate["mode"] == "tracking"


def test_bad_odometry_pose_is_refused(synth):
    loc = Localiser(synth, GRID_WORLD)
    scan = {
        "angle_min": 0.0,
        "angle_increment": 0.01,
        "range_min_m": 0.5,
        "range_max_m": 5.5,
        "ranges_m": np.ones(3, np.float32),
    }
    with pytest.raises(ValueError, match="odometry pose"):
        loc.on_scan(scan, (0.0, float("nan"), 0.0))
