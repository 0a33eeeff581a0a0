"""`make explore` on a small world (worlds/small_room.yaml: one room with a crate and a desk):
the whole explore profile in the simulator from no map, until the explorer says done; the 2-D
map and the 3-D scan's map scored against the world's ground truth, and the planner's route
across the room on each. (`make demo MAP=` runs whole missions on explored maps; a mission here
would take the suite past its budget.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from common.paths import ROOT
from evaluation.explore.run import ExploreSpec, run_explore
from services.map_store.mapfolder import load_map_folder
from services.planner.planner import plan
from services.sim.frames import Rigid2D

WORLD = ROOT / "worlds" / "small_room.yaml"
START, GOAL = (0.7, 0.7), (2.6, 0.6)  # the start and the room's far end (world m)


@pytest.mark.slow
def test_the_robot_maps_a_room_by_itself_and_the_planner_crosses_it_on_either_map(
    tmp_path: Path,
) -> None:
    r = run_explore(ExploreSpec(world=str(WORLD), out_dir=tmp_path / "explore", quiet=True))
    print(f"explore: {r.summary()}")
    assert r.state == "done", r.reason
    assert r.collisions == 0
    # the maps lose a cell along every wall (0.91-0.95 on the larger worlds; walls weigh more
    # here); what must never happen is an obstacle marked navigable
    assert r.iou >= 0.85 and r.obstacle_cells_navigable == 0, r
    assert r.ate_aligned_m < 0.05
    scan = r.scan  # the volume carved by the mapper's map, free where it saw free (alone 0.84-0.89)
    assert scan.get("obstacle_cells_navigable") == 0, scan
    assert scan["navigable_iou"] >= 0.85, scan
    assert r.map_dir is not None
    for folder in (r.map_dir, Path(scan["map_dir"])):
        to_map = Rigid2D.world_to_map(folder)
        grid = load_map_folder(folder).grid
        a, b = to_map.apply(*START), to_map.apply(*GOAL)
        route = plan(grid, (a[0], a[1]), (b[0], b[1]))
        assert 1.8 < route.length_m < 3.0, (folder, route.length_m)
