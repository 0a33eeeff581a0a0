"""Three robots on the default site, every service a real process over one loopback router:
each per-robot node runs once per robot, one planner serves all three, and the run is scored
per robot from its MCAP recording."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from common.recording import summarise
from evaluation.demo.fleet import FleetResult, FleetSpec, run_fleet
from evaluation.demo.score import load, score

pytestmark = pytest.mark.slow

# world frame (m): r1 from the corridor into room A, r2 from room B out into the corridor,
# r3 from the corridor into room C (worlds/fleet.yaml places them)
GOALS = {"r1": (2.8, 3.0), "r2": (4.5, 0.8), "r3": (10.5, 3.6)}
SINGLE_ROBOT_RMS_M = 0.08  # one robot's bound in the simulator (test_localiser_sim.py)


def fleet(site_map: Path, tmp_path: Path, **kw: Any) -> FleetResult:
    spec = FleetSpec(
        map_dir=site_map,
        raw_scan_points=1_000_000,
        out_dir=tmp_path,
        depth_rate_hz=10.0,  # several cameras on a shared two-core machine
        timeout_s=200.0,
        quiet=True,
        **kw,
    )
    return run_fleet(spec)


def test_three_robots_three_goals_all_arrive_without_a_collision(site_map: Path, tmp_path: Path):
    res = fleet(site_map, tmp_path, goals=GOALS)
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


def test_a_robot_in_the_way_stops_the_other_is_not_patched_and_it_drives_on(
    site_map: Path, tmp_path: Path
):
    """r2 stands in the corridor facing r1, whose goal is past it: r1 stops for r2 and r2 is not
    burnt into the site map (the map store refuses a patch on a robot); once r1 has been paused
    for 2 s r2 drives off into room B, and r1 drives on to its goal."""
    res = fleet(
        site_map,
        tmp_path,
        world="worlds/fleet_parked.yaml",
        goals={"r1": (5.0, 0.8), "r2": (6.5, 3.0)},
        after_pause={"r2": ("r1", 2.0)},
    )
    r1, r2 = (score(load(res.recording, r)) for r in ("r1", "r2"))
    assert r1.stops >= 1, r1  # it stopped for r2
    assert r1.map_versions == 0, r1  # no robot in the site map
    for sc in (r1, r2):
        # r2 fills r1's view close up: r1's localiser leaves the beams on r2 out (without that,
        # r1 arrived 7-15 cm off; with it 2-4 cm, five runs each)
        assert sc.outcome == "arrived" and sc.final_error_m <= 0.10, sc
        assert sc.loc_rms_m <= SINGLE_ROBOT_RMS_M, sc
        assert sc.collisions == 0, sc
