"""The camera's mount (height above the floor, pitch, roll) measured from the floor in one frame.

Camera optical frame: x right, y down, z forward. The watch's mount pitches the camera down by
`pitch` about the robot's left axis; roll turns the pitched camera about the robot's forward
axis, positive lifting its left side. The floor's upward normal in the camera frame is then
    n = (-sin roll, -cos roll cos pitch, -cos roll sin pitch)
and the height is the camera's distance to the plane. The plane is found by a seeded RANSAC
over the frame's pixels, keeping planes the camera can stand above (pitch -30..90 deg, roll
within 30 deg, 5 cm or more below the camera), then refined by least squares on its inliers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.plane import lsq_plane, ransac_plane
from services.obstacle_watch.points import Floor


class NoFloor(ValueError):
    """No plane in the frame can be the floor under the camera; the message says why."""


@dataclass(frozen=True)
class Mount:
    height_m: float  # camera above the floor, along the floor's normal
    pitch_deg: float  # positive looking down
    roll_deg: float = 0.0  # positive: the camera's left side up
    points: int = 0  # floor points the estimate rests on (0: given, not measured)
    residual_m: float = 0.0  # RMS distance of those points to the plane

    def floor(self) -> Floor:
        """The floor z = a x + b y + c as the watch, which has no roll, sees it from this mount
        (the robot frame turned with the camera's roll): a sideways slope of -tan(roll)."""
        r = math.radians(self.roll_deg)
        return (0.0, -math.tan(r), self.height_m * (1.0 - 1.0 / math.cos(r)))


def camera_points(
    depth_mm: np.ndarray, fx: float, fy: float, cx: float, cy: float, stride: int = 4
) -> np.ndarray:
    """float64 [N, 3] camera-frame points (m) of every `stride`-th pixel with a return."""
    v, u = np.mgrid[0 : depth_mm.shape[0] : stride, 0 : depth_mm.shape[1] : stride]
    z = depth_mm[::stride, ::stride].astype(np.float64) * 0.001
    ok = z > 0
    z, u, v = z[ok], u[ok], v[ok]
    return np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=1)


def _mount_of(n: np.ndarray, d: float) -> tuple[float, float, float]:
    """(height_m, pitch_deg, roll_deg) of the upward unit normal n at distance d."""
    roll = math.asin(max(-1.0, min(1.0, -float(n[0]))))
    pitch = math.atan2(-float(n[2]), -float(n[1]))
    return d, math.degrees(pitch), math.degrees(roll)


def _plausible(normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Which planes n.p + d = 0 could be the floor under a mounted camera (either side)."""
    up = np.where(offsets[:, None] < 0, -normals, normals)  # the normal on the camera's side
    h = np.abs(offsets)
    roll = np.degrees(np.arcsin(np.clip(-up[:, 0], -1.0, 1.0)))
    pitch = np.degrees(np.arctan2(-up[:, 2], -up[:, 1]))
    return (h >= 0.05) & (pitch >= -30.0) & (pitch <= 90.0) & (np.abs(roll) <= 30.0)


def fit_mount(
    pts: np.ndarray,
    seed: int = 0,
    iterations: int = 300,
    threshold_m: float = 0.02,
    min_points: int = 500,
) -> Mount:
    """The mount from camera-frame points `pts` [N, 3]; raises NoFloor when no plausible plane
    holds `min_points` points and 10 % of the frame."""
    n_pts = len(pts)
    need = max(min_points, n_pts // 10)
    if n_pts < need or n_pts < 3:
        raise NoFloor(f"only {n_pts} pixels with depth, {need} needed for a floor")
    inl_mask = ransac_plane(
        pts, threshold_m, iterations, np.random.default_rng(seed), accept=_plausible
    )
    best_count = 0 if inl_mask is None else int(np.count_nonzero(inl_mask))
    if inl_mask is None or best_count < need:
        why = f"best plane holds {best_count} points" if best_count else "no plane found"
        raise NoFloor(f"no floor under the camera: {why}, {need} needed")
    inl = pts[inl_mask]
    n, d = lsq_plane(inl, -inl.mean(axis=0))  # the normal on the camera's (the origin's) side
    res = float(np.sqrt(np.mean(np.square(inl @ n + d))))
    h, pitch, roll = _mount_of(n, d)
    return Mount(h, pitch, roll, len(inl), res)
