"""Depth drivers: sources that yield DepthFrame dicts, all behind one small interface.

    with make_driver("tum", folder="data/tum_pair", camera=CameraInfo(fx=520.9, ...)) as drv:
        for frame in drv:          # DepthFrame dicts, stamps in ns, depth_mm uint16 (0 = none)
            ...

Drivers: `sim` (wraps a frame-source callable, fed by the simulator), `tum` (folder in TUM RGB-D
layout), `mcap` (depth channel of a recording), `freenect` (Kinect v1 via libfreenect). Errors
are `DriverError`, whose message names the file, folder or missing package.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any, cast

import numpy as np

from common.messages import DepthFrame


class DriverError(RuntimeError):
    """A depth source that cannot be opened or read; the message says which and why."""


@dataclass(frozen=True)
class CameraInfo:
    """Intrinsics (px), valid range (m) and mount of a depth camera; Kinect v1 defaults."""

    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    min_range_m: float = 0.5
    max_range_m: float = 5.5
    height_m: float = 0.25  # camera above the floor
    forward_m: float = 0.0  # camera ahead of the rotation centre
    pitch_rad: float = 0.0  # positive = looking down
    frame_id: str = "camera_depth"

    def make_frame(self, depth_mm: np.ndarray, stamp_ns: int, seq: int) -> DepthFrame:
        h, w = depth_mm.shape
        return {
            "stamp_ns": int(stamp_ns),
            "seq": int(seq),
            "frame_id": self.frame_id,
            "width": int(w),
            "height": int(h),
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "depth_mm": depth_mm,
            "min_range_m": self.min_range_m,
            "max_range_m": self.max_range_m,
            "mount": {
                "height_m": self.height_m,
                "forward_m": self.forward_m,
                "pitch_rad": self.pitch_rad,
            },
        }


class DepthDriver(abc.ABC):
    """Iterate to get DepthFrame dicts; `close()` (or a with-block) releases the source."""

    name = "driver"

    @abc.abstractmethod
    def frames(self) -> Iterator[DepthFrame]:
        """Yield DepthFrames until the source ends."""

    def __iter__(self) -> Iterator[DepthFrame]:
        return self.frames()

    def close(self) -> None:  # noqa: B027 - most drivers hold nothing open between frames
        pass

    def __enter__(self) -> DepthDriver:
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def check_frame(frame: Any, where: str) -> DepthFrame:
    """The minimum every consumer relies on: a dict with a 2-D uint16 `depth_mm` and stamp (the
    publisher validates the rest of the DepthFrame before it goes out)."""
    if not isinstance(frame, dict):
        raise DriverError(f"{where}: expected a DepthFrame dict, got {type(frame).__name__}")
    for key in ("stamp_ns", "seq", "width", "height", "fx", "fy", "cx", "cy", "depth_mm", "mount"):
        if key not in frame:
            raise DriverError(f"{where}: DepthFrame lacks field '{key}'")
    d = frame["depth_mm"]
    if not isinstance(d, np.ndarray):
        raise DriverError(
            f"{where}: field 'depth_mm' is a {type(d).__name__}, not an array "
            "(is the numpy codec in `decode`?)"
        )
    if d.dtype != np.uint16 or d.ndim != 2 or d.shape != (frame["height"], frame["width"]):
        raise DriverError(
            f"{where}: field 'depth_mm' must be uint16 [height, width], got {d.dtype} {d.shape}"
        )
    return cast(DepthFrame, frame)


class SimDriver(DepthDriver):
    """Frames from a callable (the simulator's renderer or a bus subscription); the source
    returns a DepthFrame dict, or None when it has ended."""

    name = "sim"

    def __init__(
        self, source: Callable[[], DepthFrame | None], max_frames: int | None = None
    ) -> None:
        self.source = source
        self.max_frames = max_frames

    def frames(self) -> Iterator[DepthFrame]:
        n = 0
        while self.max_frames is None or n < self.max_frames:
            frame = self.source()
            if frame is None:
                return
            yield check_frame(frame, "sim source")
            n += 1


def make_driver(kind: str, **kwargs: Any) -> DepthDriver:
    """Driver by name: 'sim', 'tum', 'mcap' or 'freenect'; kwargs go to its constructor."""
    if kind == "sim":
        return SimDriver(**kwargs)
    if kind == "tum":
        from services.depth_capture.tum import TumDriver

        return TumDriver(**kwargs)
    if kind == "mcap":
        from services.depth_capture.mcap_source import McapDriver

        return McapDriver(**kwargs)
    if kind == "freenect":
        from services.depth_capture.kinect_usb import FreenectDriver

        return FreenectDriver(**kwargs)
    raise DriverError(f"unknown depth driver {kind!r}; expected sim, tum, mcap or freenect")
