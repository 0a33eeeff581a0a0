"""Raw 3D scan: size, content, pose, gravity, files and the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from common.o3d import o3d
from services.sim.__main__ import main
from services.sim.raw_scan import RawScanConfig, generate_raw_scan, read_raw_scan, write_raw_scan
from services.sim.world import load_world

N = 40_000
SMALL = RawScanConfig(
    n_points=N, seed=3, width=160, stop_spacing_m=1.2, views_per_stop=6, outlier_fraction=0.01
)


@pytest.fixture(scope="module")
def world():
    return load_world("default")


@pytest.fixture(scope="module")
def scan(world):
    return generate_raw_scan(world, SMALL)


def to_world(scan) -> np.ndarray:
    tf = scan.world_to_scan
    return (scan.points.astype(np.float64) - tf[:3, 3]) @ tf[:3, :3]


def test_scan_has_exactly_the_requested_size(scan):
    assert scan.points.shape == (N, 3) and scan.points.dtype == np.float32
    assert np.isfinite(scan.points).all()


def test_scan_is_not_aligned_with_xy_and_gravity_is_right(scan):
    g = scan.gravity
    assert np.linalg.norm(g) == pytest.approx(1.0)
    true_down = scan.world_to_scan[:3, :3] @ np.array([0.0, 0.0, -1.0])
    assert math.degrees(math.acos(np.clip(g @ true_down, -1, 1))) < 1.5
    # the floor normal is far from every axis of the scan frame
    assert np.degrees(np.arccos(np.abs(g).max())) >= 20
    # and the floor points are not a z = const slab in the scan frame
    w = to_world(scan)
    floor = scan.points[np.abs(w[:, 2]) < 0.03]
    assert floor[:, 2].std() > 0.5


def test_scan_contains_floor_walls_and_furniture(scan, world):
    w = to_world(scan)
    z = w[:, 2]
    assert 0.15 < (np.abs(z) < 0.05).mean() < 0.8  # floor
    # the north corridor wall (y = 1.55 face) up to the wall height
    wall = (np.abs(w[:, 1] - 1.55) < 0.06) & (z > 0.3) & (z < 2.6)
    assert wall.sum() > 0.005 * N
    assert z[wall].max() > 1.5
    # the meeting table's top (0.74 m) and the bed (0.5 m box) in their footprints
    top = (np.abs(w[:, 0] - 2.0) < 0.75) & (np.abs(w[:, 1] - 4.4) < 0.4) & (np.abs(z - 0.74) < 0.05)
    bed = (np.abs(w[:, 0] - 11.0) < 0.9) & (np.abs(w[:, 1] - 5.5) < 0.65) & (np.abs(z - 0.5) < 0.05)
    assert top.sum() > 50 and bed.sum() > 50
    # nothing solid outside the site but the scattered outliers
    xmin, ymin, xmax, ymax = world.bounds()
    outside = (
        (w[:, 0] < xmin - 0.3)
        | (w[:, 0] > xmax + 0.3)
        | (w[:, 1] < ymin - 0.3)
        | (w[:, 1] > ymax + 0.3)
    )
    assert outside.mean() < 0.01


def test_scan_has_outliers_and_uneven_density(scan):
    w = to_world(scan)
    # stray points in mid-air, away from every surface: mid-room, between floor and ceiling
    air = (
        (np.abs(w[:, 0] - 6.0) < 1.0)
        & (np.abs(w[:, 1] - 3.8) < 0.8)
        & (w[:, 2] > 1.0)
        & (w[:, 2] < 2.0)
    )
    assert air.sum() >= 1
    # floor density varies by more than a factor 3 between 0.5 m cells
    floor = w[np.abs(w[:, 2]) < 0.05]
    h, _, _ = np.histogram2d(floor[:, 0], floor[:, 1], bins=[24, 13], range=[[0, 12], [0, 6.5]])
    h = h[h > 0]
    assert np.percentile(h, 90) > 3 * np.percentile(h, 10)


def test_scan_is_reproducible_from_its_seed(world):
    cfg = RawScanConfig(n_points=2000, seed=11, width=160, stop_spacing_m=2.5, views_per_stop=3)
    a, b = generate_raw_scan(world, cfg), generate_raw_scan(world, cfg)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.gravity, b.gravity)


def test_ply_and_sidecar_round_trip(scan, tmp_path):
    out = write_raw_scan(scan, tmp_path / "site.ply")
    pts, g = read_raw_scan(out)
    assert np.array_equal(pts, scan.points)
    np.testing.assert_allclose(g, scan.gravity, atol=1e-8)
    header = out.read_bytes()[:400].decode("ascii", "replace")
    assert "comment gravity " in header
    side = json.loads((tmp_path / "site.ply.json").read_text())
    np.testing.assert_allclose(side["gravity"], scan.gravity)
    np.testing.assert_allclose(np.array(side["transform"]), scan.world_to_scan)
    pcd = o3d.io.read_point_cloud(str(out))
    assert len(pcd.points) == N


def test_command_line_writes_the_scan(tmp_path, capsys):
    out = tmp_path / "cli.ply"
    rc = main(
        [
            "raw-scan",
            "cluttered",
            "--points",
            "3000",
            "--out",
            str(out),
            "--seed",
            "2",
            "--width",
            "160",
            "--quiet",
        ]
    )
    assert rc == 0
    pts, g = read_raw_scan(out)
    assert pts.shape == (3000, 3) and g is not None
    assert "3000 points" in capsys.readouterr().out


def test_command_line_reports_a_bad_world(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("floor:\n  outline: [[0, 0], [1, 0]]\n")
    rc = main(["raw-scan", str(bad), "--points", "10", "--out", str(tmp_path / "x.ply")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "bad.yaml:2" in err and "floor.outline" in err


def test_render_command_writes_a_png(tmp_path, capsys):
    out = tmp_path / "f.png"
    assert main(["render", "default_mission", "--t", "8", "--width", "320", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "320x240" in capsys.readouterr().out


def test_a_world_scan_path_is_walked_in_steps(world):
    from dataclasses import replace

    from services.sim.raw_scan import plan_stops

    walk = replace(world, scan_path=np.array([[1.0, 0.8], [11.0, 0.8], [11.0, 0.4]]))
    stops = plan_stops(walk, 1.0)
    assert stops[0] == pytest.approx([1.0, 0.8]) and stops[-1] == pytest.approx([11.0, 0.4])
    steps = np.hypot(*np.diff(stops, axis=0).T)
    assert steps.max() <= 1.0 + 1e-9 and len(stops) == 12
    # without one, the planned walk reaches every room
    planned = plan_stops(world, 0.9)
    for x0, x1, y0, y1 in [(0, 4, 1.6, 6.6), (4, 8, 1.6, 6.6), (8, 12, 1.6, 6.6), (0, 12, 0, 1.6)]:
        inside = (
            (planned[:, 0] > x0)
            & (planned[:, 0] < x1)
            & (planned[:, 1] > y0)
            & (planned[:, 1] < y1)
        )
        assert inside.sum() >= 5
