"""The obstacle watch's projection on a real Kinect frame (PCL test data): a carpet floor seen
from 0.71 m, pitched about 46 deg down, with a laptop and a box on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.o3d import o3d
from services.obstacle_watch.cluster import obstacle_cluster
from services.obstacle_watch.points import CameraGeometry, DepthProjector
from tests.support import DATA

FRAME = DATA / "pcl_floor_frame" / "frame_20121214T142255.814212.pcd"


@pytest.fixture(scope="module")
def leveled():
    """(depth image, geometry, floor inliers): the frame as a depth image of a camera whose
    mount is measured from the floor plane. The DepthFrame mount has no roll, so the small
    roll of the real camera (about 4 deg) is taken out by turning the image about its optical
    axis, which keeps every depth."""
    pc = o3d.io.read_point_cloud(FRAME, remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pc.points)
    assert pts.shape == (480 * 640, 3)
    ok = np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)
    v, u = np.divmod(np.flatnonzero(ok), 640)
    x, y, z = pts[ok].T
    fx, cx = np.linalg.lstsq(np.stack([x / z, np.ones_like(z)], 1), u, rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.stack([y / z, np.ones_like(z)], 1), v, rcond=None)[0]
    o3d.utility.random.seed(0)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[ok]))
    plane, inliers = cloud.segment_plane(0.02, 3, 1000)
    n, d = np.array(plane[:3]), float(plane[3])
    if d < 0:
        n, d = -n, -d  # the camera side of the floor
    roll = -math.atan2(n[0], -n[1])
    c, s = math.cos(roll), math.sin(roll)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    q = pts[ok] @ rot.T
    up = rot @ n
    uu = np.rint(fx * q[:, 0] / q[:, 2] + cx).astype(int)
    vv = np.rint(fy * q[:, 1] / q[:, 2] + cy).astype(int)
    zmm = np.rint(q[:, 2] * 1000).astype(np.uint16)
    inside = np.flatnonzero((uu >= 0) & (uu < 640) & (vv >= 0) & (vv < 480))
    inside = inside[np.argsort(-zmm[inside].astype(np.int64), kind="stable")]  # near ones last
    depth = np.zeros((480, 640), np.uint16)
    depth[vv[inside], uu[inside]] = zmm[inside]
    g = CameraGeometry(
        640,
        480,
        float(fx),
        float(fy),
        float(cx),
        float(cy),
        height_m=d,
        forward_m=0.0,
        pitch_rad=math.asin(-up[2]),
        min_range_m=0.5,
        max_range_m=5.5,
    )
    return depth, g, len(inliers), (fx, fy, cx, cy, abs(up[0]))


def test_the_mount_measured_from_the_floor_matches_the_thesis_setup(leveled):
    _depth, g, _floor, (fx, fy, _cx, _cy, up_x) = leveled
    assert fx == pytest.approx(525.0, abs=0.5) and fy == pytest.approx(525.0, abs=0.5)
    assert 0.6 < g.height_m < 0.8 and 40 < math.degrees(g.pitch_rad) < 52
    assert up_x < 1e-9  # levelled


def test_real_floor_projects_flat_and_only_the_objects_stand_in_the_band(leveled):
    depth, g, n_floor, _ = leveled
    floor = DepthProjector(g, -0.025, 0.025).points(depth)
    # the floor plane's inliers (2 cm) come back at height 0 within 2.5 cm
    assert len(floor) >= 0.95 * n_floor
    band = DepthProjector(g, 0.03, 0.33).points(depth)
    assert 20_000 < len(band) < 0.5 * n_floor
    # the band holds the objects: the two largest clusters are big and far apart
    xy = band[:, :2]
    labels = np.full(len(xy), -1)
    rest = np.ones(len(xy), bool)
    sizes: list[int] = []
    while rest.any() and len(sizes) < 50:
        seed = np.zeros(len(xy), bool)
        seed[np.flatnonzero(rest)[0]] = True
        idx = obstacle_cluster(xy, seed, tolerance_m=0.05, max_extent_m=10.0)
        labels[idx] = len(sizes)
        sizes.append(len(idx))
        rest[idx] = False
    big = sorted(range(len(sizes)), key=lambda k: -sizes[k])[:2]
    assert min(sizes[k] for k in big) > 5000
    c0, c1 = (xy[labels == k].mean(axis=0) for k in big)
    assert np.hypot(*(c0 - c1)) > 0.4
    assert (band[:, 2] <= 0.33).all() and (band[:, 0] > 0.3).all()
