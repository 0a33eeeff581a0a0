"""Resampling and adaptive particle count (KLD sampling, Fox 2003; Probabilistic Robotics 8.3.7).

Weights are normalised to sum 1 everywhere in this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class KldConfig:
    """KLD sampling: with probability 1 - delta the sample-based posterior is within `epsilon`
    (KL divergence) of the true one, measured on a histogram of bins of `bin_xy_m` x `bin_xy_m`
    x `bin_theta` (rad). The count is clamped to [min_particles, max_particles]."""

    epsilon: float = 0.05
    z_quantile: float = 2.326  # upper 1 - delta quantile of N(0, 1), delta = 0.01
    bin_xy_m: float = 0.25
    bin_theta: float = math.radians(10.0)
    min_particles: int = 200
    max_particles: int = 20_000

    def __post_init__(self) -> None:
        if not (0 < self.min_particles <= self.max_particles):
            raise ValueError(
                f"KldConfig: need 0 < min_particles ({self.min_particles}) <= "
                f"max_particles ({self.max_particles})"
            )
        if not (self.epsilon > 0 and self.bin_xy_m > 0 and self.bin_theta > 0):
            raise ValueError("KldConfig: epsilon, bin_xy_m and bin_theta must be > 0")


def kld_bound(k: int | np.ndarray, epsilon: float, z: float) -> np.ndarray:
    """Particles needed for k occupied bins (Wilson-Hilferty chi-square approximation)."""
    k = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    a = 2.0 / (9.0 * km1)
    n = km1 / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k <= 1, 1.0, np.ceil(n))


def bin_keys(particles: np.ndarray, cfg: KldConfig) -> np.ndarray:
    """One int64 key per particle naming its (x, y, theta) histogram bin."""
    bx = np.floor(particles[:, 0] / cfg.bin_xy_m).astype(np.int64)
    by = np.floor(particles[:, 1] / cfg.bin_xy_m).astype(np.int64)
    bt = np.floor((particles[:, 2] % (2 * math.pi)) / cfg.bin_theta).astype(np.int64)
    return (bx * 1_000_003 + by) * 1_009 + bt


def kld_count(
    particles: np.ndarray, weights: np.ndarray, cfg: KldConfig, rng: np.random.Generator
) -> int:
    """Number of particles KLD sampling would draw from this weighted set.

    Draws up to max_particles i.i.d. from the weights, counts distinct bins k(m) among the first
    m draws, and returns the first m >= min_particles with m >= bound(k(m)), or max_particles.
    """
    # the draws of rng.choice(size=max_particles, p=weights), made only as far as needed: k(m)
    # for m <= L depends only on the first L draws, and a tracking filter's answer is near
    # min_particles, so a short prefix settles it (all max_particles only when needed)
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    u = rng.random(cfg.max_particles)
    length = min(cfg.max_particles, max(1024, 4 * cfg.min_particles))
    while True:
        draws = np.searchsorted(cdf, u[:length], side="right")
        keys = bin_keys(particles[draws], cfg)
        _, first = np.unique(keys, return_index=True)
        new_bin = np.zeros(length, np.int64)
        new_bin[first] = 1
        k = np.cumsum(new_bin)  # distinct bins among draws[:m+1]
        m = np.arange(1, length + 1)
        bound = kld_bound(k, cfg.epsilon, cfg.z_quantile)
        ok = np.flatnonzero((m >= bound) & (m >= cfg.min_particles))
        if ok.size or length == cfg.max_particles:
            break
        length = min(cfg.max_particles, 4 * length)
    n = int(m[ok[0]]) if ok.size else cfg.max_particles
    return int(min(max(n, cfg.min_particles), cfg.max_particles))


def low_variance_indices(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Systematic (low-variance) resampling: n indices, one random offset, spacing 1/n."""
    cdf = np.cumsum(weights)
    cdf[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, u, side="right"), weights.size - 1)


def effective_sample_size(weights: np.ndarray) -> float:
    """1 / sum(w²) for normalised weights: N for uniform weights, 1 for a single survivor."""
    return float(1.0 / np.sum(weights * weights))


def normalise_log(logw: np.ndarray) -> np.ndarray:
    """Normalised weights from log-weights, without overflow."""
    w = np.exp(logw - np.max(logw))
    return w / w.sum()
