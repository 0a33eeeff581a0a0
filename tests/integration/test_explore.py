"""`make explore` on a small world (worlds/two_rooms.yaml: two rooms through a doorway, a crate
and a desk): the whole explore profile in the simulator from no map, until the explorer says
done; the 2-D map and the 3-D scan's map scored against the world's ground truth, then a
mission on the 3-D scan's map from the first room into the second."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.paths import ROOT
from evaluation.demo.mission import MissionSpec, run_mission
from evaluation.explore.run import ExploreSpec, run_explore

WORLD = ROOT / "worlds" / "two_rooms.yaml"
GOAL = (3.4, 0.8)  # the second room, through the doorway at x = 2.5 (world m)


@pytest.mark.slow
def test_the_robot_maps_two_rooms_by_itself_and_a_mission_arrives_on_the_map(
    tmp_path: Path,
) -> None:
    r = run_explore(ExploreSpec(world=str(WORLD), out_dir=tmp_path / "explore", quiet=True))
    print(f"explore: {r.summary()}")
    assert r.state == "done", r.reason
    assert r.collisions == 0
    # the maps lose a cell along every wall (0.90-0.94 on the larger worlds, 0.90-0.91 here,
    # where walls weigh more); what must never happen is an obstacle marked navigable
    assert r.iou >= 0.85 and r.obstacle_cells_navigable == 0, r
    assert r.ate_aligned_m < 0.05
    scan = r.scan
    assert scan.get("obstacle_cells_navigable") == 0, scan
    assert scan["navigable_iou"] >= 0.75, scan  # 0.85-0.89 here
    spec = MissionSpec(
        world=str(WORLD),
        goal=GOAL,
        out_dir=tmp_path / "mission",
        map_dir=Path(scan["map_dir"]),
        prebuilt_map=True,
        actors_at_x=None,
        quiet=True,
    )
    s = run_mission(spec).score
    assert s.outcome == "arrived", s
    assert s.collisions == 0, s
