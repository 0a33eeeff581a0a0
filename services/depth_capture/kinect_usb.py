"""Real Kinect v1 through libfreenect's Python bindings (`import freenect`).

`freenect.sync_get_depth(index, freenect.DEPTH_MM)` returns registered depth in millimetres
(uint16, 0 = no return) at 640x480, ~30 Hz. Stamps are the host's receive time.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from common.messages import DepthFrame
from services.depth_capture.drivers import CameraInfo, DepthDriver, DriverError


def _import_freenect() -> Any:
    try:
        import freenect  # type: ignore[import-not-found]
    except ImportError:
        raise DriverError(
            "depth driver 'freenect' needs the Python package 'freenect' (libfreenect's "
            "bindings), which is not installed: build libfreenect with "
            "-DBUILD_PYTHON3=ON or install your distribution's python3-freenect"
        ) from None
    return freenect


class FreenectDriver(DepthDriver):
    name = "freenect"

    def __init__(
        self, camera: CameraInfo | None = None, device_index: int = 0, max_frames: int | None = None
    ) -> None:
        self.fn = _import_freenect()
        self.camera = camera or CameraInfo()
        self.device_index = device_index
        self.max_frames = max_frames

    def frames(self) -> Iterator[DepthFrame]:
        seq = 0
        while self.max_frames is None or seq < self.max_frames:
            got = self.fn.sync_get_depth(self.device_index, self.fn.DEPTH_MM)
            if got is None:
                raise DriverError(f"freenect: no Kinect at device index {self.device_index}")
            depth, _device_ts = got
            yield self.camera.make_frame(
                np.ascontiguousarray(depth, dtype=np.uint16), time.time_ns(), seq
            )
            seq += 1

    def close(self) -> None:
        self.fn.sync_stop()
