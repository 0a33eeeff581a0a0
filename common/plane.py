"""Planes in point clouds: a seeded preemptive RANSAC and the least-squares refit on its
inliers (the map pipeline's floor, the obstacle watch's camera mount)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def ransac_plane(
    pts: np.ndarray,
    distance_m: float,
    iterations: int,
    rng: np.random.Generator,
    score_points: int = 4096,
    finalists: int = 16,
    accept: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> np.ndarray | None:
    """Inlier mask of the best 3-point plane hypothesis, or None if every sample is degenerate.

    Hypotheses are scored on a random subset of `score_points` points; the `finalists` best are
    counted on every point (preemptive RANSAC: the same answer as a full count, far fewer
    distance evaluations). `accept(normals [K, 3], offsets [K]) -> bool mask` keeps only
    the hypotheses a caller finds plausible (e.g. a floor under the camera).
    """
    n = len(pts)
    if n < 3:
        return None
    idx = rng.integers(0, n, size=(iterations, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    nrm = np.cross(b - a, c - a)
    norm = np.linalg.norm(nrm, axis=1)
    ok = norm > 1e-12
    if not ok.any():
        return None
    nrm = nrm[ok] / norm[ok, None]
    off = -np.einsum("ij,ij->i", nrm, a[ok])
    if accept is not None:
        keep = accept(nrm, off)
        nrm, off = nrm[keep], off[keep]
        if not len(nrm):
            return None
    sub = pts if n <= score_points else pts[rng.choice(n, score_points, replace=False)]
    score = np.zeros(len(nrm), np.int64)
    for k in range(0, len(nrm), 256):  # bounded memory: 256 hypotheses at a time
        d = sub @ nrm[k : k + 256].T + off[k : k + 256]
        score[k : k + 256] = np.count_nonzero(np.abs(d) <= distance_m, axis=0)
    top = np.argsort(-score, kind="stable")[:finalists]
    full = np.count_nonzero(np.abs(pts @ nrm[top].T + off[top]) <= distance_m, axis=0)
    best = int(top[int(np.argmax(full))])
    return np.abs(pts @ nrm[best] + off[best]) <= distance_m


def lsq_plane(inl: np.ndarray, n0: np.ndarray, d0: float = 0.0) -> tuple[np.ndarray, float]:
    """(normal, offset) of the least-squares plane n.p + offset = 0 through `inl` [N, 3]; the
    normal on the side of `n0` (RANSAC's 3-point model can be tilted: refit it on its inliers)."""
    c = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
    n = vt[2]
    if n @ n0 < 0:
        n = -n
    return n, float(-n @ c)
