"""Odometry motion model for a differential-drive robot, vectorised over particles.

Poses are (x, y, theta) in metres / radians, theta counter-clockwise from the frame's +x.
Two pieces:

- `integrate_wheels`: the thesis' dead-reckoning equations (2.2.2.1): wheel travel
  deltas (left, right) and the track width give the new pose along a circular arc.
- `OdometryNoise` + `sample_motion`: the odometry motion model of Probabilistic Robotics
  (table 5.6): the odometry pose change is split into rot1, trans, rot2, each perturbed with
  zero-mean noise whose variance grows with the motion (alpha1..alpha4), then applied to every
  particle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle


def integrate_wheels(
    pose: np.ndarray, d_left_m: np.ndarray | float, d_right_m: np.ndarray | float, track_m: float
) -> np.ndarray:
    """New pose(s) after the wheels travel (d_left_m, d_right_m); pose is [..., 3].

    dtheta = (dr - dl) / W, dd = (dr + dl) / 2, and the arc equations of thesis 2.2.2.1, with
    the straight-line limit when dtheta is ~0.
    """
    pose = np.asarray(pose, dtype=np.float64)
    dl = np.asarray(d_left_m, dtype=np.float64)
    dr = np.asarray(d_right_m, dtype=np.float64)
    dth = (dr - dl) / track_m
    dd = (dr + dl) / 2.0
    th = pose[..., 2]
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, dth)
    x_arc = dd / safe * (np.sin(th + dth) - np.sin(th))
    y_arc = dd / safe * (np.cos(th) - np.cos(th + dth))
    x_line = dd * np.cos(th + dth / 2)
    y_line = dd * np.sin(th + dth / 2)
    out = np.empty(np.broadcast_shapes(pose.shape, (*np.shape(dth), 3)))
    out[..., 0] = pose[..., 0] + np.where(small, x_line, x_arc)
    out[..., 1] = pose[..., 1] + np.where(small, y_line, y_arc)
    out[..., 2] = wrap_angle(th + dth)
    return out


@dataclass(frozen=True)
class OdometryNoise:
    """alpha1..4 of the odometry motion model (dimensionless; variances grow with motion).

    alpha1: rotation noise from rotation, alpha2: rotation noise from translation (rad²/m²),
    alpha3: translation noise from translation, alpha4: translation noise from rotation (m²/rad²).
    min_xy_m / min_theta are small floors on the per-update spread so that particles never
    collapse onto identical poses.
    """

    alpha1: float = 0.05
    alpha2: float = 0.02
    alpha3: float = 0.05
    alpha4: float = 0.005
    min_xy_m: float = 0.002
    min_theta: float = 0.002

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "alpha3", "alpha4", "min_xy_m", "min_theta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"OdometryNoise.{name} must be >= 0, got {v}")


def odometry_delta(prev: np.ndarray, cur: np.ndarray) -> tuple[float, float, float]:
    """(rot1, trans, rot2) between two odometry poses; reverse motion gives trans < 0.

    A rotation in place (trans below 1 mm) has rot1 = 0: the bearing of a tiny translation is
    noise and must not be amplified into a large rotation.
    """
    dx = float(cur[0] - prev[0])
    dy = float(cur[1] - prev[1])
    trans = math.hypot(dx, dy)
    dth = float(wrap_angle(float(cur[2] - prev[2])))
    if trans < 1e-3:
        return 0.0, trans, dth
    rot1 = float(wrap_angle(math.atan2(dy, dx) - float(prev[2])))
    if abs(rot1) > math.pi / 2:  # driving backwards
        rot1 = float(wrap_angle(rot1 - math.pi))
        trans = -trans
    rot2 = float(wrap_angle(dth - rot1))
    return rot1, trans, rot2


def sample_motion(
    particles: np.ndarray,
    delta: tuple[float, float, float],
    noise: OdometryNoise,
    rng: np.random.Generator,
) -> None:
    """Move particles [N, 3] in place by the odometry change `delta` = (rot1, trans, rot2)."""
    rot1, trans, rot2 = delta
    n = particles.shape[0]
    if n == 0:
        return
    t2 = trans * trans
    sd_r1 = math.sqrt(noise.alpha1 * rot1 * rot1 + noise.alpha2 * t2) + noise.min_theta
    sd_t = math.sqrt(noise.alpha3 * t2 + noise.alpha4 * (rot1 * rot1 + rot2 * rot2))
    sd_t += noise.min_xy_m
    sd_r2 = math.sqrt(noise.alpha1 * rot2 * rot2 + noise.alpha2 * t2) + noise.min_theta
    r1 = rot1 + rng.normal(0.0, sd_r1, n)
    tr = trans + rng.normal(0.0, sd_t, n)
    r2 = rot2 + rng.normal(0.0, sd_r2, n)
    th = particles[:, 2] + r1
    particles[:, 0] += tr * np.cos(th)
    particles[:, 1] += tr * np.sin(th)
    particles[:, 2] = wrap_angle(th + r2)
