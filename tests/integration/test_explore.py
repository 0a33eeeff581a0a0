"""The robot maps the default world by itself: every service of the explore profile as a real
process over a loopback router, no map to start with; exploring ends with no reachable
frontier left and a map whose navigable part matches the world's ground truth."""

from __future__ import annotations

import pytest

from evaluation.explore.run import ExploreSpec, run_explore
from services.map_store.mapfolder import load_map_folder
from services.sim.frames import Rigid2D

pytestmark = pytest.mark.slow


def test_exploring_the_default_world_gives_its_navigable_map(tmp_path):
    res = run_explore(ExploreSpec(out_dir=tmp_path, quiet=True, seed=0))
    assert res.state == "done", res
    assert res.iou >= 0.90, res
    assert res.obstacle_cells_navigable == 0, res
    assert res.collisions == 0, res
    assert res.map_dir is not None
    loaded = load_map_folder(res.map_dir)  # the map store's loader takes the folder
    assert loaded.meta["kind"] == "explore" and loaded.navigable.any()
    # and the simulator relates it to its world, as it does a built map (map_frame=<folder>)
    start = Rigid2D.world_to_map(res.map_dir).apply(1.0, 0.8, 0.0)  # the world's start pose
    assert abs(start[0]) < 0.01 and abs(start[1]) < 0.01
