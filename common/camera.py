"""The camera of a DepthFrame: intrinsics, range limits and mount, read in one place."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def camera_pose(
    x: float, y: float, theta: float, height_m: float, forward_m: float, pitch_rad: float
) -> np.ndarray:
    """4x4 pose of the camera's optical frame (x right, y down, z forward) in the map frame
    (z up from the floor) for a robot at (x, y, theta) (m, rad) carrying the camera
    `forward_m` ahead of its rotation centre, `height_m` up, pitched down by `pitch_rad`."""
    c, s = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    # optical axes in the robot frame: z forward (pitched down), x right, y down
    z_ax = np.array([cp, 0.0, -sp])
    x_ax = np.array([0.0, -1.0, 0.0])
    y_ax = np.cross(z_ax, x_ax)
    r_robot = np.stack([x_ax, y_ax, z_ax], axis=1)
    yaw = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    tf = np.eye(4)
    tf[:3, :3] = yaw @ r_robot
    tf[:3, 3] = (x + c * forward_m, y + s * forward_m, height_m)
    return tf
