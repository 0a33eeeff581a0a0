"""The mapper's SLAM on a ray-cast drive round office_loop's ring corridor with drifting
odometry: the trajectory is far closer to the truth than the odometry, a loop closure is found,
kept and optimised, and the map it writes lines up with the world's walls."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED
from evaluation.slam.metrics import ate_rms, rpe
from evaluation.slam.simlog import OFFICE_LOOP_ROUTE, simulated_log, world_grid
from services.map_store.mapfolder import load_map_folder
from services.mapper.occupancy import occupancy_grid
from services.mapper.offline import LogRead, build_map, run_slam, write_outputs
from services.mapper.posegraph import relative
from services.mapper.scanmatch import se2_from_matrix
from services.mapper.slam import grid_rays, scan_points


@pytest.fixture(scope="module")
def drive():
    grid = world_grid("office_loop")
    events = simulated_log(grid, OFFICE_LOOP_ROUTE, seed=3)
    return grid, events, run_slam(events)


def test_slam_beats_odometry_and_closes_the_loop(drive) -> None:
    _, _, run = drive
    assert run.truth is not None
    slam_ate = ate_rms(run.trajectory[:, 1:], run.truth)
    odom_ate = ate_rms(run.odometry, run.truth)
    assert odom_ate > 0.5  # the odometry really drifts
    assert slam_ate < 0.15
    assert slam_ate < 0.2 * odom_ate
    assert rpe(run.trajectory[:, 1:], run.truth, 1.0)["trans_mean_m"] < 0.05
    s = run.slam
    assert s.graph.loop_edges >= 1
    assert s.graph.active_loops() >= 1  # kept by the line process
    assert len(s.graph.optimise_ms) >= 1  # and optimised
    # applied: the optimised keyframes agree with every kept loop measurement
    poses = s.graph.poses()
    for e in s.graph.graph.edges:
        if not (e.uncertain and e.confidence > 0.25):
            continue
        want = se2_from_matrix(np.asarray(e.transformation))
        got = relative(poses[e.target_node_id], poses[e.source_node_id])
        assert math.hypot(got[0] - want[0], got[1] - want[1]) < 0.1
        assert abs(math.remainder(got[2] - want[2], math.tau)) < math.radians(2)


def test_written_map_matches_the_world(drive, tmp_path) -> None:
    world, _, run = drive
    grid = build_map(run)
    write_outputs(tmp_path, run, grid, "simulated", LogRead([], "carmen"))
    loaded = load_map_folder(tmp_path)  # the map store's loader serves it
    assert loaded.grid.shape == grid.shape
    rows = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert rows.shape == (run.slam.stats.scans, 4)
    assert cv2.imread(str(tmp_path / "map.png")) is not None
    # the SLAM frame is the first odometry pose's, which starts at the truth: no alignment
    occ = np.argwhere(loaded.grid.occ == OCCUPIED)
    assert len(occ) > 500
    xy = np.array([loaded.grid.cell_to_world(ix, iy) for iy, ix in occ])
    wall = (world.occ != FREE).view(np.uint8)
    dist_m = cv2.distanceTransform(1 - wall, cv2.DIST_L2, 5) * world.resolution_m
    ix = np.clip(((xy[:, 0] - world.origin_xy_m[0]) / world.resolution_m).astype(int), 0, None)
    iy = np.clip(((xy[:, 1] - world.origin_xy_m[1]) / world.resolution_m).astype(int), 0, None)
    d = dist_m[np.minimum(iy, world.shape[0] - 1), np.minimum(ix, world.shape[1] - 1)]
    assert np.median(d) <= 0.05  # walls where the world has them, within a cell
    assert np.mean(d <= 0.2) > 0.95
    # free cells of the SLAM map are free in the world
    free = np.argwhere(loaded.grid.occ == FREE)
    fxy = np.array([loaded.grid.cell_to_world(ix, iy) for iy, ix in free[::7]])
    fx = ((fxy[:, 0] - world.origin_xy_m[0]) / world.resolution_m).astype(int)
    fy = ((fxy[:, 1] - world.origin_xy_m[1]) / world.resolution_m).astype(int)
    ok = (fx >= 0) & (fx < world.shape[1]) & (fy >= 0) & (fy < world.shape[0])
    assert ok.all()
    assert (world.occ[fy, fx] == FREE).mean() > 0.97


def test_scans_without_returns_keep_their_rows() -> None:
    """Scans with too few returns (a blinded sensor at the start, and later) are not matched
    but keep their place in the trajectory, at the odometry's motion."""
    events = simulated_log(world_grid("office_loop"), OFFICE_LOOP_ROUTE[:2], seed=4)[:40]
    blind = [0, 1, 2, 20]
    for k in blind:
        events[k].scan["ranges_m"][:] = np.nan
    run = run_slam(events)
    assert run.trajectory.shape == (len(events), 4)
    assert run.slam.stats.scans_unmatched >= 1
    assert np.allclose(run.trajectory[:3, 1:], run.odometry[:3])  # the map frame is the odometry's
    assert ate_rms(run.trajectory[:, 1:], run.truth) < 0.05


def test_beams_clear_to_the_nearest_obstacle_or_as_far_as_the_floor_was_seen() -> None:
    """The grid's rays of a scan (`grid_rays`): a beam clears to its band return, to a nearer
    obstacle to robot height the band passes over (a hit too), or, with no return at all (the
    wall beyond the depth range), to just short of where the floor was last seen."""
    beams = 61
    scan = {
        "angle_min": -0.5,
        "angle_increment": 1.0 / (beams - 1),
        "range_min_m": 0.5,
        "range_max_m": 5.5,
        "ranges_m": np.full(beams, np.nan, np.float32),
        "origin_forward_m": 0.0,
    }
    scan["ranges_m"][:5] = 2.0  # a wall piece on the right, so the scan has a return
    hits, ends = grid_rays(scan)
    assert np.array_equal(hits, ends) and len(hits) == 5  # an older recording: as before
    floor = np.full(beams, 1.8, np.float32)
    floor[-5:] = np.nan  # the floor not seen there
    floor[-10:-5] = 0.4  # nearer than the range minimum: not trusted
    obstacle = np.full(beams, np.nan, np.float32)
    obstacle[:5] = 2.0  # the wall is an obstacle too
    obstacle[28:33] = 1.0  # a low box straight ahead, under the band
    scan.update(floor_m=floor, obstacle_m=obstacle)
    hits, ends = grid_rays(scan, max_range_m=1.5)
    assert len(hits) == 5  # the box's face; the wall is beyond the 1.5 m limit
    reach = np.hypot(ends[:, 0], ends[:, 1])
    assert len(ends) == beams - 10 and np.isclose(reach, 1.5).sum() == beams - 10 - 5
    assert np.isclose(reach, 1.0).sum() == 5  # the box stops the floor's clearing
    pose = (0.0, 0.0, 0.0)
    with_floor = occupancy_grid([(pose, hits, ends)] * 2)
    without = occupancy_grid([(pose, scan_points(scan, 1.5))] * 2)

    def cell(g, x, y):
        ix, iy = g.world_to_cell(x, y)
        return g.occ[iy, ix]

    assert cell(with_floor, 0.7, 0.3) == FREE and cell(without, 0.7, 0.3) != FREE
    assert cell(with_floor, 1.0, 0.0) == OCCUPIED  # the box, which the band passes over
    assert cell(with_floor, 1.45, 0.3) != FREE  # beyond the floor's end (less 0.1 m)
    with pytest.raises(ValueError, match="floor_m has"):
        grid_rays({**scan, "floor_m": floor[:10]})
