"""The camera of a DepthFrame: intrinsics, range limits and mount, read in one place."""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import DepthFrame


@dataclass(frozen=True)
class FrameCamera:
    """One DepthFrame's camera: image size (px), focal lengths and principal point (px),
    mount (height above the floor and ahead of the rotation centre, m; pitch, rad, positive =
    looking down) and depth range (m)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float
    forward_m: float
    pitch_rad: float
    min_range_m: float
    max_range_m: float


def camera_of(frame: DepthFrame) -> FrameCamera:
    """The camera of `frame`; a missing field raises ValueError naming it."""
    try:
        m = frame["mount"]
        return FrameCamera(
            width=int(frame["width"]),
            height=int(frame["height"]),
            fx=float(frame["fx"]),
            fy=float(frame["fy"]),
            cx=float(frame["cx"]),
            cy=float(frame["cy"]),
            height_m=float(m["height_m"]),
            forward_m=float(m["forward_m"]),
            pitch_rad=float(m["pitch_rad"]),
            min_range_m=float(frame["min_range_m"]),
            max_range_m=float(frame["max_range_m"]),
        )
    except KeyError as e:
        raise ValueError(f"DepthFrame lacks field {e.args[0]!r}") from None
