"""The whole pipeline on synthetic rooms with a known ground-truth map."""

from __future__ import annotations

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED
from evaluation.synthetic.site_map import default_room, random_pose, sample_raw_scan, score_map
from services.map_store.floor import FloorNotFound
from services.map_store.pipeline import BuildConfig, BuildError, build_map


@pytest.fixture(scope="module")
def built():
    rng = np.random.default_rng(7)
    room = default_room()
    pose = random_pose(rng, tilt_deg=40.0)
    pts = sample_raw_scan(room, 400_000, rng, pose=pose)
    up = pose[:3, :3] @ [0.0, 0.0, 1.0]
    return room, pose, build_map(pts, up=up)


def test_tilted_noisy_room_matches_ground_truth(built):
    room, pose, res = built
    world_to_map = res.transform @ pose
    # the floor went to z = 0 with +Z up: only a turn about Z and a shift remain
    assert np.allclose(world_to_map[2, :3], [0, 0, 1], atol=2e-3)
    assert abs(world_to_map[2, 3]) < 0.01
    # and the walls were turned onto the map's axes
    yaw = np.degrees(np.arctan2(world_to_map[1, 0], world_to_map[0, 0]))
    assert abs((yaw + 45) % 90 - 45) < 1.0
    s = score_map(res.grid, room.truth_grid(), world_to_map, 0.27)
    assert s.iou >= 0.85, s
    assert s.obstacle_cells_navigable == 0, s


def test_obstacles_are_in_the_band_and_the_floor_is_clear_of_them(built):
    _, _, res = built
    z = res.obstacles[:, 2]
    assert z.min() > 0 and z.max() <= 0.45
    floor = res.navigable_floor
    assert np.all(floor[:, 2] == 0)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(res.obstacles[:, :2]).query(floor[:, :2])
    assert d.min() > 0.27 - 0.01  # within a fine cell of the thesis' radius
    # every obstacle point lies in an occupied cell
    g = res.grid
    ix = ((res.obstacles[:, 0] - g.origin_xy_m[0]) / g.resolution_m).astype(int)
    iy = ((res.obstacles[:, 1] - g.origin_xy_m[1]) / g.resolution_m).astype(int)
    assert np.all(g.occ[iy, ix] == OCCUPIED)


def test_map_navigable_layer_reproduces_the_thesis_navigable_floor(built):
    _, _, res = built
    g = res.grid
    per_cell = np.zeros(g.shape)
    f = res.navigable_floor
    ix = ((f[:, 0] - g.origin_xy_m[0]) / g.resolution_m).astype(int)
    iy = ((f[:, 1] - g.origin_xy_m[1]) / g.resolution_m).astype(int)
    np.add.at(per_cell, (iy, ix), 1)
    nav = g.navigable(0.27)
    # never navigable where the thesis' pipeline removed the floor ...
    assert np.count_nonzero(nav & (per_cell == 0)) == 0
    assert np.all(g.occ[nav] == FREE)
    # ... and close to it otherwise (cell quantisation of obstacles costs a thin ring)
    mostly = per_cell >= 0.5 * per_cell.max()
    assert np.count_nonzero(nav & mostly) / np.count_nonzero(nav | mostly) > 0.9


def test_step_counts_shrink_as_in_the_thesis(built):
    _, _, res = built
    names = [s.name for s in res.steps]
    assert names[:3] == ["voxel", "outliers", "plane"] and names[-3:] == [
        "overlap",
        "cluster",
        "grid",
    ]
    v, o = res.step("voxel"), res.step("outliers")
    assert v.n_out < v.n_in and o.n_in == v.n_out and 0 < o.n_in - o.n_out < 0.05 * o.n_in
    assert res.step("cluster").n_out <= res.step("overlap").n_out <= res.step("upsample").n_out
    meta = res.meta()
    assert np.array(meta["transform"]).shape == (4, 4) and meta["parameters"]["voxel_m"] == 0.035


def test_scan_in_millimetres_is_refused_clearly():
    rng = np.random.default_rng(2)
    pts = sample_raw_scan(default_room(), 50_000, rng) * 1000.0
    with pytest.raises((BuildError, FloorNotFound)):
        build_map(pts, up=np.array([0, 0, 1.0]))


def test_empty_and_nan_clouds():
    with pytest.raises(BuildError, match="no finite points"):
        build_map(np.full((100, 3), np.nan))
    with pytest.raises(BuildError, match="shape"):
        build_map(np.zeros((10, 2)))
    # NaN rows are dropped, the rest builds
    rng = np.random.default_rng(4)
    pts = sample_raw_scan(default_room(), 100_000, rng)
    pts[::5] = np.nan
    res = build_map(pts, BuildConfig(), up=np.array([0, 0, 1.0]))
    assert res.step("voxel").n_in == 80_000
