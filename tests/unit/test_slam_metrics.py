"""SLAM trajectory metrics: ATE is blind to a rigid move of the whole trajectory and sees a
distortion; RPE over a window sees a per-metre error as that error times the window; the
overlay finds a map's walls on a reference map after the trajectory alignment."""

from __future__ import annotations

import math

import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap
from evaluation.slam.metrics import align_se2, ate_rms, rpe, trajectory_errors
from evaluation.slam.overlay import overlay_distances


def _path(n: int = 400) -> np.ndarray:
    s = np.linspace(0.0, 40.0, n)  # 40 m along a wavy line
    x, y = s, 2.0 * np.sin(s / 5.0)
    th = np.arctan2(np.gradient(y), np.gradient(x))
    return np.column_stack([x, y, th])


def _moved(p: np.ndarray, rot: float, tx: float, ty: float) -> np.ndarray:
    c, s = math.cos(rot), math.sin(rot)
    return np.column_stack(
        [c * p[:, 0] - s * p[:, 1] + tx, s * p[:, 0] + c * p[:, 1] + ty, p[:, 2] + rot]
    )


def test_ate_ignores_a_rigid_move_and_sees_noise() -> None:
    ref = _path()
    est = _moved(ref, 0.7, 3.0, -2.0)
    rot, _ = align_se2(est, ref)
    assert abs(math.remainder(rot + 0.7, math.tau)) < 1e-9
    assert ate_rms(est, ref) < 1e-9
    rng = np.random.default_rng(0)
    noisy = est.copy()
    noisy[:, :2] += rng.normal(0.0, 0.1, (len(est), 2))
    assert 0.12 < ate_rms(noisy, ref) < 0.16  # sqrt(2) * 0.1 per point, a little less fitted


def test_rpe_scales_with_the_window() -> None:
    ref = _path()
    est = ref.copy()
    est[:, :2] = ref[0, :2] + (ref[:, :2] - ref[0, :2]) * 1.01  # 1 % too long everywhere
    est = _moved(est, 0.3, 1.0, 1.0)  # frame does not matter
    r1, r10 = rpe(est, ref, 1.0), rpe(est, ref, 10.0)
    assert abs(r1["trans_mean_m"] - 0.01) < 0.002
    assert abs(r10["trans_mean_m"] - 0.1) < 0.01
    assert r10["rot_mean_deg"] < 0.01
    e = trajectory_errors(est, ref)
    assert e["rpe_1m"] == r1 and e["ate_rms_m"] > 0.05


def test_overlay_finds_walls_after_alignment() -> None:
    occ = np.full((100, 100), FREE, np.int8)
    occ[20, 10:90] = OCCUPIED
    occ[10:90, 70] = OCCUPIED
    ref = GridMap(occ, 0.05, (0.0, 0.0))
    # the same walls in a SLAM frame turned by 90° and shifted, as its trajectory is
    iy, ix = np.nonzero(occ == OCCUPIED)
    walls = np.column_stack([(ix + 0.5) * 0.05, (iy + 0.5) * 0.05, np.zeros(ix.size)])
    w = _moved(walls, math.pi / 2, -5.0, 0.0)
    s_occ = np.full((120, 120), FREE, np.int8)
    s_occ[((w[:, 1] + 0.5) / 0.05).astype(int), ((w[:, 0] + 10.5) / 0.05).astype(int)] = OCCUPIED
    slam = GridMap(s_occ, 0.05, (-10.5, -0.5))
    traj = np.array([[1.0, 1.0, 0.0], [3.0, 1.5, 0.0], [4.0, 4.0, 0.0]])
    est = _moved(traj, math.pi / 2, -5.0, 0.0)
    rot, t = align_se2(est, traj)
    d = overlay_distances(slam, rot, t, ref)
    assert np.mean(d <= 0.05) > 0.98
    assert np.mean(overlay_distances(slam, 0.0, np.zeros(2), ref) <= 0.05) < 0.2
