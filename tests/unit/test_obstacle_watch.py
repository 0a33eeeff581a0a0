"""Obstacle watch algorithms: points from depth, corridor along the path, static/dynamic,
clustering and the map-frame transform (thesis 4.4, eq. 4.4–4.9)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation.synthetic.depth_scene import box_frame
from services.obstacle_watch import corridor as cor
from services.obstacle_watch.classify import ObstacleClassifier
from services.obstacle_watch.cluster import obstacle_cluster, patch_polygon
from services.obstacle_watch.points import CameraGeometry, DepthProjector
from services.obstacle_watch.pose import (
    PoseTracker,
    compose,
    robot_to_map,
    thesis_obstacle_transform,
)
from services.obstacle_watch.watch import ObstacleWatch, WatchParams

BOX = ((2.0, -0.2, 0.0), (2.3, 0.2, 0.5))  # 30 cm deep, 40 cm wide, 50 cm tall, 2 m ahead


def band_points(frame: dict, z_min: float = 0.03, z_max: float = 0.33) -> np.ndarray:
    return DepthProjector(CameraGeometry.of_frame(frame), z_min, z_max).points(frame["depth_mm"])


# ------------------------------------------------------------------ points


@pytest.mark.parametrize(
    ("height_m", "forward_m", "pitch_rad"),
    [(0.25, 0.0, 0.0), (0.40, 0.12, 0.30), (0.25, -0.05, -0.05)],
)
def test_points_of_a_box_lie_on_its_front_face_and_the_floor_is_dropped(
    height_m, forward_m, pitch_rad
):
    frame = box_frame([BOX], height_m=height_m, forward_m=forward_m, pitch_rad=pitch_rad)
    pts = band_points(frame)
    assert len(pts) > 1000
    # the camera sees the front face x = 2.0 (depth quantised to 1 mm along the ray)
    assert np.abs(pts[:, 0] - 2.0).max() < 0.01
    assert pts[:, 1].min() >= -0.2 - 0.01 and pts[:, 1].max() <= 0.2 + 0.01
    assert pts[:, 2].min() >= 0.03 and pts[:, 2].max() <= 0.33
    # the band is filled: points near both height limits and across the whole width
    assert pts[:, 2].min() < 0.05 and pts[:, 2].max() > 0.30
    assert pts[:, 1].min() < -0.18 and pts[:, 1].max() > 0.18


def test_an_empty_floor_gives_no_points_and_out_of_range_returns_are_ignored():
    assert len(band_points(box_frame([]))) == 0
    far = box_frame([((6.0, -1, 0), (6.5, 1, 1))])  # beyond 5.5 m: no return at all
    assert len(band_points(far)) == 0


@pytest.mark.parametrize(
    ("pitch_rad", "floor", "noise_per_m2"),
    [
        (0.0, (0.0, 0.0, 0.0), 0.0),
        (0.3, (0.017, 0.006, -0.011), 0.0015),
        (-0.05, (-0.02, 0.03, 0.04), 0.0015),
    ],
)
def test_the_band_table_keeps_exactly_the_pixels_whose_point_lies_in_the_band(
    pitch_rad, floor, noise_per_m2
):
    """Every pixel of a random depth image, projected and tested one by one in floats,
    against the table's uint16 depth intervals (pixels within 1 mm of a limit are left out:
    the table rounds the limits to whole millimetres inwards)."""
    frame = box_frame([], width=320, pitch_rad=pitch_rad)
    g = CameraGeometry.of_frame(frame)
    depth = np.random.default_rng(3).integers(0, 6000, (g.height, g.width)).astype(np.uint16)
    z_min, z_max = 0.02, 0.33
    proj = DepthProjector(g, z_min, z_max, 1, floor, noise_per_m2)
    kept = proj.mask(depth)
    u, v = np.meshgrid(np.arange(g.width, dtype=np.float64), np.arange(g.height, dtype=np.float64))
    a, b = (u - g.cx) / g.fx, (v - g.cy) / g.fy
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    fa, fb, fc = floor

    def above(z: np.ndarray) -> np.ndarray:  # height above the floor, and the band's bottom
        x = g.forward_m + z * (cp - b * sp)
        h = g.height_m + z * (-sp - b * cp) - (fa * x + fb * (-a * z) + fc)
        return h - (z_min + noise_per_m2 * z * z)

    def top(z: np.ndarray) -> np.ndarray:
        x = g.forward_m + z * (cp - b * sp)
        return z_max - (g.height_m + z * (-sp - b * cp) - (fa * x + fb * (-a * z) + fc))

    z = depth * 0.001
    inside = (z >= g.min_range_m) & (z <= g.max_range_m) & (above(z) >= 0) & (top(z) >= 0)
    sure = np.ones_like(inside)
    for dz in (-0.001, 0.001):  # a limit between z - 1 mm and z + 1 mm: either answer
        zz = z + dz
        sure &= (above(zz) >= 0) == (above(z) >= 0)
        sure &= (top(zz) >= 0) == (top(z) >= 0)
        sure &= ((zz >= g.min_range_m) & (zz <= g.max_range_m)) == (
            (z >= g.min_range_m) & (z <= g.max_range_m)
        )
    assert sure.mean() > 0.95 and inside[sure].sum() > 500
    assert np.array_equal(kept[sure], inside[sure])
    pts = proj.points(depth)
    assert len(pts) == kept.sum()
    assert pts[:, 2].min() >= z_min - 1e-3 and pts[:, 2].max() <= z_max + 1e-3


def test_stride_keeps_the_geometry_and_a_wrong_image_size_is_refused():
    frame = box_frame([BOX])
    g = CameraGeometry.of_frame(frame)
    full = DepthProjector(g, 0.03, 0.33).points(frame["depth_mm"])
    half = DepthProjector(g, 0.03, 0.33, stride=2).points(frame["depth_mm"])
    assert 0.2 < len(half) / len(full) < 0.3
    assert np.abs(half[:, 0] - 2.0).max() < 0.01
    with pytest.raises(ValueError, match="shape"):
        DepthProjector(g, 0.03, 0.33).points(frame["depth_mm"][:100])
    bad = dict(frame)
    del bad["fx"]
    with pytest.raises(ValueError, match="fx"):
        CameraGeometry.of_frame(bad)


# ------------------------------------------------------------------ corridor

PATH = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [4.0, 2.0]])
HW = 0.23


def blob(x: float, y: float, n: int = 40, r: float = 0.03, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-r, r, (n, 2)) + np.array([x, y])


def test_a_point_beside_the_path_does_not_block_but_one_on_the_second_segment_does():
    c = cor.along_path(PATH, (0.0, 0.0, 0.0), 0, 5.5, HW)
    beside = blob(1.0, 0.5)
    assert not cor.check(c, beside, 20, 0.3).blocked
    # (2.0, 1.2) is 1.2 m along the second segment: 2.0 + 1.2 m along the path
    hit = cor.check(c, np.vstack([beside, blob(2.0, 1.2)]), 20, 0.3)
    assert hit.blocked and hit.segment == 1
    assert hit.distance_m == pytest.approx(3.2 - 0.03, abs=0.02)
    assert hit.points == 40 and hit.mask[40:].all() and not hit.mask[:40].any()


def test_distance_counts_from_where_the_robot_is_and_follows_its_heading():
    # robot 1.2 m along the first segment, turned 90 deg left (about to turn at the corner
    # it has not reached yet: impossible for the real robot, but the geometry must hold)
    pose = (1.2, 0.0, math.pi / 2)
    c = cor.along_path(PATH, pose, 0, 5.5, HW)
    obstacle_map = blob(2.0, 1.0, r=0.01)
    # the same obstacle in the robot frame: forward = +y map, left = -x map
    local = np.stack([obstacle_map[:, 1] - 0.0, -(obstacle_map[:, 0] - 1.2)], axis=1)
    hit = cor.check(c, local, 20, 0.3)
    assert hit.blocked and hit.segment == 1
    assert hit.distance_m == pytest.approx(0.8 + 1.0, abs=0.02)


def test_corridor_stops_at_the_sensor_range_and_rejects_scattered_noise():
    c = cor.along_path(PATH, (0.0, 0.0, 0.0), 0, 3.0, HW)
    assert c.length_m == pytest.approx(3.0)
    assert not cor.check(c, blob(3.0, 2.0), 20, 0.3).blocked  # 5 m along: out of range
    rng = np.random.default_rng(1)
    noise = np.stack([rng.uniform(0.5, 2.0, 30), rng.uniform(-0.2, 0.2, 30)], axis=1)
    hit = cor.check(cor.straight(2.0, HW), noise, 20, 0.1)
    assert hit.points == 30 and not hit.blocked  # 30 points spread over 1.5 m are not a wall
    hit = cor.check(cor.straight(2.0, HW), np.vstack([noise, blob(1.5, 0.0)]), 20, 0.1)
    assert hit.blocked and hit.distance_m == pytest.approx(1.47, abs=0.03)


def test_locate_follows_the_robot_along_the_path_and_never_goes_back():
    assert cor.locate(PATH, (1.0, 0.05)) == 0
    assert cor.locate(PATH, (2.0, 0.0)) == 1  # on the corner: the segment leaving it
    assert cor.locate(PATH, (2.02, 1.5)) == 1
    assert cor.locate(PATH, (1.0, 0.0), first=2) == 2


# ------------------------------------------------------------------ static / dynamic


def test_static_after_three_seconds_counted_from_when_the_robot_stopped():
    c = ObstacleClassifier(static_after_s=3.0, clear_after_s=0.3)
    assert c.update(0.0, True, True, moving=True) == "blocked"
    assert c.update(0.5, True, True, moving=True) == "blocked"  # still braking
    assert c.update(0.6, True, True, moving=False) == "blocked"  # stopped: clock starts
    assert c.update(3.5, True, True, moving=False) == "blocked"
    assert c.update(3.6, True, True, moving=False) == "static"
    assert c.update(5.0, True, True, moving=False) == "static"  # kept until a new path
    c.reset()
    assert c.state == "clear"


def test_an_obstacle_that_leaves_within_three_seconds_is_dynamic_then_clear():
    c = ObstacleClassifier(static_after_s=3.0, clear_after_s=0.3, dynamic_hold_s=0.5)
    c.update(0.0, True, True, moving=False)
    c.update(1.0, True, True, moving=False)
    assert c.update(1.1, False, False, moving=False) == "blocked"  # one empty frame: not yet
    assert c.update(1.2, True, True, moving=False) == "blocked"
    assert c.update(1.4, False, False, moving=False) == "blocked"
    assert c.update(1.55, False, False, moving=False) == "dynamic"
    assert c.update(1.9, False, False, moving=True) == "dynamic"
    assert c.update(2.1, False, False, moving=True) == "clear"


def test_an_obstacle_seen_far_ahead_that_goes_away_is_just_clear():
    c = ObstacleClassifier()
    assert c.update(0.0, True, False, moving=True) == "blocked"
    assert c.update(10.0, True, False, moving=False) == "blocked"  # far: never static
    assert c.update(10.4, False, False, moving=False) == "clear"


def test_watch_pauses_at_the_stopping_distance_and_patches_a_static_box():
    p = WatchParams(stop_distance_m=0.8)
    w = ObstacleWatch(p, robot="r1")
    w.on_path({"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [3, 0], [3, 3]]})
    w.on_pose({"x": 0.5, "y": 0.0, "theta": 0.0})
    w.on_motor({"state": "moving"})
    far_frame = box_frame([((1.5, -0.2, 0.0), (1.8, 0.2, 0.5))])
    for _ in range(p.persist_frames - 1):  # beyond the stopping distance: it must persist
        first = w.on_frame(far_frame, 0.0)
        assert first.hit is not None and first.hit.blocked
        assert first.event["state"] == "clear" and not first.event["blocked"]
    far = w.on_frame(far_frame, 0.0)
    assert far.event["state"] == "blocked" and far.event["blocked"] and not far.pause
    assert far.event["distance_m"] == pytest.approx(1.5, abs=0.01)
    w.on_pose({"x": 1.3, "y": 0.0, "theta": 0.0})
    near = box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))])  # box at map x = 2.0
    step = w.on_frame(near, 0.1)
    assert step.pause and step.event["distance_m"] == pytest.approx(0.7, abs=0.01)
    assert not w.on_frame(near, 0.15).pause  # not re-sent faster than pause_repeat_s
    w.on_motor({"state": "paused"})
    assert not w.on_frame(near, 0.5).pause  # stopped: nothing to pause
    assert w.on_frame(near, 3.45).event["state"] == "blocked"
    step = w.on_frame(near, 3.55)
    assert step.event["state"] == "static" and step.patch is not None
    poly = np.array(step.patch["polygon"])
    # the box's front face at map x = 2.0, y -0.2..0.2, extended 0.3 m back along the view,
    # grown by the 5 cm margin
    assert poly[:, 0].min() == pytest.approx(1.95, abs=0.01)
    assert poly[:, 0].max() == pytest.approx(2.35, abs=0.02)
    assert poly[:, 1].min() == pytest.approx(-0.25, abs=0.01)
    assert poly[:, 1].max() == pytest.approx(0.25, abs=0.01)
    assert w.on_frame(near, 3.6).patch is None  # one patch per static obstacle
    w.on_path({"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [3, 0], [3, 3]]})
    assert w.on_frame(near, 3.65).event["state"] == "static"  # the same path again: no reset
    w.on_path({"status": "OK", "goal_id": "g", "map_version": 1, "waypoints": [[1.3, 0], [1.3, 2]]})
    assert w.on_frame(near, 3.7).event["state"] == "clear"  # the new path avoids it
    # the same goal's path on the map before the patch, arriving late: ignored
    w.on_path({"status": "OK", "goal_id": "g", "map_version": 0, "waypoints": [[0, 0], [3, 0]]})
    assert w.on_frame(near, 3.75).event["state"] == "clear" and w.stale_paths == 1


def test_without_a_path_the_watch_looks_straight_ahead():
    w = ObstacleWatch(WatchParams(no_path_lookahead_m=1.0))
    w.on_motor({"state": "moving"})
    assert not w.on_frame(box_frame([BOX]), 0.0).event["blocked"]  # 2 m: beyond 1 m
    step = w.on_frame(box_frame([((0.75, -0.1, 0), (1.0, 0.1, 0.3))]), 0.1)
    assert step.event["blocked"] and step.pause


def test_stale_depth_pauses_a_moving_robot_and_reports_stale():
    w = ObstacleWatch(WatchParams(stale_after_s=0.5), start_s=0.0)
    w.on_frame(box_frame([]), 0.0)
    assert w.check_stale(0.4, 1) is None
    w.on_odom({"x": 0, "y": 0, "theta": 0, "moving": True})
    step = w.check_stale(0.6, 1)
    assert step is not None and step.pause
    assert step.event["state"] == "stale" and step.event["blocked"]
    w.on_odom({"x": 0, "y": 0, "theta": 0, "moving": False})
    step = w.check_stale(1.0, 1)
    assert step is not None and not step.pause  # still reported, nothing to stop
    assert w.on_frame(box_frame([]), 1.1).event["state"] == "clear"


# ------------------------------------------------------------------ cluster + map frame


def test_robot_to_map_matches_hand_computed_values():
    pose = (2.0, 1.0, math.pi / 2)  # facing map +y
    got = robot_to_map(np.array([[1.0, 0.0], [1.0, 0.5], [0.0, -1.0]]), pose)
    np.testing.assert_allclose(got, [[2.0, 2.0], [1.5, 2.0], [3.0, 1.0]], atol=1e-12)
    pose = (-1.0, 0.5, math.radians(30))
    got = robot_to_map(np.array([[2.0, 0.0]]), pose)
    np.testing.assert_allclose(
        got, [[-1.0 + 2 * math.cos(math.radians(30)), 0.5 + 1.0]], atol=1e-12
    )


def test_our_pipeline_equals_the_thesis_transform_for_a_level_camera():
    """Eq. 4.8–4.9 applied to the camera cloud (x right, y down, z forward) must give the same
    map points as rays → robot frame → robot_to_map."""
    frame = box_frame([BOX], height_m=0.25, forward_m=0.0, pitch_rad=0.0)
    pts = band_points(frame)
    pose = (3.0, -2.0, math.radians(125))
    ours = robot_to_map(pts[:, :2], pose)
    cam = np.stack([-pts[:, 1], 0.25 - pts[:, 2], pts[:, 0]], axis=1)  # back to optical frame
    tf = thesis_obstacle_transform(*pose)
    theirs = cam @ tf[:3, :3].T + tf[:3, 3]
    np.testing.assert_allclose(theirs[:, :2], ours, atol=1e-5)
    np.testing.assert_allclose(theirs[:, 2], pts[:, 2] - 0.25, atol=1e-5)  # up from the camera


def test_cluster_keeps_the_whole_blocking_obstacle_and_nothing_else():
    rng = np.random.default_rng(2)
    box = np.stack([np.full(200, 1.5), rng.uniform(-0.1, 0.6, 200)], axis=1)  # sticks out left
    other = np.stack([np.full(200, 1.5), rng.uniform(1.2, 1.6, 200)], axis=1)  # 0.6 m apart
    xy = np.vstack([box, other])
    blocking = np.abs(xy[:, 1]) <= 0.23
    idx = obstacle_cluster(xy, blocking, tolerance_m=0.05)
    assert set(idx.tolist()) == set(range(200))


def test_patch_polygon_covers_a_flat_face_with_an_area():
    face = np.stack([np.full(50, 2.0), np.linspace(-0.2, 0.2, 50)], axis=1)
    poly = np.array(patch_polygon(face, margin_m=0.05))
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    assert area == pytest.approx(0.1 * 0.5, rel=1e-6)
    with pytest.raises(ValueError):
        patch_polygon(np.zeros((0, 2)))


def test_pose_tracker_moves_the_last_pose_by_the_odometry_since():
    t = PoseTracker()
    t.on_odom(5.0, 5.0, 1.0)
    t.on_pose(1.0, 2.0, 0.0)
    assert t.current() == pytest.approx((1.0, 2.0, 0.0))
    odo = compose((5.0, 5.0, 1.0), (0.5, 0.0, 0.2))  # 0.5 m forward, then 0.2 rad left
    t.on_odom(*odo)
    assert t.current() == pytest.approx((1.5, 2.0, 0.2))


def test_pose_tracker_takes_a_restarted_odometry_as_a_new_frame_not_as_motion():
    t = PoseTracker()
    t.on_odom(5.0, 5.0, 1.0, seq=400)
    t.on_pose(1.0, 2.0, 0.0)
    t.on_odom(*compose((5.0, 5.0, 1.0), (0.1, 0.0, 0.0)), seq=401)
    t.on_odom(0.0, 0.0, 0.0, seq=0)  # the motor gateway restarted: odometry from zero
    assert t.current() == pytest.approx((1.1, 2.0, 0.0)) and t.resets == 1
    t.on_odom(0.2, 0.0, 0.0, seq=1)  # motion in the new frame still counts
    assert t.current() == pytest.approx((1.3, 2.0, 0.0))
    t.on_odom(0.21, 0.0, 0.0, seq=2)
    assert t.resets == 1


@pytest.mark.parametrize("seed", range(6))
def test_compiled_corridor_check_agrees_with_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    wp = np.cumsum(rng.uniform(-1.5, 1.5, (5, 2)), axis=0)
    pose = (
        float(wp[0, 0] + rng.normal(0, 0.1)),
        float(wp[0, 1] + rng.normal(0, 0.1)),
        float(rng.uniform(-math.pi, math.pi)),
    )
    c = cor.along_path(wp, pose, 0, 4.0, HW)
    xy = rng.uniform(-3, 3, (5000, 2)).astype(np.float32)
    xy = np.vstack([xy, blob(1.0, 0.0, n=60, r=0.05, seed=seed).astype(np.float32)])
    fast = cor.check(c, xy, 20, 0.3)
    ref = cor.check_numpy(c, xy, 20, 0.3)
    assert fast.points == ref.points and (fast.mask == ref.mask).all()
    assert fast.blocked == ref.blocked and fast.segment == ref.segment
    assert fast.distance_m == pytest.approx(ref.distance_m, abs=1e-5)


def test_rendered_noisy_kinect_frames_see_a_box_on_the_path_and_not_the_one_beside_it():
    from services.sim.kinect import VirtualKinect
    from services.sim.world import build_world

    world = build_world(
        {
            "floor": {"outline": [[-1, -3], [8, -3], [8, 3], [-1, 3]]},
            "furniture": [
                {"type": "box", "center": [2.5, 0.8], "size": [0.3, 0.3, 0.4]},  # beside the path
                {"type": "box", "center": [3.15, 0.0], "size": [0.3, 0.4, 0.5]},  # on it
            ],
        }
    )
    kinect = VirtualKinect(world, seed=3)
    w = ObstacleWatch(WatchParams())
    w.on_path({"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [6, 0]]})
    w.on_pose({"x": 1.0, "y": 0.0, "theta": 0.0})
    for i in range(3):
        step = w.on_frame(kinect.render(1.0, 0.0, 0.0, t=0.1 * i), 0.1 * i)
        assert step.hit is not None and step.hit.blocked and step.hit.segment == 0
        assert step.hit.distance_m == pytest.approx(2.0, abs=0.05)  # front face at x = 3.0
    assert step.event["blocked"] and step.event["segment"] == 0  # persisted over 3 frames
    # turned towards the box beside the path: it is in view but not in the corridor
    w2 = ObstacleWatch(WatchParams())
    w2.on_path({"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [2.6, 0]]})
    w2.on_pose({"x": 1.0, "y": 0.0, "theta": 0.3})
    for i in range(3):
        step = w2.on_frame(kinect.render(1.0, 0.0, 0.3, t=0.1 * i), 0.1 * i)
        assert step.points is not None and len(step.points) > 1000  # the box is seen
        assert not step.event["blocked"]


def test_no_corridor_pause_while_turning_in_place():
    """A turn in place sweeps only the footprint: a wall ahead must not pause it."""
    from evaluation.synthetic.depth_scene import box_frame
    from services.obstacle_watch.watch import ObstacleWatch, WatchParams

    w = ObstacleWatch(WatchParams(), "r1", 0.0)
    frame = box_frame([((0.6, -0.5, 0.0), (0.9, 0.5, 0.5))])  # 0.6 m ahead: inside the stop zone
    w.on_motor({"state": "moving"})
    w.on_command({"kind": "left", "magnitude": 90})
    assert w.on_frame(frame, 1.0).pause is False
    w.on_command({"kind": "forward", "magnitude": 100})
    assert w.on_frame(frame, 2.0).pause is True
