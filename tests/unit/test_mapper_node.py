"""The mapper node on an in-memory bus, fed a ray-cast drive round office_loop (drifting
odometry, a 180 degree laser): a pose for every scan, closer to the truth than the odometry;
loops closed and optimised by the loop step; the grid served on the site's map key lines up
with the world; a patch is burnt in; malformed scans are counted and dropped."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from common.bus import Bus, MemoryTransport
from common.codec import encode
from common.gridmap import FREE, OCCUPIED
from common.mapclient import grid_from_map
from common.service import Context
from evaluation.slam.metrics import ate_rms
from evaluation.slam.simlog import OFFICE_LOOP_ROUTE, simulated_log, world_grid
from services.mapper.main import MapperConfig, MapperNode, odom_at


def odom_msg(t_ns: int, seq: int, pose: tuple[float, float, float]) -> dict:
    return {
        "stamp_ns": t_ns,
        "seq": seq,
        "x": pose[0],
        "y": pose[1],
        "theta": pose[2],
        "left_m": 0.0,
        "right_m": 0.0,
        "moving": True,
    }


@pytest.fixture(scope="module")
def drive():
    world = world_grid("office_loop")
    events = simulated_log(world, OFFICE_LOOP_ROUTE, seed=3)
    bus = Bus(MemoryTransport(), "r1")
    ctx = Context("mapper", bus, logging.getLogger("test-mapper"))
    cfg = MapperConfig(
        max_range_m=8.0, prior_sd_xy_m=0.5, prior_sd_theta_deg=17.0, loops=True, match_scans=True
    )
    node = MapperNode(cfg, ctx)
    poses: list[dict] = []
    bus.subscribe("kinbot/r1/pose", "PoseEstimate", lambda m, _k: poses.append(m))
    t0 = 1_700_000_000_000_000_000
    for i, ev in enumerate(events):
        t = t0 + round(ev.t_s * 1e9)
        bus.publish("kinbot/r1/odom", "Odometry", odom_msg(t, i + 1, ev.odom))
        bus.publish("kinbot/r1/scan", "RangeScan", {**ev.scan, "stamp_ns": t})
        with node.lock:
            assert node._scan_ready()
            node._track()
            pose = node.pose
        bus.publish("kinbot/r1/pose", "PoseEstimate", pose)
        if i % 5 == 0:
            node.close_loops()  # what the loop thread does every loop_period_s
    node.close_loops(force=True)  # what the loop thread does once the robot stands
    node.build_map()
    return world, events, bus, node, poses


def test_every_scan_gives_a_pose_closer_to_the_truth_than_odometry(drive) -> None:
    _, events, _, node, poses = drive
    assert len(poses) == len(events) == node.counts["scans_tracked"]
    est = np.array([[p["x"], p["y"], p["theta"]] for p in poses])
    truth = np.array([ev.truth for ev in events])
    odom = np.array([ev.odom for ev in events])
    assert ate_rms(odom, truth) > 0.5
    # the poses as published (before later optimisations moved them), and after
    assert ate_rms(est, truth) < 0.5 * ate_rms(odom, truth)
    assert ate_rms(node.slam.trajectory()[:, 1:], truth) < 0.15
    assert node.counts["loop_edges"] >= 1 and node.counts["optimisations"] >= 1
    assert all(p["mode"] == "slam" and p["converged"] for p in poses)


def test_the_site_map_is_served_and_lines_up_with_the_world(drive) -> None:
    world, _, bus, _, _ = drive
    replies = bus.get(
        "kinbot/site/lab/map",
        "Map",
        {"layers": ["occ", "navigable"], "robot_radius_m": 0.27},
        "MapRequest",
    )
    (reply,) = replies
    grid = grid_from_map(reply.msg)
    assert reply.msg["navigable"].any()
    # as the offline map's test: walls where the world has them (the frames agree: the map
    # frame is the first odometry pose's, which starts at the truth)
    occ = np.argwhere(grid.occ == OCCUPIED)
    xy = np.asarray(grid.origin_xy_m) + (occ[:, ::-1] + 0.5) * grid.resolution_m
    wall = (world.occ != FREE).view(np.uint8)
    dist_m = cv2.distanceTransform(1 - wall, cv2.DIST_L2, 5) * world.resolution_m
    cells = np.floor((xy - np.asarray(world.origin_xy_m)) / world.resolution_m).astype(int)
    ix = np.clip(cells[:, 0], 0, world.shape[1] - 1)
    iy = np.clip(cells[:, 1], 0, world.shape[0] - 1)
    d = dist_m[iy, ix]
    assert np.median(d) <= 0.05 and np.mean(d <= 0.2) > 0.95, (np.median(d), np.mean(d <= 0.2))


def test_a_patch_is_burnt_in_and_a_bad_scan_is_dropped(drive) -> None:
    _, _, bus, node, _ = drive
    before = node.grid.version
    x, y = node.slam.pose[:2]
    square = [[x + 1, y + 1], [x + 1.3, y + 1], [x + 1.3, y + 1.3], [x + 1, y + 1.3]]
    patch = {"robot": "r1", "reason": "static obstacle", "polygon": square}
    (r,) = bus.get("kinbot/site/lab/map/patch", "PatchReply", patch, "MapPatch")
    assert r.msg["ok"] and r.msg["version"] == before + 1
    g = node.grid
    c = np.floor((np.array([x + 1.15, y + 1.15]) - g.origin_xy_m) / g.resolution_m).astype(int)
    assert g.occ[c[1], c[0]] == OCCUPIED
    node.build_map()  # kept through a rebuild
    g = node.grid
    c = np.floor((np.array([x + 1.15, y + 1.15]) - g.origin_xy_m) / g.resolution_m).astype(int)
    assert g.occ[c[1], c[0]] == OCCUPIED and g.version == before + 2
    (bad,) = bus.get(
        "kinbot/site/lab/map/patch", "PatchReply", {"robot": "r1", "polygon": [[0, 0]]}, "MapPatch"
    )
    assert not bad.msg["ok"] and bad.msg["code"] == "BAD_FIELD"
    rejected = bus.counters.rejected
    bus.transport.put("kinbot/r1/scan", encode({"stamp_ns": 5, "ranges_m": "no"}))
    bus.transport.put("kinbot/r1/scan", b"\xc1 not msgpack")
    assert bus.counters.rejected == rejected + 2
    assert (g.occ == FREE).any()


def test_odometry_is_interpolated_at_the_scan_stamp() -> None:
    stamps = [10, 20, 30]
    poses = [(0.0, 0.0, 3.0), (1.0, 0.0, -3.0), (2.0, 2.0, -3.0)]
    assert odom_at(stamps, poses, 5) is None and odom_at(stamps, poses, 31) is None
    assert odom_at(stamps, poses, 20) == poses[1]
    x, y, th = odom_at(stamps, poses, 15)
    assert (x, y) == (0.5, 0.0) and abs(abs(th) - np.pi) < 0.01  # across +-pi, not through 0


def test_a_graph_optimised_in_another_process_gives_the_same_poses(drive) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from services.mapper.posegraph import solve

    _, _, _, node, _ = drive
    snap = node.slam.graph.snapshot()
    here, _ = solve(snap)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        there, ms = pool.submit(solve, snap).result()
    assert ms > 0 and len(there) == len(here) == len(node.slam.keyframes)
    assert np.allclose(np.array(there), np.array(here), atol=1e-9)


def test_without_scan_matching_the_poses_are_the_odometry() -> None:
    events = simulated_log(world_grid("office_loop"), OFFICE_LOOP_ROUTE[:3], seed=2)[:80]
    cfg = MapperConfig(max_range_m=8.0).slam()  # match_scans off, the default
    from services.mapper.slam import Slam, scan_points

    slam = Slam(cfg)
    for ev in events:
        slam.update(ev.t_s, scan_points(ev.scan, 8.0), ev.odom)
    odom = np.array([ev.odom for ev in events])
    assert np.allclose(slam.trajectory()[:, 1:], odom, atol=1e-9)
    assert len(slam.keyframes) >= 2 and slam.stats.weak_matches == 0
