"""`python -m services.map_store build` end to end, as a user runs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.paths import ROOT
from evaluation.synthetic.site_map import default_room, random_pose, sample_raw_scan, score_map
from services.map_store.mapfolder import load_map_folder
from tests.support import DATA

FRAME = DATA / "pcl_floor_frame" / "frame_20121214T142255.814212.pcd"


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.map_store", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def write_ply(path: Path, pts: np.ndarray, gravity: np.ndarray | None) -> Path:
    head = ["ply", "format binary_little_endian 1.0"]
    if gravity is not None:
        head.append("comment gravity {} {} {}".format(*gravity))
    head += [
        f"element vertex {len(pts)}",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
    ]
    path.write_bytes(("\n".join(head) + "\n").encode() + pts.astype("<f4").tobytes())
    return path


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    rng = np.random.default_rng(5)
    room = default_room()
    pose = random_pose(rng, tilt_deg=30.0)
    pts = sample_raw_scan(room, 300_000, rng, pose=pose)
    gravity = -(pose[:3, :3] @ [0, 0, 9.81])
    d = tmp_path_factory.mktemp("scan")
    return room, pose, write_ply(d / "room.ply", pts, gravity), d


def test_build_from_ply_with_stored_gravity(scan, tmp_path):
    room, pose, ply, _ = scan
    out = tmp_path / "maps" / "room"
    r = run("build", str(ply), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "gravity (ply header)" in r.stdout
    for step in ("voxel", "outliers", "plane", "cluster", "total"):
        assert step in r.stdout  # the table of steps
    assert "%|" not in r.stderr  # no progress bars when stderr is not a terminal (a log)
    m = load_map_folder(out)
    t = np.array(m.meta["transform"]) @ pose
    s = score_map(m.grid, room.truth_grid(), t)
    assert s.iou >= 0.85 and s.obstacle_cells_navigable == 0, s
    assert m.meta["read"]["points_in_file"] == 300_000


def test_refuses_to_overwrite_and_bad_params_leave_nothing(scan, tmp_path):
    _, _, ply, d = scan
    out = tmp_path / "m"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = run("build", str(ply), "--out", str(out))
    assert r.returncode == 2 and "already exists" in r.stderr
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    params = d / "p.yaml"
    params.write_text("voxel_size: 0.03\n")
    r = run("build", str(ply), "--out", str(tmp_path / "n"), "--params", str(params))
    assert r.returncode == 2 and "voxel_size" in r.stderr
    assert not (tmp_path / "n").exists()
    r = run("build", str(ply), "--out", str(tmp_path / "n"), "--up", "0,0")
    assert r.returncode == 2 and "--up" in r.stderr


def test_wrong_up_fails_clearly_instead_of_a_wrong_map(scan, tmp_path):
    _, pose, ply, _ = scan
    # 45 deg between the floor's and a wall's normal: no plane is within 25 deg of it
    side = pose[:3, :3] @ [0.7071, 0.0, 0.7071]
    r = run("build", str(ply), "--out", str(tmp_path / "x"), "--up=" + ",".join(map(str, side)))
    assert r.returncode == 2 and "no plane within 25 deg" in r.stderr
    assert not (tmp_path / "x").exists()


def test_params_file_overrides_defaults(scan, tmp_path):
    _, _, ply, d = scan
    params = d / "coarse.yaml"
    params.write_text("resolution_m: 0.1\nvoxel_m: 0.05\n")
    out = tmp_path / "coarse"
    r = run("build", str(ply), "--out", str(out), "--params", str(params), "--quiet")
    assert r.returncode == 0, r.stderr
    m = load_map_folder(out)
    assert m.grid.resolution_m == pytest.approx(0.1)
    assert m.meta["parameters"]["voxel_m"] == 0.05 and r.stderr == ""


def test_build_real_frame_with_inferred_up(tmp_path):
    r = run("build", str(FRAME), "--out", str(tmp_path / "frame"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "up: inferred" in r.stdout and "NaN" in r.stdout
    assert (tmp_path / "frame" / "preview.png").stat().st_size > 0
