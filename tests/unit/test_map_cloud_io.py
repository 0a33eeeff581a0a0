"""Reading raw scans: formats, organised clouds with NaN, stored gravity, bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from common.o3d import o3d
from services.map_store.cloud_io import CloudReadError, read_cloud


def write_ply(path: Path, pts: np.ndarray, comments: tuple[str, ...] = ()) -> Path:
    head = [
        "ply",
        "format binary_little_endian 1.0",
        *[f"comment {c}" for c in comments],
        f"element vertex {len(pts)}",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
    ]
    path.write_bytes(("\n".join(head) + "\n").encode() + pts.astype("<f4").tobytes())
    return path


def test_pcd_ascii_binary_and_compressed_read_the_same(tmp_path):
    pts = np.random.default_rng(0).uniform(-2, 2, (1000, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    for name, ascii_, comp in (("a", True, False), ("b", False, False), ("c", False, True)):
        p = tmp_path / f"{name}.pcd"
        assert o3d.io.write_point_cloud(str(p), pc, write_ascii=ascii_, compressed=comp)
        if comp:
            assert b"DATA binary_compressed" in p.read_bytes()[:400]
        c = read_cloud(p)
        assert c.points.shape == (1000, 3) and c.organised is None
        assert np.allclose(c.points, pts, atol=1e-4)


def test_organised_ascii_pcd_with_nan(tmp_path):
    h, w = 4, 5
    pts = np.random.default_rng(1).uniform(0.5, 2, (h * w, 3))
    pts[[0, 3, 7]] = np.nan
    lines = [
        "VERSION 0.7",
        "FIELDS x y z",
        "SIZE 4 4 4",
        "TYPE F F F",
        "COUNT 1 1 1",
        f"WIDTH {w}",
        f"HEIGHT {h}",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {h * w}",
        "DATA ascii",
    ]
    lines += [" ".join("nan" if np.isnan(v) else f"{v:.6f}" for v in p) for p in pts]
    f = tmp_path / "org.pcd"
    f.write_text("\n".join(lines) + "\n")
    c = read_cloud(f)
    assert c.organised == (h, w) and c.n_raw == 20 and c.n_nonfinite == 3
    assert np.allclose(c.points, pts[np.isfinite(pts).all(1)], atol=1e-5)
    assert np.allclose(c.viewpoint, 0)


def test_gravity_from_ply_header_and_from_sidecar(tmp_path):
    pts = np.random.default_rng(2).uniform(0, 1, (50, 3))
    c = read_cloud(write_ply(tmp_path / "g.ply", pts, ("made by test", "gravity 0 -9.81 0")))
    assert np.allclose(c.gravity, [0, -1, 0]) and c.gravity_source == "ply header"
    assert np.allclose(c.points, pts, atol=1e-6)
    p = write_ply(tmp_path / "s.ply", pts)
    assert read_cloud(p).gravity is None
    (tmp_path / "s.ply.json").write_text(json.dumps({"gravity": [0, 0, -2]}))
    c = read_cloud(p)
    assert np.allclose(c.gravity, [0, 0, -1]) and c.gravity_source.endswith("s.ply.json")
    (tmp_path / "s.ply.json").write_text(json.dumps({"gravity": [0, 0, 0]}))
    with pytest.raises(CloudReadError, match=r"s\.ply\.json.*gravity"):
        read_cloud(p)


def test_bad_files_are_refused_with_the_file_named(tmp_path):
    with pytest.raises(CloudReadError, match="no such scan"):
        read_cloud(tmp_path / "missing.ply")
    (tmp_path / "x.obj").write_text("v 0 0 0\n")
    with pytest.raises(CloudReadError, match="unsupported scan format"):
        read_cloud(tmp_path / "x.obj")
    (tmp_path / "junk.pcd").write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(CloudReadError, match=r"junk\.pcd"):
        read_cloud(tmp_path / "junk.pcd")
    (tmp_path / "junk.ply").write_text("hello\n")
    with pytest.raises(CloudReadError, match=r"junk\.ply"):
        read_cloud(tmp_path / "junk.ply")
    empty = write_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    with pytest.raises(CloudReadError, match="no points"):
        read_cloud(empty)
    nan = write_ply(tmp_path / "nan.ply", np.full((10, 3), np.nan))
    with pytest.raises(CloudReadError, match="all 10 points are NaN"):
        read_cloud(nan)
    # a binary file cut short
    full = write_ply(tmp_path / "cut.ply", np.ones((100, 3)))
    full.write_bytes(full.read_bytes()[:-600])
    with pytest.raises(CloudReadError, match=r"cut\.ply"):
        read_cloud(full)


def test_truncated_binary_pcd_is_refused(tmp_path):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ones((200, 3))))
    for comp in (False, True):
        p = tmp_path / f"t{int(comp)}.pcd"
        assert o3d.io.write_point_cloud(str(p), pc, compressed=comp)
        p.write_bytes(p.read_bytes()[:-40])
        with pytest.raises(CloudReadError, match=f"t{int(comp)}.pcd"):
            read_cloud(p)


def test_ply_ascii_and_binary_with_extra_properties(tmp_path):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (300, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.colors = o3d.utility.Vector3dVector(rng.uniform(0, 1, (300, 3)))
    for ascii_ in (True, False):
        p = tmp_path / f"c{int(ascii_)}.ply"
        assert o3d.io.write_point_cloud(str(p), pc, write_ascii=ascii_)
        c = read_cloud(p)
        assert np.allclose(c.points, pts, atol=1e-5) and c.gravity is None
