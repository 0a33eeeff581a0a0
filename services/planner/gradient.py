"""The gradient-descent path smoother of thesis 2.2.3.1, kept for comparison with line of sight.

Each interior point q_i is pulled towards its original position p_i (weight A, `data_weight`)
and towards the midpoint of its neighbours (weight B, `smooth_weight`):

    q_i += A (p_i - q_i) + B (q_{i-1} + q_{i+1} - 2 q_i)

until no point moves more than `tolerance` in one sweep. End points stay fixed. The result is
a curve through many points; the thesis found it can pull points into non-navigable cells, so the
planner checks it against the map afterwards (`planner.plan`).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def gradient_smooth(
    pts: np.ndarray,
    data_weight: float,
    smooth_weight: float,
    tolerance: float,
    max_iterations: int,
) -> tuple[np.ndarray, int]:
    """Smoothed copy of `pts` (float [n, 2], any unit) and the number of sweeps done.

    Points are updated in place along the path within a sweep (Gauss-Seidel), as in the thesis.
    """
    q = pts.copy()
    n = pts.shape[0]
    sweeps = 0
    for _ in range(max_iterations):
        sweeps += 1
        change = 0.0
        for i in range(1, n - 1):
            for d in range(2):
                old = q[i, d]
                q[i, d] += data_weight * (pts[i, d] - q[i, d]) + smooth_weight * (
                    q[i - 1, d] + q[i + 1, d] - 2.0 * q[i, d]
                )
                change = max(change, abs(q[i, d] - old))
        if change < tolerance:
            break
    return q, sweeps
