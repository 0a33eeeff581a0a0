"""common.camera: one reader of a DepthFrame's intrinsics, range limits and mount."""

from __future__ import annotations

import numpy as np
import pytest

from common import schemas
from common.camera import FrameCamera, camera_of
from services.depth_capture.laser import geometry_of
from services.obstacle_watch.points import CameraGeometry


def frame() -> dict:
    return {
        "stamp_ns": 1,
        "seq": 0,
        "frame_id": "camera",
        "width": 64,
        "height": 48,
        "fx": 52.5,
        "fy": 53.0,
        "cx": 31.5,
        "cy": 23.5,
        "depth_mm": np.zeros((48, 64), np.uint16),
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.72, "forward_m": 0.1, "pitch_rad": 0.05},
    }


def test_every_field_is_read_with_its_type():
    f = frame()
    schemas.get("DepthFrame").validate(f)
    c = camera_of(f)
    assert c == FrameCamera(64, 48, 52.5, 53.0, 31.5, 23.5, 0.72, 0.1, 0.05, 0.5, 5.5)
    assert isinstance(c.width, int) and isinstance(c.height, int)
    assert all(isinstance(v, float) for v in (c.fx, c.cy, c.max_range_m, c.pitch_rad))


@pytest.mark.parametrize("field", ["fx", "max_range_m", "mount"])
def test_a_missing_field_is_named(field):
    f = frame()
    del f[field]
    with pytest.raises(ValueError, match=f"lacks field '{field}'"):
        camera_of(f)


def test_a_missing_mount_field_is_named():
    f = frame()
    del f["mount"]["forward_m"]
    with pytest.raises(ValueError, match="lacks field 'forward_m'"):
        camera_of(f)


def test_the_watch_and_the_laser_see_the_same_camera():
    f = frame()
    c = camera_of(f)
    watch = CameraGeometry.of_frame(f)
    laser = geometry_of(f, band_m=0.06, beams=100)
    for name in ("width", "height", "fx", "fy", "cx", "cy", "min_range_m", "max_range_m"):
        assert getattr(watch, name) == getattr(laser, name) == getattr(c, name)
    assert (watch.height_m, watch.forward_m, watch.pitch_rad) == (0.72, 0.1, 0.05)
    assert laser.pitch_rad == 0.05 and laser.band_m == 0.06 and laser.beams == 100
