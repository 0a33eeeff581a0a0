"""Two robots meeting head-on in a 1.2 m corridor (worlds/corridor_bay.yaml), every service a
real process over one loopback router, scored from the MCAP recording: the site planner's
give-way rule (services/planner/yielding.py) sends r2, the lower-ranked robot, into the bay
while r1 goes by; then r2 drives on. Both arrive, and they never touch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evaluation.demo.fleet import FleetSpec, run_fleet
from evaluation.demo.score import Recording, load, score
from services.sim.frames import Rigid2D

pytestmark = pytest.mark.slow

# world frame (m): r1 from the corridor's west end to its east end, r2 the other way
GOALS = {"r1": (6.0, 0.6), "r2": (1.0, 0.6)}
BAY_Y_M = 1.2  # the corridor's north wall; the bay lies north of it
BODY_M = 0.40  # robot width: closer centres than this would be a touch


@pytest.fixture(scope="session")
def corridor_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from services.map_store.default_map import ensure_map

    return ensure_map(
        tmp_path_factory.mktemp("maps") / "corridor_bay",
        lambda _s: None,
        "corridor_bay",
        raw_scan_points=1_000_000,
    )


def closest_m(a: Recording, b: Recording) -> float:
    """The robots' closest approach (centres, truth), pairing each of a's samples with b's
    nearest in log time."""
    tb = np.array([t for t, _ in b.truth])
    xb = np.array([[m["x"], m["y"]] for _, m in b.truth])
    best = np.inf
    for t, m in a.truth:
        i = int(np.clip(np.searchsorted(tb, t), 0, len(tb) - 1))
        best = min(best, float(np.hypot(xb[i, 0] - m["x"], xb[i, 1] - m["y"])))
    return best


def test_two_robots_meet_head_on_in_a_narrow_corridor_one_gives_way_both_arrive(
    corridor_map: Path, tmp_path: Path
):
    res = run_fleet(
        FleetSpec(
            world="worlds/corridor_bay.yaml",
            goals=GOALS,
            map_dir=corridor_map,
            map_world="corridor_bay",
            raw_scan_points=1_000_000,
            out_dir=tmp_path,
            depth_rate_hz=10.0,  # two cameras on a shared two-core machine
            timeout_s=240.0,
            quiet=True,
        )
    )
    r1, r2 = (load(res.recording, r) for r in ("r1", "r2"))
    s1, s2 = score(r1), score(r2)
    for sc in (s1, s2):
        assert sc.outcome == "arrived" and sc.final_error_m <= 0.15, sc
        assert sc.collisions == 0, sc
    # r2 was sent to a yield spot, waited there for r1, and was sent on
    gave_way = [p for _, p in r2.path if p.get("yield_to") == "r1"]
    assert gave_way, [p["message"] for _, p in r2.path]
    assert any(n["reason"] == "giving way to r1" for _, n in r2.nav)
    assert not any(p.get("yield_to") for _, p in r1.path)  # r1 never gave way
    # r2 stood in the bay, north of the corridor's wall line, while r1 went by (truth is in
    # the map frame)
    to_world = Rigid2D.world_to_map(corridor_map).inverse()
    north_m = max(to_world.apply(m["x"], m["y"])[1] for _, m in r2.truth)
    assert north_m > BAY_Y_M, f"r2 never entered the bay (north to y = {north_m:.2f} m)"
    assert closest_m(r1, r2) > BODY_M + 0.1
    assert s1.map_versions == 0  # no robot was burnt into the map
