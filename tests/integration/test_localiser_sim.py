"""End to end: the localiser in the full simulator (virtual Kinect, firmware plant, every service a
real process), scored against the simulator's truth."""

from __future__ import annotations

import math

import pytest

from evaluation.localiser.simeval import SimEvalSpec, format_text, run_simeval


@pytest.mark.slow
def test_global_localisation_kidnap_and_tracking_in_the_simulator(tmp_path):
    spec = SimEvalSpec(
        world="default",
        starts=2,
        seed=0,
        kidnaps=1,
        map_root=tmp_path / "maps",  # a fresh map from the simulator's raw scan
        raw_scan_points=1_000_000,  # enough for the default world's corridor and rooms
        workdir=tmp_path / "run",
        # along the corridor, then back: two turns in place and 6 m of driving
        route=((1.0, 0.8, 0.0), [(5.0, 0.8), (3.0, 0.8)]),
    )
    res = run_simeval(spec)
    text = format_text(res)
    assert len(res.trials) == 2, text
    for t in res.trials:
        # localised within one turn plus at most 2 m of driving, no hint
        assert t.success, text
        assert t.err_m < 0.2 and t.err_deg < 5.0, text
        assert t.turn_deg <= 360 + 180 + 5 and t.driven_m <= 2.05, text
        assert t.wrong_converged == 0, text  # never reported converged at a wrong pose
    # kidnapped: the localiser notices and finds the new pose
    (k,) = res.kidnaps
    assert math.isfinite(k.lost_s), text
    assert k.success and k.lost_s <= k.converge_s, text
    tr = res.tracking
    assert tr is not None and tr.localise is not None and tr.localise.success, text
    assert tr.driven_m > 5.0, text
    assert tr.poses > 10 * tr.duration_s * 0.8, text  # the pose stream kept up while driving
    assert tr.unconverged == 0, text
    assert tr.rms_m <= 0.08 and tr.rms_deg <= 3.0, text
    assert tr.max_m < 0.2, text


# ---- the evaluator's geometry (fast)


def test_world_to_map_round_trip_and_refuses_a_tilted_floor():
    import numpy as np

    from services.sim.frames import Rigid2D

    yaw = math.radians(30)
    t = np.eye(4)
    t[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    t[:3, 3] = [1.0, -2.0, 0.3]
    w2m = Rigid2D.from_matrix(t)
    assert w2m.apply(0.0, 0.0, 0.0) == pytest.approx((1.0, -2.0, yaw))
    x, y, th = w2m.apply(2.0, 1.0, 3.0)
    assert w2m.inverse().apply(x, y, th) == pytest.approx((2.0, 1.0, 3.0))
    tilt = np.eye(4)
    tilt[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # world z onto map -y
    with pytest.raises(ValueError, match="floors are not parallel"):
        Rigid2D.from_matrix(tilt, "m.json")


def test_best_heading_looks_along_a_corridor_and_poses_are_seed_prefixes():
    import numpy as np

    from common.gridmap import FREE, OCCUPIED, GridMap
    from evaluation.localiser.simeval_geom import best_heading, free_run_m, sample_poses

    occ = np.full((20, 100), OCCUPIED, np.int8)
    occ[8:12, 5:95] = FREE  # a 0.2 m x 4.5 m corridor along +x, cells of 0.05 m
    grid = GridMap(occ, 0.05, (0.0, 0.0))
    free = occ == FREE
    h, run = best_heading(free, grid, 1.0, 0.5, math.pi / 2, max_m=10.0)
    assert abs(h) < 1e-9 and run == pytest.approx(3.75, abs=0.05)
    assert free_run_m(free, grid, 1.0, 0.5, math.pi / 2, 10.0) == pytest.approx(0.1, abs=0.03)
    a = sample_poses(grid, 5, np.random.default_rng(3))
    b = sample_poses(grid, 2, np.random.default_rng(3))
    assert a[:2] == b
    for x, y, _ in a:
        i, j = grid.world_to_cell(x, y)
        assert free[j, i]


def test_simeval_refuses_bad_arguments_before_starting_anything(capsys):
    from evaluation.localiser.__main__ import main

    assert main(["simeval", "--starts", "-1"]) == 2
    assert "--starts" in capsys.readouterr().err
    from evaluation.localiser.simeval import route_of
    from services.sim.world import ground_truth_map, load_world

    truth = ground_truth_map(load_world("default"))
    with pytest.raises(ValueError, match="no tracking route for world 'nowhere'"):
        route_of("nowhere", truth)
    with pytest.raises(ValueError, match=r"\(1.0, 0.8\) -> \(1.0, 3.0\) leaves the navigable"):
        route_of("default", truth, ((1.0, 0.8, 0.0), [(1.0, 3.0)]))  # through the corridor wall
