"""Pose statistics of a weighted particle set.

The estimate is the weighted mean of the *best cluster* (the particles near the heaviest
histogram bin), so that a multi-modal set does not report a pose between its modes. Heading
statistics are circular: mean = atan2(sum w sin, sum w cos), deviations wrapped about it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle


@dataclass(frozen=True)
class PoseStats:
    x: float
    y: float
    theta: float
    cov: np.ndarray  # [3, 3] (x, y, theta) of the best cluster
    cluster_weight: float  # fraction of the total weight in the best cluster
    std_xy_m: float  # sqrt of the largest eigenvalue of the xy covariance
    std_theta: float  # rad


def weighted_pose(particles: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (x, y, theta) and 3x3 covariance; weights need not be normalised."""
    w = weights / weights.sum()
    mx = float(w @ particles[:, 0])
    my = float(w @ particles[:, 1])
    mt = math.atan2(float(w @ np.sin(particles[:, 2])), float(w @ np.cos(particles[:, 2])))
    d = np.empty_like(particles)
    d[:, 0] = particles[:, 0] - mx
    d[:, 1] = particles[:, 1] - my
    d[:, 2] = wrap_angle(particles[:, 2] - mt)
    cov = (d * w[:, None]).T @ d
    return np.array([mx, my, mt]), cov


def pose_stats(
    particles: np.ndarray,
    weights: np.ndarray,
    cluster_xy_m: float = 0.5,
    cluster_theta: float = math.radians(20.0),
) -> PoseStats:
    """Statistics of the best cluster: particles within cluster_xy_m and cluster_theta of the
    weighted mean of the heaviest (cluster_xy_m x cluster_xy_m x cluster_theta) bin."""
    w = weights / weights.sum()
    bx = np.floor(particles[:, 0] / cluster_xy_m).astype(np.int64)
    by = np.floor(particles[:, 1] / cluster_xy_m).astype(np.int64)
    bt = np.floor((particles[:, 2] % (2 * math.pi)) / cluster_theta).astype(np.int64)
    keys = (bx * 1_000_003 + by) * 1_009 + bt
    uniq, inv = np.unique(keys, return_inverse=True)
    bin_w = np.bincount(inv, weights=w, minlength=uniq.size)
    top = inv == int(np.argmax(bin_w))
    seed_mean, cov = weighted_pose(particles[top], w[top])
    last = top
    for _ in range(2):  # re-centre the cluster on its own mean
        near = (
            np.hypot(particles[:, 0] - seed_mean[0], particles[:, 1] - seed_mean[1]) <= cluster_xy_m
        ) & (np.abs(wrap_angle(particles[:, 2] - seed_mean[2])) <= cluster_theta)
        if not near.any():
            near = top
        if np.array_equal(near, last):
            break  # the same particles: the same mean and covariance
        seed_mean, cov = weighted_pose(particles[near], w[near])
        last = near
    cw = float(w[near].sum())
    eig = np.linalg.eigvalsh(cov[:2, :2])
    return PoseStats(
        x=float(seed_mean[0]),
        y=float(seed_mean[1]),
        theta=float(seed_mean[2]),
        cov=cov,
        cluster_weight=cw,
        std_xy_m=float(math.sqrt(max(float(eig[-1]), 0.0))),
        std_theta=float(math.sqrt(max(float(cov[2, 2]), 0.0))),
    )
