"""End to end: the simulator's raw scan of a world -> our map, scored against the world's truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.synthetic.site_map import score_map
from services.map_store.__main__ import main
from services.map_store.floor import FloorNotFound
from services.map_store.mapfolder import load_map_folder
from services.map_store.pipeline import build_map
from services.sim import raw_scan as raw_scan_mod
from services.sim import world as world_mod


@pytest.mark.slow
def test_default_world_scan_gives_the_ground_truth_navigable_area(tmp_path, capsys):
    world = world_mod.load_world("default")
    scan = raw_scan_mod.generate_raw_scan(
        world, raw_scan_mod.RawScanConfig(n_points=1_000_000, width=160, seed=3)
    )
    ply = raw_scan_mod.write_raw_scan(scan, tmp_path / "default.ply")
    assert main(["build", str(ply), "--out", str(tmp_path / "map"), "--quiet"]) == 0
    assert "gravity (ply header)" in capsys.readouterr().out
    m = load_map_folder(tmp_path / "map")
    world_to_scan = np.array(json.loads((tmp_path / "default.ply.json").read_text())["transform"])
    world_to_map = np.array(m.meta["transform"]) @ world_to_scan
    truth = world_mod.ground_truth_map(world, 0.05, 0.27)  # FREE = reachable robot centres
    physical = world_mod.obstacle_map(world, 0.05)  # OCCUPIED = something below 0.45 m
    s = score_map(
        m.grid,
        truth,
        world_to_map,
        0.27,
        truth_navigable=truth.occ == 0,
        truth_obstacles=physical.occ == 100,
    )
    assert s.iou >= 0.90, s
    assert s.obstacle_cells_navigable == 0, s

    # without the stored gravity the floor is inferred or refused, never a wall
    try:
        res = build_map(scan.points, up=None, up_source="inferred")
    except FloorNotFound as e:
        assert "--up" in str(e)
    else:
        assert float(res.floor.up @ -scan.gravity) > 0.99
