"""Faults survived by a whole mission: every node killed in turn (kill -9, restarted by the
launcher), the router among them, and a shuffled start order with one core kept busy.

Each is one mission of real processes over a loopback router, scored from its MCAP recording;
what the robot did around each fault comes from the simulator's truth in that recording
(evaluation/demo/faults.py), so no bound here reads the test's own clock.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

from evaluation.demo.faults import fault_effects
from evaluation.demo.mission import MissionSpec, run_mission
from evaluation.demo.score import load, score
from services.navigator.executive import NavParams
from tests.support import Proc

pytestmark = pytest.mark.slow

# nodes whose loss leaves the robot without eyes, a pose, a driver or a wheel loop: it must stop
MUST_STOP = {"depth_capture", "obstacle_watch", "localiser", "navigator", "motor_gateway", "router"}
# the navigator's pose timeout (1.5 s), its watch timeout (1.0 s) or a lost link, then braking
STOP_WITHIN_S = 3.5
BRAKE_S = 1.0  # from a pause to rest, at most
KILLED = [
    "localiser",
    "planner",
    "map_store",
    "obstacle_watch",
    "navigator",
    "motor_gateway",
    "recorder",
    "depth_capture",
    "router",
]


def pose_gap_s(rec: Any, t_kill: float) -> float:
    """Seconds between the last pose recorded before `t_kill` and the first one after it."""
    before = [t for t, _ in rec.pose if t <= t_kill]
    after = [t for t, _ in rec.pose if t > t_kill]
    return (after[0] if after else float("inf")) - (before[-1] if before else t_kill)


def mission(site_map: Path, out_dir: Path, **kw: Any) -> MissionSpec:
    """A quiet mission in the default world without actors, on the session's map."""
    return MissionSpec(
        map_dir=site_map,
        raw_scan_points=1_000_000,
        out_dir=out_dir,
        quiet=True,
        world="worlds/default.yaml",
        actors_at_x=None,
        timeout_s=240.0,
        **kw,
    )


def test_every_node_killed_in_turn_mid_mission_the_robot_stops_where_it_must_and_arrives(
    site_map, tmp_path
):
    # one kill every 2.5 s of driving, each once the node killed before it is ready again
    kills = [(1.5 + 2.5 * i, name) for i, name in enumerate(KILLED)]
    res = run_mission(mission(site_map, tmp_path, goal=(10.5, 3.6), kills=kills))
    rec = load(res.recording)
    sc = score(rec)
    effects = fault_effects(rec, res.faults, res.goal_s)
    for e in effects:
        e.ready_again_s = res.recoveries.get(e.node)
    report = "\n".join(e.line() for e in effects)
    (tmp_path / "faults.txt").write_text(report + "\n")
    print(report)
    assert [e.node for e in effects] == KILLED, report
    assert all(e.ready_again_s is not None for e in effects), report
    pose_gap = pose_gap_s(rec, dict(res.faults)["localiser"])
    report += f"\nposes: {pose_gap:.2f} s between the last before the localiser's kill and the next"
    for e in effects:  # recorded time: the simulator's truth, not this test's clock
        # back with a pose within the navigator's limit plus a braking time: the pause it sends
        # on a stale pose is undone by the returning pose before the robot comes to rest
        if e.node == "localiser" and pose_gap <= NavParams().pose_timeout_s + BRAKE_S:
            continue
        if e.node in MUST_STOP and e.moving:
            assert e.rest_after_s is not None and e.rest_after_s <= STOP_WITHIN_S, report
    assert sc.collisions == 0, sc
    assert sc.outcome == "arrived", (sc, report)
    # arrival is judged on the estimate (0.10 m goal tolerance); after the localiser's restart
    # from its saved pose the estimate may be off by up to the 5 cm tracking target
    assert sc.final_error_m <= 0.10 + 0.05, sc


def test_a_shuffled_start_with_one_core_busy_still_arrives(site_map, tmp_path):
    busy = Proc([sys.executable, "-c", "while True: pass"], tmp_path / "busy.log")
    try:
        spec = mission(site_map, tmp_path, goal=(9.0, 0.8), shuffle_seed=7, max_delay_s=10.0)
        res = run_mission(spec)
    finally:
        busy.stop()
    sc = score(load(res.recording))
    assert sc.collisions == 0, sc
    assert sc.outcome == "arrived", sc
    assert sc.final_error_m <= 0.10, sc
