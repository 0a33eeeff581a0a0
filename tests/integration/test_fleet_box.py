"""Two robots on one site (worlds/fleet_box.yaml), every service a real process over one loopback
router, one run shared by two tests and scored from its MCAP recording: r1 meets the box
scenario's box in the corridor and patches it into the site map; r2, already on its way from
room A on a path through the box's place, is re-planned around it before it gets there and never
stops for it. Once r1 is past room C's door, every per-robot process of r1 is killed for good;
r2, still in the corridor, drives on into room C and arrives."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from common.messages import ObstacleEvent
from evaluation.demo.fleet import FleetResult, FleetSpec, run_fleet
from evaluation.demo.score import Recording, load, score
from services.sim.frames import Rigid2D

pytestmark = pytest.mark.slow

# world frame (m): r1 past the box to the corridor's east end, r2 out of room A and along the
# corridor into room C (it turns into the door 1 m short of where r1 is killed)
GOALS = {"r1": (11.4, 0.8), "r2": (10.0, 2.8)}
BOX_XY_M = (6.6, 1.1)  # worlds/scenario_box.yaml, 0.3 m square
BOX_HALF_M = 0.15
HALF_WIDTH_M = 0.20  # the robot's
STOP_DISTANCE_M = 0.8  # the obstacle watch's (deploy/params.yaml)


def r1_past_door_c(x: float, _y: float) -> bool:
    return x > 10.9  # world frame (m): r2, following, still has its turn into room C ahead


@pytest.fixture(scope="module")
def run(site_map: Path, tmp_path_factory: pytest.TempPathFactory) -> FleetResult:
    return run_fleet(
        FleetSpec(
            world="worlds/fleet_box.yaml",
            goals=GOALS,  # type: ignore[arg-type]
            map_dir=site_map,
            raw_scan_points=1_000_000,
            out_dir=tmp_path_factory.mktemp("fleet_box"),
            depth_rate_hz=10.0,  # two cameras on a shared two-core machine
            timeout_s=150.0,
            # r2 sets off on a path through the box's place once r1 has stood before the box
            # for 0.5 s, 2.5 s before the box counts as static
            after_pause={"r2": ("r1", 0.5)},
            kills={"r1": r1_past_door_c},
            quiet=True,
        )
    )


def box_gap_m(to_world: Rigid2D, xy: list[list[float]]) -> float:
    """Least distance (m) from the polyline `xy` (map frame), sampled every 2 cm, to the box."""
    pts = []
    for (ax, ay), (bx, by) in itertools.pairwise(xy):
        n = max(2, int(math.hypot(bx - ax, by - ay) / 0.02) + 1)
        pts += [(ax + (bx - ax) * s, ay + (by - ay) * s) for s in np.linspace(0.0, 1.0, n)]
    w = np.array([to_world.apply(x, y)[:2] for x, y in pts])
    d = np.maximum(np.abs(w - np.array(BOX_XY_M)) - BOX_HALF_M, 0.0)
    return float(np.min(np.hypot(d[:, 0], d[:, 1])))


def to_box_m(to_world: Rigid2D, xy: tuple[float, float]) -> float:
    """Distance (m) from the point `xy` (map frame) to the box's nearest side."""
    return box_gap_m(to_world, [list(xy), list(xy)])


def truth_xy(rec: Recording, t: float) -> tuple[float, float]:
    s = min(rec.truth, key=lambda ts: abs(ts[0] - t))[1]
    return s["x"], s["y"]


def sees_box(to_world: Rigid2D, e: ObstacleEvent) -> bool:
    """An obstacle event with a point in the corridor on the box (within 5 cm of it)."""
    pts = e.get("blocking_points") or []
    return e["state"] in ("blocked", "static") and any(
        to_box_m(to_world, (x, y)) <= 0.05 for x, y in pts
    )


def test_a_box_r1_patches_is_in_r2s_next_plan_and_r2_never_stops_for_it(
    run: FleetResult, site_map: Path
):
    to_world = Rigid2D.world_to_map(site_map).inverse()
    r1, r2 = (load(run.recording, r) for r in ("r1", "r2"))
    s1, s2 = score(r1), score(r2)
    # r1 stopped at the box and patched it: a new map version, announced as r1's patch
    assert s1.stops >= 1, s1
    patched = [(t, v) for t, v in r1.version if v["reason"].startswith("patch from r1")]
    assert patched, [v for _, v in r1.version]
    t_patch, version = patched[0][0], patched[0][1]["version"]
    ok = [(t, p) for t, p in r2.path if p["status"] == "OK" and p["goal_id"] == "fleet-r2"]
    assert ok, [p["message"] for _, p in r2.path]
    # r2's first path ran through the box's place (the map had no box yet)
    assert ok[0][1]["map_version"] < version, ok[0]
    assert box_gap_m(to_world, ok[0][1]["waypoints"]) < HALF_WIDTH_M, ok[0]
    # re-planned on r1's patch while still short of the box's stopping distance, and every
    # path from then on keeps r2's body clear of the box
    later = [(t, p) for t, p in ok if p["map_version"] >= version]
    assert later, [p["map_version"] for _, p in ok]
    t_replan = later[0][0]
    assert t_replan >= t_patch
    assert to_box_m(to_world, truth_xy(r2, t_replan)) > STOP_DISTANCE_M + HALF_WIDTH_M
    for _, p in later:
        assert box_gap_m(to_world, p["waypoints"]) > HALF_WIDTH_M, p
    # r2 never stopped for the box: the box was never within its stopping distance, nor in its
    # corridor at all once on the new path, nor static for r2's watch
    at_box = [(t, e) for t, e in r2.obstacle if sees_box(to_world, e)]
    assert not [e for _, e in at_box if e["distance_m"] <= STOP_DISTANCE_M], at_box
    assert not [e for t, e in at_box if t > t_replan], at_box
    assert not [e for _, e in r2.obstacle if e["state"] == "static"]
    # a pause for stale depth (a stalled simulator) may come; one for an obstacle may not
    for_obstacle = [n for _, n in r2.nav if n["reason"].startswith(("within stopping", "static"))]
    assert not for_obstacle, for_obstacle
    assert s2.outcome == "arrived" and s2.final_error_m <= 0.10, s2
    assert s1.collisions == 0 and s2.collisions == 0, (s1, s2)


def test_one_robots_services_killed_the_other_carries_on(run: FleetResult):
    t_kill = run.killed.get("r1")
    assert t_kill is not None, "r1 never got past room C's door"
    r1, r2 = (load(run.recording, r) for r in ("r1", "r2"))
    # r1's nodes stayed down: nothing of its own after the kill (allow for the recorder's queue)
    for kind in ("pose", "nav", "motor"):
        late = [t for t, _ in getattr(r1, kind) if t > t_kill + 1.0]
        assert not late, (kind, len(late))
    log = run.log.read_text()
    for node in ("depth_capture", "motor_gateway", "localiser", "obstacle_watch", "navigator"):
        assert f"{node}@r1 | exited (-9)" in log, node
    assert "ready again" not in log  # nothing restarted, r1's nodes nor r2's
    # r2 was still under way when r1 went down, drove on and arrived
    after = np.array([(m["x"], m["y"]) for t, m in r2.truth if t >= t_kill])
    assert len(after) > 1
    driven_m = float(np.sum(np.hypot(*np.diff(after, axis=0).T)))
    assert driven_m > 1.0, f"r2 drove {driven_m:.2f} m after r1's kill"
    s2 = score(r2)
    assert s2.outcome == "arrived" and s2.final_error_m <= 0.10, s2
    assert s2.collisions == 0 and score(r1).collisions == 0
