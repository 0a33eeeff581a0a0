"""Scenes whose largest plane is not the floor: the build finds the real floor or refuses.

Each scene is a small cloud in the frame of a camera (image y down, z forward) at a known
position, as a single Kinect frame is.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.paths import ROOT
from services.map_store.floor import FloorNotFound
from services.map_store.pipeline import apply_transform, build_map

CAMERA_UP = np.array([0.0, -1.0, 0.0])


def patch(rng, corner, u, v, density_per_m2=3000.0, noise_m=0.004):
    """Points on the parallelogram corner + s u + t v (world frame, m)."""
    corner, u, v = (np.asarray(a, float) for a in (corner, u, v))
    n = int(density_per_m2 * np.linalg.norm(np.cross(u, v)))
    st = rng.uniform(0, 1, (n, 2))
    pts = corner + st[:, :1] * u + st[:, 1:] * v
    return pts + rng.normal(0, noise_m, pts.shape)


def box(rng, x0, y0, x1, y1, z0, z1):
    sx, sy, sz = x1 - x0, y1 - y0, z1 - z0
    return np.vstack(
        [
            patch(rng, (x0, y0, z0), (sx, 0, 0), (0, 0, sz)),
            patch(rng, (x0, y0, z0), (0, sy, 0), (0, 0, sz)),
            patch(rng, (x1, y0, z0), (0, sy, 0), (0, 0, sz)),
            patch(rng, (x0, y1, z0), (sx, 0, 0), (0, 0, sz)),
            patch(rng, (x0, y0, z1), (sx, 0, 0), (0, sy, 0)),
        ]
    )


def to_camera(world: np.ndarray, height_m: float, pitch_down_deg: float) -> np.ndarray:
    """World points (floor z = 0) seen by a camera at (0, 0, height_m) looking along +x."""
    p = np.radians(pitch_down_deg)
    fwd = np.array([np.cos(p), 0.0, -np.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(fwd, right)
    r = np.stack([right, down, fwd])  # rows: camera axes in the world
    return (world - [0.0, 0.0, height_m]) @ r.T


def up_in_camera(pitch_down_deg: float) -> np.ndarray:
    """The gravity hint: world up in the camera's frame."""
    ends = to_camera(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), 0.0, pitch_down_deg)
    return ends[1] - ends[0]


def build(cam_pts, up=None):
    return build_map(
        cam_pts, up=up, up_source="inferred", viewpoint=np.zeros(3), camera_up=CAMERA_UP
    )


def camera_height(res) -> float:
    return float(apply_transform(np.zeros((1, 3)), res.transform)[0, 2])


def test_desk_bigger_than_the_visible_floor_is_not_the_floor():
    rng = np.random.default_rng(1)
    world = np.vstack(
        [
            patch(rng, (0.4, -1.0, 0.75), (1.6, 0, 0), (0, 2.0, 0)),  # desk top, 3.2 m²
            patch(rng, (-0.4, -1.0, 0.0), (0.8, 0, 0), (0, 2.0, 0)),  # floor before it, 1.6 m²
            patch(rng, (0.4, -1.0, 0.0), (0, 2.0, 0), (0, 0, 0.72)),  # desk front panel
            box(rng, 1.0, -0.2, 1.3, 0.1, 0.75, 1.0),  # a monitor base on the desk
        ]
    )
    for up in (None, up_in_camera(50.0)):  # inferred, and with the gravity hint
        res = build(to_camera(world, 1.34, 50.0), up=up)
        assert camera_height(res) == pytest.approx(1.34, abs=0.02)


def test_wall_bigger_than_the_floor_is_not_taken_without_a_hint():
    rng = np.random.default_rng(2)
    world = np.vstack(
        [
            patch(rng, (2.5, -2.0, 0.0), (0, 4.0, 0), (0, 0, 2.5)),  # wall ahead, 10 m²
            patch(rng, (0.5, -1.0, 0.0), (2.0, 0, 0), (0, 2.0, 0)),  # floor, 4 m²
            box(rng, 1.2, -0.3, 1.6, 0.1, 0.0, 0.4),
        ]
    )
    res = build(to_camera(world, 1.2, 20.0))
    assert camera_height(res) == pytest.approx(1.2, abs=0.02)
    assert res.step("cluster").n_out > 0


def test_table_only_is_refused_as_a_table():
    rng = np.random.default_rng(3)
    world = np.vstack(
        [
            patch(rng, (0.1, -0.6, 0.75), (1.0, 0, 0), (0, 1.2, 0)),  # table top
            box(rng, 0.4, -0.2, 0.6, 0.0, 0.75, 0.9),  # a mug-sized box on it
            box(rng, 0.6, 0.2, 0.9, 0.4, 0.75, 0.85),
        ]
    )
    with pytest.raises(
        FloorNotFound, match=r"no floor found.*0\.2[4-6] m below the camera: a table"
    ):
        build(to_camera(world, 1.0, 60.0))
    with pytest.raises(
        FloorNotFound, match=r"no floor found.*0\.2[4-6] m below the camera: a table"
    ):
        build(to_camera(world, 1.0, 60.0), up=up_in_camera(60.0))


def test_no_floor_at_all_is_refused():
    rng = np.random.default_rng(4)
    world = np.vstack(
        [
            patch(rng, (2.0, -2.0, 0.5), (0, 4.0, 0), (0, 0, 2.0)),  # a wall ahead
            patch(rng, (0.5, 1.5, 0.5), (1.5, 0, 0), (0, 0, 2.0)),  # a wall to the left
        ]
    )
    with pytest.raises(FloorNotFound, match="no floor found"):
        build(to_camera(world, 1.5, 0.0))


def test_floor_tilted_45_deg_with_no_hint_is_found():
    rng = np.random.default_rng(5)
    world = np.vstack(
        [
            patch(rng, (0.3, -1.2, 0.0), (2.0, 0, 0), (0, 2.4, 0)),
            box(rng, 1.0, -0.3, 1.4, 0.2, 0.0, 0.3),
        ]
    )
    cam = to_camera(world, 1.0, 45.0)
    res = build(cam)
    assert camera_height(res) == pytest.approx(1.0, abs=0.01)
    tilt = np.degrees(np.arccos(-res.floor.up[1]))
    assert tilt == pytest.approx(45.0, abs=0.5)


def write_organised_pcd(path: Path, pts: np.ndarray) -> Path:
    pts = pts[: len(pts) // 2 * 2]
    head = (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts) // 2}\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\n"
        "DATA ascii\n"
    )
    body = "\n".join(f"{x:.5f} {y:.5f} {z:.5f}" for x, y, z in pts)
    path.write_text(head + body + "\n")
    return path


def test_build_command_refuses_a_table_only_frame_with_exit_2(tmp_path):
    rng = np.random.default_rng(6)
    world = np.vstack(
        [
            patch(rng, (0.1, -0.6, 0.75), (1.0, 0, 0), (0, 1.2, 0)),
            box(rng, 0.4, -0.2, 0.6, 0.0, 0.75, 0.9),
        ]
    )
    pcd = write_organised_pcd(tmp_path / "table.pcd", to_camera(world, 1.0, 60.0))
    out = tmp_path / "m"
    r = subprocess.run(
        [sys.executable, "-m", "services.map_store", "build", str(pcd), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    assert "no floor found" in r.stderr and "a table" in r.stderr
    assert not out.exists()
