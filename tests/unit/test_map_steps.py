"""Each pipeline step on small synthetic clouds with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.o3d import o3d
from evaluation.synthetic.site_map import Box, Room, sample_raw_scan
from services.map_store.floor import (
    FloorNotFound,
    Plane,
    choose_floor,
    find_planes,
    floor_transform,
)
from services.map_store.pipeline import (
    BuildConfig,
    FineGrid,
    apply_transform,
    band_mask,
    floor_mask,
    largest_region,
    radius_outliers,
    remove_overlap,
    sparse_voxel_floor,
    upsample_floor,
    voxel_filter,
)


def test_voxel_filter_keeps_one_centroid_per_voxel():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 0.3, (5000, 3))
    out, counts = voxel_filter(pts, 0.035)
    # the same as Open3D's voxel grid (voxels start half a voxel below the minimum corner)
    ref = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(0.035).points
    )
    assert len(out) == len(ref) and counts.sum() == len(pts)
    assert np.allclose(np.sort(out, axis=0), np.sort(ref, axis=0))
    # counts: how many raw points each centroid stands for
    one = np.vstack([np.full((7, 3), 0.01), [[0.2, 0.2, 0.2]]])
    _, n = voxel_filter(one, 0.035)
    assert sorted(n.tolist()) == [1, 7]


def test_radius_outliers_removes_points_with_fewer_than_min_neighbours():
    # a point with exactly 9 neighbours within the radius stays, one with 8 goes
    ring9 = np.array([[0.05 * math.cos(a), 0.05 * math.sin(a), 0] for a in np.arange(9) * 0.698])
    ring8 = ring9[:8] + np.array([5.0, 0, 0])
    pts = np.vstack([[0, 0, 0], ring9, [[5.0, 0, 0]], ring8])
    out = radius_outliers(pts, 9, 0.07)
    assert any(np.allclose(p, [0, 0, 0]) for p in out)
    assert not any(np.allclose(p, [5.0, 0, 0]) for p in out)


def test_floor_transform_puts_plane_at_z0_and_keeps_heading():
    rng = np.random.default_rng(1)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = rng.uniform(-2, 2)
        t = floor_transform(Plane(n, d, 0))
        # points on the plane
        u = np.cross(n, [0.3, 0.5, 0.8])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        on = -d * n + rng.uniform(-3, 3, (50, 1)) * u + rng.uniform(-3, 3, (50, 1)) * v
        assert np.allclose(apply_transform(on, t)[:, 2], 0, atol=1e-9)
        assert np.allclose(t[:3, :3] @ n, [0, 0, 1], atol=1e-9)
        assert np.isclose(np.linalg.det(t[:3, :3]), 1.0)
        # a point above the plane lands above
        assert apply_transform((-d * n + 0.7 * n)[None], t)[0, 2] == pytest.approx(0.7)
    # a level floor is only shifted, not turned
    t = floor_transform(Plane(np.array([0, 0, 1.0]), 0.3, 0))
    assert np.allclose(t[:3, :3], np.eye(3)) and t[2, 3] == pytest.approx(0.3)


def _planes_and_points(room: Room, seed: int = 0, n: int = 60_000):
    rng = np.random.default_rng(seed)
    pts = sample_raw_scan(room, n, rng, noise_m=0.005, outlier_fraction=0.0, uneven=False)
    return pts, find_planes(pts, 0.1, 6, 0.02, 500, seed)


def _choose(pts, planes, up, **kw):
    args = dict(
        up_source="given",
        max_tilt_deg=25.0,
        below_tol_m=0.1,
        max_below_fraction=0.05,
        ambiguity_ratio=1.5,
    )
    args.update(kw)
    return choose_floor(pts, planes, up, **args)


def test_floor_choice_trap_largest_plane_is_a_wall():
    # a narrow corridor: each long wall (8 x 3 m) is larger than the floor (8 x 1.2 m)
    room = Room(width_m=8.0, depth_m=1.2, wall_height_m=3.0)
    pts, planes = _planes_and_points(room)
    biggest = max(planes, key=lambda p: p.inliers)
    assert abs(biggest.normal[2]) < 0.2  # the trap is real: the largest plane is a wall
    choice = _choose(pts, planes, np.array([0.0, 0.0, 1.0]))
    assert choice.plane.normal[2] > 0.99 and abs(choice.plane.offset) < 0.02
    # inferred up: either the floor or a refusal, never a wall
    try:
        inferred = _choose(pts, planes, None)
    except FloorNotFound as e:
        assert "--up" in str(e)
    else:
        assert inferred.plane.normal[2] > 0.99


def test_floor_choice_rejects_a_table_top_with_mass_below():
    # a 3 x 3 m table top over a small floor patch: the top is the largest horizontal plane,
    # but the legs and the floor are below it
    room = Room(
        width_m=3.2,
        depth_m=3.2,
        wall_height_m=0.3,
        walls=(False,) * 4,
        boxes=[Box(0.1, 0.1, 3.1, 3.1, 0.75, z0=0.72)]
        + [Box(x, y, x + 0.2, y + 0.2, 0.72, top=False) for x in (0.1, 2.9) for y in (0.1, 2.9)],
    )
    pts, planes = _planes_and_points(room)
    horizontal = [p for p in planes if abs(p.normal[2]) > 0.95]
    assert len(horizontal) >= 2
    choice = _choose(pts, planes, np.array([0.0, 0.0, 1.0]))
    assert abs(choice.plane.offset) < 0.02  # z = 0, not the top at 0.72-0.75


def test_floor_choice_refuses_when_no_plane_matches_up():
    room = Room(width_m=4.0, depth_m=4.0)
    pts, planes = _planes_and_points(room)
    up = np.array([math.sin(math.radians(40)), 0.0, math.cos(math.radians(40))])
    with pytest.raises(FloorNotFound, match="25 deg"):
        _choose(pts, planes, up)
    # but a tilt within the 25 deg tolerance still finds the floor
    up = np.array([math.sin(math.radians(15)), 0.0, math.cos(math.radians(15))])
    assert _choose(pts, planes, up).plane.normal[2] > 0.99


def test_inferred_up_points_away_from_the_mass():
    # an open floor with boxes: up is +Z whatever sign RANSAC returned
    room = Room(
        width_m=5.0,
        depth_m=5.0,
        walls=(False,) * 4,
        boxes=[Box(1, 1, 1.5, 1.5, 0.4), Box(3, 3, 3.6, 3.4, 0.3)],
    )
    rng = np.random.default_rng(3)
    pts = sample_raw_scan(room, 50_000, rng, noise_m=0.005, outlier_fraction=0.0)
    for flip in (1.0, -1.0):
        p = pts * [1, 1, flip]
        planes = find_planes(p, 0.1, 4, 0.02, 500, 0)
        choice = _choose(p, planes, None)
        assert choice.up[2] * flip > 0.99 and choice.up_source == "inferred"


def test_split_and_pass_through():
    z = np.array([-0.3, -0.04, 0.0, 0.04, 0.06, 0.2, 0.45, 0.46, 2.0])
    pts = np.stack([np.zeros_like(z), np.zeros_like(z), z], 1)
    on = floor_mask(pts, 0.05)
    assert sorted(pts[on, 2]) == [-0.04, 0.0, 0.04]
    rest = pts[~on]
    assert sorted(rest[band_mask(rest, 0.0, 0.45), 2]) == [0.06, 0.2, 0.45]


def test_sparse_voxel_floor_only_bites_in_dense_scans():
    # dense: surfaces' voxels hold ~8 points, one-point voxels are noise
    assert sparse_voxel_floor(np.array([8, 9, 7, 1, 1, 12]), 0.5) == 3
    # sparse (or resampled to one point per voxel): nothing is dropped
    assert sparse_voxel_floor(np.array([1, 2, 1, 3]), 0.5) == 1
    assert sparse_voxel_floor(np.array([], int), 0.5) == 1


def test_upsample_gives_uniform_thesis_density_without_growing_the_floor():
    cfg = BuildConfig()
    fine = FineGrid((0.0, 0.0), cfg.fine_cell_m, (300, 300))
    # voxel-like lattice, 3.5 cm apart, over [0.5, 2.5]^2, denser in one corner
    g = np.arange(0.5, 2.5, 0.035)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xy = np.vstack([xy, np.random.default_rng(0).uniform(0.5, 1.0, (5000, 2))])
    floor = upsample_floor(fine, xy, cfg.floor_fill_m)
    pts = fine.centres(floor)
    assert pts[:, :2].min() > 0.48 and pts[:, :2].max() < 2.52  # not grown past the edge
    inner = floor[70:230, 70:230]
    assert inner.all()  # the lattice gaps are closed
    # density: points per 0.05 m circle, same in the dense corner and elsewhere
    for c in ([0.75, 0.75], [2.0, 2.0]):
        n = np.count_nonzero(np.linalg.norm(pts[:, :2] - c, axis=1) <= 0.05)
        assert n >= cfg.upsample_points


def test_remove_overlap_clears_floor_within_radius_of_obstacles():
    fine = FineGrid((0.0, 0.0), 0.01, (200, 200))
    floor = np.ones((200, 200), bool)
    obst = np.array([[1.005, 1.005]])
    clear = remove_overlap(fine, floor, obst, 0.27)
    pts = fine.centres(clear)
    d = np.linalg.norm(pts[:, :2] - obst[0], axis=1)
    assert d.min() > 0.27 - 1e-6
    removed = fine.centres(floor & ~clear)
    assert np.linalg.norm(removed[:, :2] - obst[0], axis=1).max() <= 0.27 + 1e-6
    assert remove_overlap(fine, floor, np.zeros((0, 2)), 0.27).all()


def test_largest_region_keeps_only_the_biggest_floor():
    m = np.zeros((50, 50), bool)
    m[5:20, 5:20] = True  # 225
    m[30:40, 30:45] = True  # 150
    m[45, 45] = True
    keep, n = largest_region(m)
    assert n == 3 and keep.sum() == 225 and keep[10, 10] and not keep[35, 35]
    # diagonal contact joins regions (8-connectivity)
    d = np.eye(10, dtype=bool)
    assert largest_region(d)[1] == 1


def test_config_rejects_bad_values_and_unknown_keys():
    with pytest.raises(ValueError, match="voxel_m"):
        BuildConfig(voxel_m=-1)
    with pytest.raises(ValueError, match="unknown parameter"):
        BuildConfig.from_dict({"voxel": 0.03}, "p.yaml")
    with pytest.raises(ValueError, match="finite"):
        BuildConfig.from_dict({"voxel_m": float("nan")})
    assert BuildConfig().fine_cell_m == pytest.approx(0.01)


def test_local_plane_projection_pulls_noisy_wall_points_onto_the_wall():
    from services.map_store.pipeline import project_to_local_planes

    rng = np.random.default_rng(5)
    n = 4000
    wall = np.stack([rng.uniform(0, 2, n), rng.normal(0, 0.01, n), rng.uniform(0, 0.45, n)], 1)
    out = project_to_local_planes(wall, 0.06)
    assert np.std(out[:, 1]) < 0.35 * np.std(wall[:, 1])
    assert np.array_equal(out[:, 2], wall[:, 2])  # heights untouched
    # a lone point with too few neighbours is left alone
    lone = np.array([[5.0, 5.0, 0.2], [5.01, 5.0, 0.2]])
    assert np.array_equal(project_to_local_planes(lone, 0.06), lone)


def test_wall_yaw_finds_the_dominant_wall_direction_or_declines():
    from services.map_store.pipeline import rotation_z, wall_yaw

    room = Room(width_m=5.0, depth_m=3.0, wall_height_m=0.4)
    pts = sample_raw_scan(room, 40_000, np.random.default_rng(6), noise_m=0.004, outlier_fraction=0)
    pts = pts[pts[:, 2] > 0.05]  # the walls only, as the obstacle points are
    for deg in (0.0, 17.0, -30.0, 44.0):
        turned = pts @ rotation_z(np.radians(deg))[:3, :3].T
        yaw = wall_yaw(turned, 0.3)
        assert yaw is not None
        err = (np.degrees(yaw) - deg + 45) % 90 - 45
        assert abs(err) < 1.0, (deg, np.degrees(yaw))
    # a round tank has no dominant direction
    a = np.random.default_rng(7).uniform(0, 2 * np.pi, 20_000)
    z = np.random.default_rng(8).uniform(0, 0.4, 20_000)
    ring = np.stack([2 * np.cos(a), 2 * np.sin(a), z], 1)
    assert wall_yaw(ring, 0.3) is None


def test_small_enclosed_floor_holes_are_filled_but_not_obstacles_or_big_holes():
    from services.map_store.pipeline import fill_floor_holes

    fine = FineGrid((0.0, 0.0), 0.01, (300, 300))
    floor = np.zeros((300, 300), bool)
    floor[20:280, 20:280] = True
    floor[50:80, 50:80] = False  # 0.09 m^2 unseen spot: floor
    floor[150:250, 150:250] = False  # 1 m^2: stays unknown
    floor[100:130, 200:230] = False  # a small box's footprint: has obstacle points
    box = np.array([[2.15, 1.15], [2.2, 1.2]])
    out = fill_floor_holes(fine, floor, box, 0.25)
    assert out[50:80, 50:80].all()
    assert not out[150:250, 150:250].any()
    assert not out[100:130, 200:230].any()
    assert not out[:20].any()  # the outside touches the border: never filled


def test_fringe_noise_drops_the_halo_of_dense_surfaces_but_keeps_sparse_objects():
    from services.map_store.pipeline import fringe_noise

    g = np.arange(0, 1.0, 0.035)
    wall = np.stack([g, np.zeros_like(g), np.full_like(g, 0.2)], 1)  # well seen: 10 points each
    halo = wall[::3] + np.array([0, 0.035, 0])  # one stray return each, just in front of the wall
    lone = np.array([[3.0, 3.0, 0.1], [3.035, 3.0, 0.1]])  # a small object seen once
    pts = np.vstack([wall, halo, lone])
    counts = np.concatenate([np.full(len(wall), 10), np.ones(len(halo), int), [1, 1]])
    drop = fringe_noise(pts, counts, 3, 0.07)
    assert not drop[: len(wall)].any()
    assert drop[len(wall) : len(wall) + len(halo)].all()
    assert not drop[-2:].any()
    assert not fringe_noise(pts, np.ones(len(pts), int), 1, 0.07).any()
