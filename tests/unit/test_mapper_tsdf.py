"""TSDF integration on synthetic depth: a box of known size on a floor, seen from known poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import codec
from common.camera import camera_pose
from common.o3d import o3d
from common.recording import KeyWriter
from common.scanlog import LogFormatError
from services.mapper.tsdf import TsdfConfig, TsdfMap
from services.mapper.tsdf_run import pose_track

W, H, F = 160, 120, 131.25  # a Kinect's 57 x 43 degrees at 160 x 120
BOX = (1.8, -0.3, 2.4, 0.3, 0.5)  # x0, y0, x1, y1, top (m): 0.6 x 0.6 x 0.5 m on the floor


def scene() -> o3d.t.geometry.RaycastingScene:
    sc = o3d.t.geometry.RaycastingScene()
    x0, y0, x1, y1, top = BOX
    box = o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, top).translate((x0, y0, 0.0))
    floor = o3d.geometry.TriangleMesh.create_box(8.0, 8.0, 0.01).translate((-4.0, -4.0, -0.01))
    for m in (box, floor):
        sc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    return sc


def frame(sc: o3d.t.geometry.RaycastingScene, pose: tuple[float, float, float], rng=None) -> dict:
    """A level camera 0.25 m up at the robot's centre; rays built here from the pixel grid in
    the robot frame (forward, left, up), independently of the code under test."""
    cx, cy = (W - 1) / 2, (H - 1) / 2
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    fwd, left, up = np.ones(u.shape), -(u - cx) / F, -(v - cy) / F
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = np.stack([c * fwd - s * left, s * fwd + c * left, up], -1).reshape(-1, 3)
    o = np.tile([pose[0], pose[1], 0.25], (len(d), 1))
    rays = o3d.core.Tensor(np.hstack([o, d]).astype(np.float32))
    z = sc.cast_rays(rays)["t_hit"].numpy().reshape(H, W)  # |d . forward| = 1: t is depth
    if rng is not None:
        z = z + rng.normal(0.0, 0.003, z.shape)
    mm = np.where(np.isfinite(z) & (z < 5.5), np.round(z * 1000), 0).astype(np.uint16)
    return {
        "stamp_ns": 0,
        "seq": 0,
        "frame_id": "camera",
        "width": W,
        "height": H,
        "fx": F,
        "fy": F,
        "cx": cx,
        "cy": cy,
        "depth_mm": mm,
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.25, "forward_m": 0.0, "pitch_rad": 0.0},
    }


def box_distance(p: np.ndarray) -> np.ndarray:
    """Distance (m) of points to the box's surface (the faces a robot sees: sides and top)."""
    x0, y0, x1, y1, top = BOX
    lo, hi = np.array([x0, y0, 0.0]), np.array([x1, y1, top])
    outside = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    inside = np.min(np.minimum(p - lo, hi - p), axis=1)
    return np.where(outside > 0, outside, np.maximum(0.0, inside))


POSES = [(0.0, 0.0, 0.0), (0.4, -0.6, math.radians(20)), (0.4, 0.6, math.radians(-20))]


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    o3d.utility.random.seed(0)
    rng = np.random.default_rng(0)
    sc = scene()
    t = TsdfMap(TsdfConfig(weight_threshold=1.0))
    for p in POSES:
        for _ in range(2):  # the same pose twice: one keyframe
            t.add(frame(sc, p, rng), p)
    assert t.stats.frames == 6 and t.stats.keyframes == 3
    return t.points()


def test_the_box_and_the_floor_are_where_they_are(cloud):
    voxel = TsdfConfig().voxel_m
    on_floor = np.abs(cloud[:, 2]) <= 2 * voxel
    near_box = box_distance(cloud) <= 2 * voxel
    assert np.mean(on_floor | near_box) > 0.99  # nothing floats elsewhere
    above = cloud[cloud[:, 2] > 2 * voxel]
    assert len(above) > 300
    assert np.percentile(box_distance(above), 95) <= voxel
    # the box's size: its front face spans y0..y1 and reaches its top
    x0, y0, _, y1, top = BOX
    front = above[np.abs(above[:, 0] - x0) <= voxel]
    assert abs(front[:, 1].min() - y0) <= 2 * voxel and abs(front[:, 1].max() - y1) <= 2 * voxel
    assert abs(above[:, 2].max() - top) <= 2 * voxel
    # the floor is flat at z = 0 and covers the ground between the cameras and the box
    floor = cloud[on_floor & ~near_box]
    assert abs(float(np.median(floor[:, 2]))) <= voxel / 2
    assert floor[:, 0].max() > x0 + 0.3  # beside the box too
    cells = {(int(c[0]), int(c[1])) for c in np.floor(floor[:, :2] / 0.1)}
    ahead = [(i, j) for i in range(10, 17) for j in range(-5, 5)]  # x 1.0-1.7, y -0.5-0.5 m
    assert sum(c in cells for c in ahead) >= 0.9 * len(ahead)


def test_nothing_is_made_inside_the_box_or_behind_the_range(cloud):
    x0, _, x1, y1, top = BOX
    inner = (
        (cloud[:, 0] > x0 + 0.1)
        & (cloud[:, 0] < x1 - 0.1)
        & (np.abs(cloud[:, 1]) < y1 - 0.1)
        & (cloud[:, 2] > 0.1)
        & (cloud[:, 2] < top - 0.1)
    )
    assert not inner.any()
    reach = np.hypot(cloud[:, 0] - 0.4, cloud[:, 1])  # farthest camera from the origin: 0.72 m
    assert reach.max() <= TsdfConfig().max_depth_m + 0.4 + 0.1


def test_the_volume_grows_past_its_initial_capacity():
    sc = scene()
    small, large = (TsdfMap(TsdfConfig(block_count=n, weight_threshold=1.0)) for n in (10, 4000))
    for t in (small, large):
        for p in POSES:
            t.add(frame(sc, p), p)
    assert small.blocks() == large.blocks() > 100
    a, b = small.points(), large.points()  # the same surface, in the hash map's order
    np.testing.assert_array_equal(a[np.lexsort(a.T)], b[np.lexsort(b.T)])


def test_keyframes_every_distance_or_turn():
    t = TsdfMap(TsdfConfig(keyframe_dist_m=0.2, keyframe_rot_rad=math.radians(10)))
    assert t.is_keyframe((0.0, 0.0, 0.0))
    t._last = (0.0, 0.0, 0.0)
    assert not t.is_keyframe((0.19, 0.0, math.radians(9)))
    assert t.is_keyframe((0.21, 0.0, 0.0))
    assert t.is_keyframe((0.0, 0.0, math.radians(-11)))
    t._last = (0.0, 0.0, math.pi - 0.05)
    assert not t.is_keyframe((0.0, 0.0, -math.pi + 0.05))  # across the wrap: 5.7 degrees


@pytest.mark.parametrize("pitch", [0.0, 0.3, -0.2])
def test_the_camera_looks_ahead_of_the_robot_and_down_by_its_pitch(pitch):
    for x, y, th in [(0.0, 0.0, 0.0), (1.5, -2.0, 2.5), (-3.0, 0.4, -1.0)]:
        tf = camera_pose(x, y, th, 0.31, 0.12, pitch)
        np.testing.assert_allclose(tf[:3, :3] @ tf[:3, :3].T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(
            tf[:3, 3], [x + 0.12 * math.cos(th), y + 0.12 * math.sin(th), 0.31]
        )
        ahead = np.array([math.cos(th), math.sin(th), 0.0])
        np.testing.assert_allclose(tf[:3, 2], math.cos(pitch) * ahead + [0, 0, -math.sin(pitch)])
        right = np.array([math.sin(th), -math.cos(th), 0.0])
        np.testing.assert_allclose(tf[:3, 0], right, atol=1e-12)  # image x: the robot's right


def test_a_frame_with_no_depth_in_range_is_skipped_and_the_next_one_still_integrated():
    """Facing a wall nearer than the camera's 0.5 m, a keyframe has no depth at all: it is
    counted and skipped (Open3D would refuse it and end the run), and the next frame at the
    same pose is a keyframe still."""
    t = TsdfMap()
    blind = frame(scene(), (0.0, 0.0, 0.0))
    blind["depth_mm"] = np.zeros_like(blind["depth_mm"])
    assert not t.add(blind, (0.0, 0.0, 0.0))
    assert t.stats.empty == 1 and t.stats.keyframes == 0
    assert t.add(frame(scene(), (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0))
    assert t.stats.keyframes == 1
    for p in POSES[1:]:
        t.add(frame(scene(), p), p)
    assert t.stats.keyframes == 3 and len(t.points()) > 0


def test_a_frame_of_the_wrong_shape_is_refused():
    f = frame(scene(), (0.0, 0.0, 0.0))
    f["depth_mm"] = f["depth_mm"][:, :-1]
    with pytest.raises(ValueError, match="uint16"):
        TsdfMap().add(f, (0.0, 0.0, 0.0))


def _pose(stamp_ns: int, x: float, converged: bool) -> dict:
    return {
        "stamp_ns": stamp_ns,
        "x": x,
        "y": 0.0,
        "theta": 0.0,
        "cov": [0.0] * 9,
        "converged": converged,
        "confidence": 0.9 if converged else 0.1,
        "particles": 500,
        "mode": "tracking" if converged else "global",
    }


def test_localiser_poses_count_only_once_converged(tmp_path):
    path = tmp_path / "poses.mcap"
    with open(path, "wb") as f:
        w = KeyWriter(f)
        for k, conv in enumerate([False, False, True, True]):
            w.add("kinbot/r1/pose", codec.encode(_pose(k * 10**8, float(k), conv)), k * 10**8)
        w.finish()
    track = pose_track(path, "pose", "r1")
    assert len(track) == 2
    assert track.at(0, 10**7) is None  # the unconverged estimate is not used
    assert track.at(25 * 10**7, 10**8) == pytest.approx((2.5, 0.0, 0.0))
    with pytest.raises(LogFormatError, match="kinbot/sim/r1/truth"):
        pose_track(path, "truth", "r1")
