"""Trajectory error of a SLAM run against reference poses.

- ATE: RMS of the position error after the SE(2) alignment (rotation + translation, no scale)
  that minimises it (the 2-D Umeyama / Kabsch solution).
- RPE (Kümmerle et al. 2009, "On measuring the accuracy of SLAM algorithms"): for every pose i,
  the relation to the first pose j at least `window_m` further along the reference path; the
  error is the estimated relation against the reference one (est_i^-1 est_j vs ref_i^-1 ref_j),
  translation in m and rotation in degrees, as mean and RMS over all relations. No alignment is
  needed: relations do not depend on the frame.
Poses are rows of x m, y m, theta rad, one per scan, the same rows in both arrays.
"""

from __future__ import annotations

import math

import numpy as np


def align_se2(est: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
    """(rotation rad, translation [2]) taking est positions onto ref positions best."""
    a, b = np.asarray(est)[:, :2], np.asarray(ref)[:, :2]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    rot = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(rot), math.sin(rot)
    r = np.array([[c, -s], [s, c]])
    return rot, cb - r @ ca


def aligned(est: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """`est` poses moved by the alignment onto `ref`."""
    rot, t = align_se2(est, ref)
    c, s = math.cos(rot), math.sin(rot)
    e = np.asarray(est, dtype=np.float64)
    out = np.empty_like(e)
    out[:, 0] = c * e[:, 0] - s * e[:, 1] + t[0]
    out[:, 1] = s * e[:, 0] + c * e[:, 1] + t[1]
    out[:, 2] = e[:, 2] + rot
    return out


def ate_rms(est: np.ndarray, ref: np.ndarray) -> float:
    """Absolute trajectory error (m, RMS) after SE(2) alignment."""
    d = aligned(est, ref)[:, :2] - np.asarray(ref)[:, :2]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _relations(p: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """p_i^-1 p_j for index arrays i, j: rows dx, dy, dtheta in frame i."""
    dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
    c, s = np.cos(p[i, 2]), np.sin(p[i, 2])
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, p[j, 2] - p[i, 2]])


def rpe(est: np.ndarray, ref: np.ndarray, window_m: float) -> dict[str, float]:
    """Relative error over `window_m` of reference path: trans_mean_m, trans_rms_m,
    rot_mean_deg, rot_rms_deg and the number of relations."""
    est, ref = np.asarray(est, dtype=np.float64), np.asarray(ref, dtype=np.float64)
    step = np.hypot(np.diff(ref[:, 0]), np.diff(ref[:, 1]))
    travel = np.concatenate([[0.0], np.cumsum(step)])
    j = np.searchsorted(travel, travel + window_m)
    i = np.nonzero(j < len(ref))[0]
    j = j[i]
    if i.size == 0:
        return {"relations": 0.0}
    de, dr = _relations(est, i, j), _relations(ref, i, j)
    # the error relation dr^-1 de: its translation and angle
    c, s = np.cos(dr[:, 2]), np.sin(dr[:, 2])
    ex = c * (de[:, 0] - dr[:, 0]) + s * (de[:, 1] - dr[:, 1])
    ey = -s * (de[:, 0] - dr[:, 0]) + c * (de[:, 1] - dr[:, 1])
    et = np.hypot(ex, ey)
    er = np.degrees(np.abs(np.remainder(de[:, 2] - dr[:, 2] + math.pi, 2 * math.pi) - math.pi))
    return {
        "relations": float(i.size),
        "trans_mean_m": float(et.mean()),
        "trans_rms_m": float(np.sqrt(np.mean(et**2))),
        "rot_mean_deg": float(er.mean()),
        "rot_rms_deg": float(np.sqrt(np.mean(er**2))),
    }


def trajectory_errors(est: np.ndarray, ref: np.ndarray) -> dict[str, object]:
    """ATE and RPE over 1 m and 10 m of one trajectory against the reference."""
    if len(est) != len(ref) or len(est) < 2:
        raise ValueError(f"need matching trajectories of 2+ poses, got {len(est)} and {len(ref)}")
    return {
        "ate_rms_m": ate_rms(est, ref),
        "rpe_1m": rpe(est, ref, 1.0),
        "rpe_10m": rpe(est, ref, 10.0),
    }
