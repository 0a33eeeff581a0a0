"""2D rigid transforms, the robot → map transform of obstacle points (thesis eq. 4.8–4.9), and
a pose tracker that carries the localiser's last pose forward with odometry."""

from __future__ import annotations

import math

import numpy as np

from common.geometry import wrap_angle

Pose2 = tuple[float, float, float]  # x, y, theta (m, m, rad)


def compose(a: Pose2, b: Pose2) -> Pose2:
    """a ⊕ b: pose b, given in the frame of a, expressed in a's parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap_angle(a[2] + b[2]))


def inverse(a: Pose2) -> Pose2:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(-a[2]))


def robot_to_map(xy: np.ndarray, pose: Pose2) -> np.ndarray:
    """Robot-frame points [N, 2] (x forward, y left) → map frame, for the robot at `pose`.

    This is thesis eq. 4.8–4.9 for points already in a z-up robot frame: the thesis's -90°
    about X only turns its camera cloud (floor on XZ, Z forward) into that frame, and its
    `heading - 90°` about Z is our `heading` because its forward axis is then +y, ours +x."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    p = np.asarray(xy, dtype=np.float64)
    return np.stack(
        [pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]], axis=1
    )


def thesis_obstacle_transform(robot_x: float, robot_y: float, heading: float) -> np.ndarray:
    """The literal 4x4 of eq. 4.8–4.9 for a level camera cloud (x right, y down, z forward):
    rotate -90° about X, then heading - 90° about Z, then translate by (robot_x, robot_y, 0)."""
    a = -math.pi / 2
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    b = heading - math.pi / 2
    rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
    tf = np.eye(4)
    tf[:3, :3] = rz @ rx
    tf[:3, 3] = (robot_x, robot_y, 0.0)
    return tf


class PoseTracker:
    """Map pose now = last localiser pose ⊕ (odometry since that pose arrived).

    The localiser may publish at a few Hz and lag; between its poses the odometry (≥ 10 Hz)
    moves the estimate, so the corridor turns with the robot instead of a pose behind it.

    A new odom frame (the motor gateway restarted: `seq` goes back, or the pose jumps more than
    `jump_m` between two samples) is a discontinuity, not motion: the current estimate is kept
    and carried on from the first sample of the new frame."""

    def __init__(self, jump_m: float = 1.0) -> None:
        self.jump_m = jump_m
        self._pose: Pose2 | None = None
        self._odom_at_pose: Pose2 | None = None
        self._odom: Pose2 | None = None
        self._seq = -1
        self.resets = 0

    def on_pose(self, x: float, y: float, theta: float) -> None:
        self._pose = (float(x), float(y), float(theta))
        self._odom_at_pose = self._odom

    def on_odom(self, x: float, y: float, theta: float, seq: int | None = None) -> None:
        new = (float(x), float(y), float(theta))
        old = self._odom
        reset = old is not None and (
            (seq is not None and seq < self._seq)
            or math.hypot(new[0] - old[0], new[1] - old[1]) > self.jump_m
        )
        if reset:
            self.resets += 1
            self._pose = self.current()  # the estimate at the end of the old frame
            self._odom_at_pose = new if self._pose is not None else None
        self._odom = new
        if seq is not None:
            self._seq = seq

    def current(self) -> Pose2 | None:
        if self._pose is None:
            return None
        if self._odom is None or self._odom_at_pose is None:
            return self._pose
        delta = compose(inverse(self._odom_at_pose), self._odom)
        return compose(self._pose, delta)
