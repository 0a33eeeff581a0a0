"""The thesis' particle filter (section 4.2), kept for comparison with `mcl`.

Procedure, one loop:
1. the robot measures the first obstacle straight ahead within a 6 cm band, then turns 60°,
   six times (so it ends at its starting heading);
2. every particle gets the same six ranges from the map (ray-cast, same band);
3. weight = product over the six headings of the Gaussian of eq. 4.1,
   exp(-(mu - x)² / 2 sigma²) / sqrt(2 pi sigma²), mu = particle range, x = robot range;
4. if one particle (or a tight cluster around the best one) holds > 80 % of the weight, its
   pose is the answer; otherwise resample, the robot drives 30 cm, the particles move the same
   distance, and the loop repeats.

The robot is any object with `turn(angle_rad)`, `measure() -> metres (inf: nothing)` and
`move(distance_m) -> metres driven per odometry`: `raysim.SimRobot` or a real driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from common.geometry import wrap_angle
from common.gridmap import GridMap
from common.messages import PoseEstimate
from evaluation.localiser.raysim import first_obstacle_in_band
from services.localiser.sampling import low_variance_indices


class ThesisRobot(Protocol):
    def turn(self, angle: float) -> None: ...
    def measure(self) -> float: ...
    def move(self, distance_m: float) -> float: ...


@dataclass(frozen=True)
class ThesisConfig:
    particles: int = 3_000
    zone: tuple[float, float, float, float] | None = None  # start zone x0, y0, x1, y1 (m)
    headings: int = 6
    band_m: float = 0.06
    sigma_m: float = 0.1  # sensor noise of eq. 4.1
    max_range_m: float = 5.5  # "nothing" and far readings are compared at this range
    accept_weight: float = 0.8
    cluster_xy_m: float = 0.1  # a "tight cluster" around the best particle
    cluster_theta: float = math.radians(5.0)
    move_m: float = 0.3
    max_loops: int = 10
    jitter_xy_m: float = 0.02  # after resampling, so copies do not stay identical
    jitter_theta: float = math.radians(2.0)
    move_sd_m: float = 0.02
    robot_radius_m: float = 0.27


@dataclass
class ThesisResult:
    accepted: bool
    x: float
    y: float
    theta: float
    weight: float  # weight of the accepted particle / cluster
    loops: int
    history: list[float] = field(default_factory=list)  # best weight per loop

    def estimate(self, stamp_ns: int = 0) -> PoseEstimate:
        """As a PoseEstimate (mode "thesis")."""
        sd = 0.1 if self.accepted else 10.0
        return {
            "stamp_ns": int(stamp_ns),
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "cov": [sd * sd, 0.0, 0.0, 0.0, sd * sd, 0.0, 0.0, 0.0, (sd * 2) ** 2],
            "converged": self.accepted,
            "confidence": float(self.weight) if self.accepted else 0.0,
            "particles": 0,
            "mode": "thesis",
        }


def zone_particles(grid: GridMap, cfg: ThesisConfig, rng: np.random.Generator) -> np.ndarray:
    """Particles uniform over the navigable cells of the start zone (or the whole map)."""
    nav = grid.navigable(cfg.robot_radius_m)
    iy, ix = np.nonzero(nav)
    x = grid.origin_xy_m[0] + (ix + 0.5) * grid.resolution_m
    y = grid.origin_xy_m[1] + (iy + 0.5) * grid.resolution_m
    if cfg.zone is not None:
        x0, y0, x1, y1 = cfg.zone
        keep = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        if not keep.any():
            raise ValueError(f"thesis filter: start zone {cfg.zone} holds no navigable cell")
        x, y = x[keep], y[keep]
    pick = rng.integers(0, x.size, cfg.particles)
    res = grid.resolution_m
    p = np.empty((cfg.particles, 3))
    p[:, 0] = x[pick] + rng.uniform(-res / 2, res / 2, cfg.particles)
    p[:, 1] = y[pick] + rng.uniform(-res / 2, res / 2, cfg.particles)
    p[:, 2] = rng.uniform(-math.pi, math.pi, cfg.particles)
    return p


def gaussian_eq41(mu: np.ndarray, x: np.ndarray, sigma: float) -> np.ndarray:
    """Thesis eq. 4.1: the 1-D Gaussian of robot range x about particle range mu."""
    return np.exp(-((mu - x) ** 2) / (2 * sigma * sigma)) / math.sqrt(2 * math.pi * sigma * sigma)


def particle_ranges(grid: GridMap, particles: np.ndarray, cfg: ThesisConfig) -> np.ndarray:
    """[N, headings] map ranges (capped at max_range_m) from each particle at its headings."""
    k = np.arange(cfg.headings) * (2 * math.pi / cfg.headings)
    poses = np.repeat(particles[:, None, :], cfg.headings, axis=1)
    poses[..., 2] = poses[..., 2] + k[None, :]
    r = first_obstacle_in_band(
        grid, poses, band_m=cfg.band_m, max_range_m=cfg.max_range_m, step_m=grid.resolution_m / 2
    )
    return np.minimum(r, cfg.max_range_m)


def thesis_weights(p_ranges: np.ndarray, robot_ranges: np.ndarray, cfg: ThesisConfig) -> np.ndarray:
    """Normalised weights: product of eq. 4.1 over headings (computed in logs)."""
    z = np.minimum(np.asarray(robot_ranges, dtype=np.float64), cfg.max_range_m)
    logw = (-((p_ranges - z[None, :]) ** 2) / (2 * cfg.sigma_m**2)).sum(axis=1)
    w = np.exp(logw - logw.max())
    return w / w.sum()


def run_thesis_localisation(
    grid: GridMap, robot: ThesisRobot, cfg: ThesisConfig | None = None, seed: int = 0
) -> ThesisResult:
    cfg = cfg or ThesisConfig()
    rng = np.random.default_rng(seed)
    particles = zone_particles(grid, cfg, rng)
    history: list[float] = []
    step = 2 * math.pi / cfg.headings
    best = np.zeros(3)
    best_w = 0.0
    for loop in range(1, cfg.max_loops + 1):
        z = np.empty(cfg.headings)
        for k in range(cfg.headings):
            z[k] = robot.measure()
            robot.turn(step)
        w = thesis_weights(particle_ranges(grid, particles, cfg), z, cfg)
        i = int(np.argmax(w))
        best = particles[i].copy()
        near = (
            np.hypot(particles[:, 0] - best[0], particles[:, 1] - best[1]) <= cfg.cluster_xy_m
        ) & (np.abs(wrap_angle(particles[:, 2] - best[2])) <= cfg.cluster_theta)
        best_w = float(w[near].sum())
        history.append(best_w)
        if best_w > cfg.accept_weight:
            ww = w[near] / w[near].sum()
            mx, my = float(ww @ particles[near, 0]), float(ww @ particles[near, 1])
            mt = math.atan2(
                float(ww @ np.sin(particles[near, 2])), float(ww @ np.cos(particles[near, 2]))
            )
            return ThesisResult(True, mx, my, mt, best_w, loop, history)
        idx = low_variance_indices(w, cfg.particles, rng)
        particles = particles[idx]
        particles[:, 0] += rng.normal(0, cfg.jitter_xy_m, cfg.particles)
        particles[:, 1] += rng.normal(0, cfg.jitter_xy_m, cfg.particles)
        particles[:, 2] = wrap_angle(
            particles[:, 2] + rng.normal(0, cfg.jitter_theta, cfg.particles)
        )
        d = robot.move(cfg.move_m)
        dd = d + rng.normal(0, cfg.move_sd_m, cfg.particles)
        particles[:, 0] += dd * np.cos(particles[:, 2])
        particles[:, 1] += dd * np.sin(particles[:, 2])
    return ThesisResult(
        False, float(best[0]), float(best[1]), float(best[2]), best_w, cfg.max_loops, history
    )
