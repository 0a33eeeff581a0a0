"""`python -m services.mapper tsdf` on a recorded drive of the simulator's virtual Kinect:
the map folder it writes, scored against the world's ground truth over the part the camera saw."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from services.mapper.tsdf_run import scan_path
from services.sim.frames import FrameError, Rigid2D
from tests.tsdf_drive import ROBOT, drive, record, run_tsdf, score


@pytest.fixture(scope="module")
def drive_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    tmp = tmp_path_factory.mktemp("drive")
    poses = drive()
    return record(tmp / "drive.mcap", poses, scans=True), poses


def build(rec: Path, out: Path, poses: str) -> Path:
    args = ["--recording", str(rec), "--out", str(out), "--poses", poses, "--robot", ROBOT]
    code, log = run_tsdf(out.parent / f"{out.name}.log", *args)
    assert code == 0, log
    return out


@pytest.fixture(scope="module")
def built(drive_log, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    rec, poses = drive_log
    return build(rec, tmp_path_factory.mktemp("tsdf") / "map", "truth"), poses


def test_the_map_of_the_drive_matches_the_world_where_the_camera_looked(built):
    out, poses = built
    s = score(out, poses)
    assert s.iou >= 0.80, s  # 0.83 measured
    assert s.obstacle_cells_navigable == 0, s
    summary = json.loads((out / "tsdf.json").read_text())["tsdf"]
    assert summary["poses"] == "truth" and summary["frames_no_pose"] == 0
    assert 0 < summary["keyframes"] < len(poses) // 2  # keyframes, not every frame
    assert summary["frames"] == len(poses)
    # the simulator relates the map to its world (as a mission needs) through the scan's sidecar
    to_map = Rigid2D.world_to_map(out)
    assert abs(to_map.tx) < 0.01 and abs(to_map.ty) < 0.01 and abs(to_map.yaw) < 1e-3


def test_slam_poses_from_the_recordings_scans_and_odometry(drive_log, tmp_path):
    """The SLAM's map frame is the first odometry pose's, which the drive starts at the truth:
    no alignment needed. Its 57 degree virtual laser makes a poor SLAM (on this drive ATE
    0.28 m against the odometry's 0.07 m), so the map is far from the truth-pose one."""
    rec, poses = drive_log
    out = build(rec, tmp_path / "map", "slam")
    summary = json.loads((out / "tsdf.json").read_text())["tsdf"]
    assert summary["poses"] == "slam" and summary["frames"] == len(poses)
    assert summary["frames_no_pose"] < 3  # frames past the last scan's stamp
    with pytest.raises(FrameError):  # the SLAM's frame is not claimed to be the world's
        Rigid2D.world_to_map(out)
    s = score(out, poses)
    assert s.iou >= 0.35, s  # 0.47 measured, 208 obstacle cells navigable


def test_an_existing_folder_is_kept_without_force(built, tmp_path):
    out, _ = built
    before = sorted(p.name for p in out.iterdir())
    none = str(tmp_path / "none.mcap")
    code, log = run_tsdf(tmp_path / "again.log", "--recording", none, "--out", str(out))
    assert code == 2 and "already exists" in log
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_corrupt_recording_is_refused_and_the_map_kept(built, tmp_path):
    out, _ = built
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    before = (out / "map.pgm").read_bytes(), scan_path(out).read_bytes()
    args = ["--recording", str(bad), "--out", str(out), "--force", "--robot", ROBOT]
    code, log = run_tsdf(tmp_path / "bad.log", *args)
    assert code == 2, log
    assert "bad.mcap" in log and "Traceback" not in log
    assert ((out / "map.pgm").read_bytes(), scan_path(out).read_bytes()) == before
