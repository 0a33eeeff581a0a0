"""Three robots on the default site, every service a real process over one loopback router:
each per-robot node runs once per robot, one planner serves all three, and the run is scored
per robot from its MCAP recording."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.recording import summarise
from evaluation.demo.fleet import FleetSpec, run_fleet
from evaluation.demo.score import load, score

pytestmark = pytest.mark.slow

# world frame (m): r1 from the corridor into room A, r2 from room B out into the corridor,
# r3 from the corridor into room C (worlds/fleet.yaml places them)
GOALS = {"r1": (2.8, 3.0), "r2": (4.5, 0.8), "r3": (10.5, 3.6)}
SINGLE_ROBOT_RMS_M = 0.08  # one robot's bound in the simulator (test_localiser_sim.py)


def test_three_robots_three_goals_all_arrive_without_a_collision(site_map: Path, tmp_path: Path):
    res = run_fleet(
        FleetSpec(
            goals=GOALS,
            map_dir=site_map,
            raw_scan_points=1_000_000,
            out_dir=tmp_path,
            depth_rate_hz=15.0,  # three cameras on a shared two-core machine
            timeout_s=200.0,
            quiet=True,
        )
    )
    for robot in GOALS:
        sc = score(load(res.recording, robot))  # from the recording alone
        assert sc.outcome == "arrived", (robot, sc)
        assert sc.final_error_m <= 0.10, (robot, sc)
        assert sc.collisions == 0, (robot, sc)
        assert sc.loc_samples > 50 and sc.loc_rms_m <= SINGLE_ROBOT_RMS_M, (robot, sc)
    # each robot on its own keys, every one recorded
    keys = {c["key"] for c in summarise(res.recording)["channels"]}
    for robot in GOALS:
        for key in (f"kinbot/sim/{robot}/truth", f"kinbot/{robot}/pose", f"kinbot/{robot}/path"):
            assert key in keys, key
    assert not any(k.endswith("/depth") and k.startswith("kinbot/sim/") for k in keys)
