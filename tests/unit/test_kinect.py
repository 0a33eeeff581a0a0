"""Virtual Kinect: geometry, noise model, range limits, actors, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.sim.kinect import Intrinsics, Mount, NoiseModel, VirtualKinect
from services.sim.world import build_world, load_world

QUIET = NoiseModel(enabled=False)


def wall_world(
    d: float, height: float = 3.0, extra: list | None = None, actors: list | None = None
):
    """A floor with one wall whose front face is at x = d, facing a camera at the origin."""
    return build_world(
        {
            "floor": {"outline": [[-1, -10], [20, -10], [20, 10], [-1, 10]]},
            "walls": [
                {"points": [[d + 0.05, -10], [d + 0.05, 10]], "thickness": 0.1, "height": height}
            ],
            "furniture": extra or [],
            "actors": actors or [],
        }
    )


def test_intrinsics_of_both_modes():
    k640, k320 = Intrinsics.kinect(640), Intrinsics.kinect(320)
    assert (k640.width, k640.height, k640.fx, k640.fy) == (640, 480, 525.0, 525.0)
    assert (k320.width, k320.height, k320.fx, k320.fy) == (320, 240, 262.5, 262.5)
    assert k640.fov_deg() == pytest.approx(k320.fov_deg(), abs=0.2)


def test_noise_model_magnitudes_follow_the_kinect():
    nm = NoiseModel()
    assert 1e-3 <= nm.sigma_m(1.0) <= 5e-3  # a few mm at 1 m
    assert 0.03 <= nm.sigma_m(5.0) <= 0.05  # about 4 cm at 5 m
    assert 2e-3 <= nm.step_m(1.0) <= 4e-3  # 1/8-pixel disparity steps
    assert nm.step_m(4.0) == pytest.approx(16 * nm.step_m(1.0))


@pytest.mark.parametrize("d", [1.0, 2.5, 4.5])
def test_flat_wall_renders_at_its_distance_within_the_noise_model(d):
    k = VirtualKinect(wall_world(d), seed=1)
    depth = k.render(0.0, 0.0, 0.0)["depth_mm"]
    patch = depth[60:200, 100:540].astype(float) / 1000.0  # above the horizon: the wall only
    assert (patch > 0).mean() > 0.95
    z = patch[patch > 0]
    nm = k.noise
    step = float(nm.step_m(d))
    sigma = math.hypot(float(nm.sigma_m(d)), step / math.sqrt(12))
    assert abs(z.mean() - d) < step / 2 + 0.001
    assert 0.5 * sigma < z.std() < 2.0 * sigma
    # quantised: values fall on few levels, about a disparity step apart
    levels = np.unique(np.round(z, 4))
    assert len(levels) < 40
    assert np.diff(levels).min() > 0.5 * float(nm.step_m(z.min()))


def test_noise_grows_with_distance():
    near = VirtualKinect(wall_world(1.0), seed=2).render(0, 0, 0)["depth_mm"][60:200, 100:540]
    far = VirtualKinect(wall_world(4.5), seed=2).render(0, 0, 0)["depth_mm"][60:200, 100:540]
    assert far[far > 0].std() > 8 * near[near > 0].std()


@pytest.mark.parametrize(("d", "returns"), [(0.45, False), (0.6, True), (5.3, True), (5.7, False)])
def test_range_cut_offs(d, returns):
    depth = VirtualKinect(wall_world(d), noise=QUIET).render(0, 0, 0)["depth_mm"]
    wall = depth[60:200, 100:540]
    assert (wall > 0).all() if returns else (wall == 0).all()
    assert depth.max() <= 5500
    assert not (depth > 0).any() or depth[depth > 0].min() >= 500


def test_horizontal_fov_edges():
    k = Intrinsics.kinect(640)
    half = math.atan((k.width / 2) / k.fx)
    posts = []
    for name, bearing in [
        ("in_l", half - 0.02),
        ("in_r", -(half - 0.02)),
        ("out_l", half + 0.02),
        ("out_r", -(half + 0.02)),
    ]:
        posts.append(
            {
                "type": "cylinder",
                "name": name,
                "radius": 0.03,
                "height": 2.0,
                "center": [3.0 * math.cos(bearing), 3.0 * math.sin(bearing)],
            }
        )
    w = build_world(
        {"floor": {"outline": [[-1, -5], [5, -5], [5, 5], [-1, 5]]}, "furniture": posts}
    )
    depth = VirtualKinect(w, noise=QUIET).render(0, 0, 0)["depth_mm"]
    upper = depth[:200]  # above the horizon only the posts can be hit
    hit_cols = np.flatnonzero((upper > 0).any(axis=0))
    assert hit_cols.size > 0
    # each inside post shows near its image edge where the intrinsics put it (a 3 cm post at
    # 3 m is +-5 px wide); the outside ones, whose silhouettes are wholly outside, nowhere
    expect_l = k.cx - k.fx * math.tan(half - 0.02)
    expect_r = k.cx + k.fx * math.tan(half - 0.02)
    left_cols = hit_cols[hit_cols < k.width / 2]
    right_cols = hit_cols[hit_cols > k.width / 2]
    assert np.abs(left_cols - expect_l).max() <= 7
    assert np.abs(right_cols - expect_r).max() <= 7
    # depth is z along the optical axis, not the range
    assert np.abs(upper[upper > 0] / 1000.0 - 3.0 * math.cos(half - 0.02)).max() < 0.035


def test_vertical_geometry_top_edge_of_a_low_wall():
    d, top = 3.0, 1.0
    k = VirtualKinect(wall_world(d, height=top), noise=QUIET)
    depth = k.render(0, 0, 0)["depth_mm"]
    col = depth[:, 320]
    i = k.intrinsics
    v_edge = i.cy - i.fy * (top - k.mount.height_m) / d  # top edge of the wall's front face
    assert (col[: int(v_edge) - 1] == 0).all()  # sky above the wall
    assert (col[int(v_edge) + 2 : 230] == d * 1000).all()


def test_grazing_floor_and_depth_edges_drop_pixels():
    post = [
        {"type": "cylinder", "name": "post", "center": [2.0, 0.0], "radius": 0.15, "height": 3.0}
    ]
    w = wall_world(4.0, extra=post)
    clean = VirtualKinect(w, noise=QUIET).render(0, 0, 0)["depth_mm"]
    noisy = VirtualKinect(w, seed=3).render(0, 0, 0)["depth_mm"]
    # floor 2.4..3.7 m ahead is seen at 84-86 deg incidence: gone; the near floor stays
    assert (clean[275:295, :200] > 0).mean() > 0.95
    assert (noisy[275:295, :200] > 0).mean() < 0.05
    assert (noisy[420:480] > 0).mean() > 0.8
    # the wall pixels right beside the post's silhouette (far side of the edge) go missing
    row = slice(60, 200)
    is_post = (clean[row] > 0) & (clean[row] < 3000)
    cols = np.flatnonzero(is_post.any(axis=0))
    c0, c1 = cols.min(), cols.max()
    beside = np.concatenate([noisy[row, c0 - 1], noisy[row, c1 + 1]])
    assert (beside == 0).mean() > 0.5
    assert (noisy[row, 40:200] == 0).mean() < 0.05


def test_seeded_noise_is_reproducible():
    w = wall_world(3.0)
    a = VirtualKinect(w, seed=7)
    b = VirtualKinect(w, seed=7)
    c = VirtualKinect(w, seed=8)
    fa1, fa2 = a.render(0, 0, 0)["depth_mm"], a.render(0, 0, 0)["depth_mm"]
    assert np.array_equal(fa1, b.render(0, 0, 0)["depth_mm"])
    assert np.array_equal(fa2, b.render(0, 0, 0)["depth_mm"])
    assert not np.array_equal(fa1, fa2)  # fresh noise every frame
    assert not np.array_equal(fa1, c.render(0, 0, 0)["depth_mm"])


def test_depth_frame_fields_and_320_mode():
    k = VirtualKinect(wall_world(2.0), Intrinsics.kinect(320), Mount(0.25, 0.1, 0.0), seed=0)
    f = k.render(0.0, 0.0, 0.0, t=1.5)
    assert f["stamp_ns"] == 1_500_000_000 and f["seq"] == 0
    assert k.render(0.0, 0.0, 0.0)["seq"] == 1
    assert (f["width"], f["height"], f["fx"], f["fy"]) == (320, 240, 262.5, 262.5)
    assert f["depth_mm"].dtype == np.uint16 and f["depth_mm"].shape == (240, 320)
    assert (f["min_range_m"], f["max_range_m"]) == (0.5, 5.5)
    assert f["mount"] == {"height_m": 0.25, "forward_m": 0.1, "pitch_rad": 0.0}
    wall = f["depth_mm"][30:100, 50:270]
    # the camera is 0.1 m ahead of the rotation centre
    assert abs(np.median(wall[wall > 0]) - 1900) < 10


def test_pose_moves_the_view():
    w = wall_world(4.0)
    k = VirtualKinect(w, noise=QUIET)
    ahead = k.render(1.5, 0.0, 0.0)["depth_mm"][120, 320]
    assert ahead == 2500
    side = k.render(4.0 - 2.0 / math.sqrt(2), 2.0 / math.sqrt(2), -math.pi / 4)
    # looking 45 deg right towards the wall from 2 m away along the view: z at centre = 2 m
    # (column 320 is half a pixel off the axis of an oblique wall: ~2 mm deeper)
    assert abs(int(side["depth_mm"][120, 320]) - 2000) <= 3


def test_actors_appear_at_their_scripted_time_and_place():
    w = load_world("default_mission")
    k = VirtualKinect(w, noise=QUIET)
    walker = next(a for a in w.actors if a.name == "walker")
    x, _y, _ = walker.position_at(8.0)
    f = k.render(3.0, 0.8, 0.0, t=8.0)["depth_mm"]
    assert abs(f[200, 320] / 1000.0 - (x - 3.0 - walker.radius)) < 0.02
    assert f[200, 320] != k.render(3.0, 0.8, 0.0, t=2.0)["depth_mm"][200, 320]
    # the box appears at t = 20 s, 2.3 m ahead of a robot at (6.0, 0.5)
    before = k.render(6.0, 0.5, 0.0, t=19.5)["depth_mm"][235, 320]
    after = k.render(6.0, 0.5, 0.0, t=25.0)["depth_mm"][235, 320]
    assert before == 0 or before > 3000
    assert abs(int(after) - 2300) <= 2


def test_actor_rendering_matches_the_same_shape_as_static_geometry():
    box = {"center": [3.0, 0.4], "size": [0.6, 0.4, 0.5], "yaw_deg": 30}
    person = {"type": "person", "name": "p", "path": [[2.5, -0.8], [2.5, 5.0]], "speed": 1.0}
    w_actor = wall_world(5.0, actors=[{"type": "box", "appear_time": 0.0, **box}, person])
    w_static = wall_world(
        5.0,
        extra=[
            {"type": "box", **box},
            {"type": "cylinder", "center": [2.5, -0.8 + 0.5], "radius": 0.22, "height": 1.7},
        ],
    )
    a = VirtualKinect(w_actor, noise=QUIET).render(0.0, 0.0, 0.1, t=0.5)["depth_mm"]
    b = VirtualKinect(w_static, noise=QUIET).render(0.0, 0.0, 0.1, t=0.5)["depth_mm"]
    differ = np.abs(a.astype(int) - b.astype(int)) > 1
    assert differ.mean() < 0.002


def test_adaptive_casting_equals_one_ray_per_pixel():
    w = load_world("default_mission")
    fast = VirtualKinect(w, Intrinsics.kinect(320), noise=QUIET)
    exact = VirtualKinect(w, Intrinsics.kinect(320), noise=QUIET, adaptive=False)
    for x, y, th, t in [
        (3.0, 0.8, 0.0, 8.0),
        (6.0, 0.5, 0.0, 25.0),
        (2.0, 3.0, 1.0, 0.0),
        (9.5, 2.5, -2.0, 12.0),
        (10.0, 0.8, 1.57, 14.0),
    ]:
        a = fast.render(x, y, th, t=t)["depth_mm"].astype(int)
        b = exact.render(x, y, th, t=t)["depth_mm"].astype(int)
        assert (np.abs(a - b) > 1).mean() < 1e-3, (x, y, th, t)


def test_actor_meshes_follow_time():
    w = load_world("default_mission")
    assert len(w.actor_meshes(0.0)) == 1  # the walker waits; the box is not there yet
    meshes = w.actor_meshes(8.0 + 17.0)
    assert len(meshes) == 2
    walker = next(a for a in w.actors if a.name == "walker")
    centre = np.asarray(meshes[0].get_axis_aligned_bounding_box().get_center())
    assert centre[:2] == pytest.approx(walker.position_at(25.0)[:2], abs=1e-6)


def test_projector_shadow_left_of_a_foreground_object():
    post = [
        {"type": "cylinder", "name": "post", "center": [2.0, 0.0], "radius": 0.15, "height": 3.0}
    ]
    w = wall_world(4.0, extra=post)
    clean = VirtualKinect(w, noise=QUIET).render(0, 0, 0)["depth_mm"]
    k = VirtualKinect(w, seed=4)
    noisy = k.render(0, 0, 0)["depth_mm"]
    row = slice(60, 200)
    cols = np.flatnonzero(((clean[row] > 0) & (clean[row] < 3000)).any(axis=0))
    c0, c1 = cols.min(), cols.max()
    # shadow width fx * b * (1/z_post - 1/z_wall), z_post = 1.85 at the silhouette's edge
    width = k.intrinsics.fx * k.noise.baseline_m * (1 / 1.9 - 1 / 4.0)
    assert 8 < width < 12
    left = noisy[row, c0 - int(width) + 1 : c0]
    right = noisy[row, c1 + 2 : c1 + int(width)]
    assert (left == 0).mean() > 0.95
    assert (right == 0).mean() < 0.05
    far_left = noisy[row, c0 - int(width) - 8 : c0 - int(width) - 2]
    assert (far_left == 0).mean() < 0.05
