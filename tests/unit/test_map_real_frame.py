"""The pipeline on a real Kinect frame: tilted carpet floor with a laptop and a box on it."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from scipy.spatial import cKDTree

from common.gridmap import OCCUPIED
from common.o3d import o3d
from services.map_store.cloud_io import read_cloud
from services.map_store.pipeline import apply_transform, build_map
from tests.support import DATA

FRAME = DATA / "pcl_floor_frame" / "frame_20121214T142255.814212.pcd"


@pytest.fixture(scope="module")
def frame():
    cloud = read_cloud(FRAME)
    res = build_map(cloud.points, up=None, up_source="inferred", viewpoint=cloud.viewpoint)
    return cloud, res


def test_reads_the_organised_binary_compressed_frame(frame):
    cloud, _ = frame
    assert cloud.organised == (480, 640) and cloud.n_raw == 640 * 480
    assert 0.05 < cloud.n_nonfinite / cloud.n_raw < 0.4
    assert np.isfinite(cloud.points).all()
    # metres, in front of the camera (camera frame: z forward)
    assert 0.5 < np.median(cloud.points[:, 2]) < 2.0


def _lzf_decompress(src: bytes, out_len: int) -> bytes:
    """LZF as PCL writes it, written from the format description (independent of Open3D)."""
    out = bytearray()
    ip = 0
    while ip < len(src):
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:  # literal run
            out += src[ip : ip + ctrl + 1]
            ip += ctrl + 1
            continue
        length = ctrl >> 5
        if length == 7:
            length += src[ip]
            ip += 1
        ref = len(out) - ((ctrl & 0x1F) << 8) - src[ip] - 1
        ip += 1
        length += 2
        if ref + length <= len(out):
            out += out[ref : ref + length]
        else:  # overlapping back-reference
            for k in range(length):
                out.append(out[ref + k])
    assert len(out) == out_len
    return bytes(out)


def test_open3d_decodes_binary_compressed_like_an_independent_decoder(frame):
    cloud, _ = frame
    data = FRAME.read_bytes()
    start = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    comp, raw_len = struct.unpack_from("<II", data, start)
    raw = _lzf_decompress(data[start + 8 : start + 8 + comp], raw_len)
    n = 640 * 480
    # binary_compressed stores each field as one column: all x, then all y, then all z
    xyz = np.stack([np.frombuffer(raw, "<f4", n, k * 4 * n) for k in range(3)], axis=1)
    finite = np.isfinite(xyz).all(axis=1)
    assert finite.sum() == len(cloud.points)
    assert np.allclose(cloud.points, xyz[finite], atol=1e-6)


def test_floor_is_found_tilted_about_45_deg_with_camera_above_it(frame):
    cloud, res = frame
    up = res.floor.up
    assert up[1] < 0  # camera frame: y points down
    tilt = np.degrees(np.arccos(-up[1]))
    assert 30 < tilt < 60
    cam = apply_transform(np.zeros((1, 3)), res.transform)[0]
    assert 0.4 < cam[2] < 1.2  # a Kinect held above a floor
    pts = apply_transform(cloud.points, res.transform)
    near = pts[np.abs(pts[:, 2]) < 0.05]
    assert len(near) > 0.5 * len(pts)  # most of the view is floor ...
    assert np.sqrt(np.mean(near[:, 2] ** 2)) < 0.015  # ... and flat after the transform


def test_laptop_and_box_are_obstacles_and_the_floor_near_them_is_cleared(frame):
    _, res = frame
    obst = res.obstacles
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obst.astype(np.float64)))
    labels = np.asarray(pc.cluster_dbscan(0.08, 5))
    big = [obst[labels == k] for k in range(labels.max() + 1) if np.sum(labels == k) >= 50]
    assert len(big) >= 2  # the laptop and the box
    for o in big:
        assert o[:, 2].max() > 0.15  # each stands well above the carpet
        extent = o[:, :2].max(axis=0) - o[:, :2].min(axis=0)
        assert 0.15 < extent.max() < 0.8
    g = res.grid
    ix = ((obst[:, 0] - g.origin_xy_m[0]) / g.resolution_m).astype(int)
    iy = ((obst[:, 1] - g.origin_xy_m[1]) / g.resolution_m).astype(int)
    assert np.all(g.occ[iy, ix] == OCCUPIED)
    # the overlap remover did work here: seen floor was removed, none is left within 0.27 m
    assert res.step("overlap").n_out < 0.7 * res.step("overlap").n_in
    d, _ = cKDTree(obst[:, :2]).query(res.navigable_floor[:, :2])
    assert d.min() > 0.26
    assert len(res.navigable_floor) > 1000


def _reference_floor(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """The floor of the raw frame fitted independently of the pipeline: Open3D's RANSAC (3 cm)
    on every raw point, then least squares on the points within 3, 2 and 1 cm."""
    o3d.utility.random.seed(0)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    model, _ = pc.segment_plane(0.03, 3, 1000)
    n = np.asarray(model[:3]) / np.linalg.norm(model[:3])
    d = float(model[3]) / np.linalg.norm(model[:3])
    for band in (0.03, 0.02, 0.01, 0.01):
        inl = pts[np.abs(pts @ n + d) <= band]
        c = inl.mean(axis=0)
        m = np.linalg.svd(inl - c, full_matrices=False)[2][2]
        n = m if m @ n > 0 else -m
        d = float(-n @ c)
    return (n, d) if d > 0 else (-n, -d)  # normal towards the camera at the origin


def test_floor_is_levelled_within_1_cm_and_0_3_deg_of_a_plain_fit_on_the_raw_frame(frame):
    cloud, res = frame
    n_ref, d_ref = _reference_floor(cloud.points)
    p = res.floor.plane
    angle = np.degrees(np.arccos(min(1.0, float(p.normal @ n_ref))))
    assert angle < 0.3
    assert abs(p.offset - d_ref) < 0.01  # the camera's height above the floor
    # and over the whole seen floor, the two planes are never 1 cm apart
    floor = cloud.points[np.abs(cloud.points @ n_ref + d_ref) <= 0.03]
    gap = np.abs(floor @ p.normal + p.offset - (floor @ n_ref + d_ref))
    assert gap.max() < 0.01
