"""End-to-end scenarios in the simulator: every service as a real process over a loopback
router, one mission each, scored from the run's MCAP recording (evaluation/demo/score.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.recording import summarise
from evaluation.demo.mission import MissionSpec, run_mission
from evaluation.demo.score import load, score
from services.launch.graph import load_profile

pytestmark = pytest.mark.slow


def mission(site_map: Path, tmp_path: Path, **kw):  # type: ignore[no-untyped-def]
    spec = MissionSpec(
        map_dir=site_map,
        raw_scan_points=1_000_000,
        out_dir=tmp_path,
        quiet=True,
        timeout_s=150.0,
        **kw,
    )
    res = run_mission(spec)
    sc = score(load(res.recording))  # scores come from the recording alone
    assert sc.collisions == 0, sc
    return res, sc


def test_free_path_arrives_within_10_cm(site_map, tmp_path):
    _res, sc = mission(
        site_map, tmp_path, world="worlds/default.yaml", goal=(5.0, 0.8), actors_at_x=None
    )
    assert sc.outcome == "arrived", sc
    assert sc.final_error_m <= 0.10, sc
    assert sc.stops == 0 and sc.map_versions == 0


def test_a_person_crossing_stops_the_robot_which_resumes_without_a_patch(site_map, tmp_path):
    _res, sc = mission(
        site_map, tmp_path, world="worlds/scenario_person.yaml", goal=(8.0, 0.8), actors_at_x=4.6
    )
    assert sc.outcome == "arrived", sc
    assert sc.stops >= 1, sc
    assert sc.map_versions == 0, sc  # dynamic: nothing burnt into the map
    assert sc.final_error_m <= 0.10, sc


def test_a_box_on_the_path_is_patched_and_driven_around(site_map, tmp_path):
    res, sc = mission(
        site_map, tmp_path, world="worlds/scenario_box.yaml", goal=(8.5, 0.8), actors_at_x=4.0
    )
    assert sc.outcome == "arrived", sc
    assert sc.stops >= 1 and sc.map_versions >= 1 and sc.replans >= 1, sc
    assert sc.final_error_m <= 0.10, sc
    # the graph's contract, from this run: every declared output was recorded (the box makes
    # the obstacle watch pause the motors), every declared queryable answered
    graph = load_profile("all-in-one")
    recorded = {c["key"] for c in summarise(res.recording)["channels"]}
    values = {"robot": "r1", "site": "lab"}
    declared = {k for n in graph.nodes.values() for k in n.keys("publishes", values)}
    declared |= set(graph.nodes["obstacle_watch"].keys("events", values))
    dropped = {k.format(**values) for k in graph.nodes["recorder"].drops}
    assert dropped and not dropped & recorded, sorted(dropped & recorded)  # off by default
    assert declared - dropped - recorded == set(), sorted(declared - dropped - recorded)
    assert res.answered and all(res.answered.values()), res.answered


def test_an_unreachable_goal_fails_with_the_planners_reason(site_map, tmp_path):
    _res, sc = mission(
        site_map, tmp_path, world="worlds/default.yaml", goal=(11.0, 5.5), actors_at_x=None
    )  # inside the bed
    assert sc.outcome == "failed", sc
    assert "GOAL_OCCUPIED" in sc.reason or "NO_PATH" in sc.reason, sc
    assert sc.distance_m < 0.05, sc  # it never drove off (a localisation turn is on the spot)


def test_depth_capture_killed_mid_drive_stops_the_robot_within_0_6_s_and_it_drives_on(
    site_map, tmp_path
):
    res, sc = mission(
        site_map,
        tmp_path,
        world="worlds/default.yaml",
        goal=(9.0, 0.8),
        actors_at_x=None,
        kills=[(1.5, "depth_capture")],
    )
    assert sc.stop_after_depth_loss_s is not None, sc
    assert sc.stop_after_depth_loss_s <= 0.6, sc  # recorded stamps, not the test's clock
    assert res.recoveries["depth_capture"] is not None, res.recoveries  # restarted, ready again
    assert sc.outcome == "arrived", sc
    assert sc.final_error_m <= 0.10, sc
