"""Scan-fit proposal: where on the map does a sweep of range readings fit?

The Kinect's virtual laser sees only 57°, so one scan says little about where the robot is. A
turn in place gives 360°: `Sweep` keeps the end points of recent scans in the odometry frame
(odometry is good over a turn) and re-expresses them in the current robot frame.

`propose` then scores candidate poses over the whole navigable area with a likelihood field
(coarse-to-fine: a broad field on a lattice of positions x headings, then a sharp field around
the best few thousand) and draws particles where the sweep fits. This is the proposal for
global localisation and for recovery after the robot was lost (kidnapped).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from services.localiser.beams import Beams
from services.localiser.field import LikelihoodField


@dataclass
class _SweepScan:
    odom: np.ndarray  # robot pose (odom frame) when the scan was taken
    px: np.ndarray  # end points, odom frame
    py: np.ndarray
    fov_lo: float  # beam angle span of the scan, robot frame
    fov_hi: float
    anchor: np.ndarray  # the pose of the first scan this one replaced (or its own)


class Sweep:
    """End points of recent scans, bounded by total rotation and travel. A scan taken where the
    last one was (within `same_pose_m` / `same_pose_rad`) replaces it: a robot standing still
    keeps one scan, not one per frame (the cost of `coverage` grows with the scans kept)."""

    def __init__(
        self,
        max_rotation: float = 2.5 * math.pi,
        max_travel_m: float = 2.0,
        same_pose_m: float = 0.005,
        same_pose_rad: float = math.radians(0.5),
    ) -> None:
        self.max_rotation = max_rotation
        self.max_travel_m = max_travel_m
        self.same_pose_m = same_pose_m
        self.same_pose_rad = same_pose_rad
        self._scans: deque[_SweepScan] = deque()
        self._rot = 0.0  # total rotation and travel between consecutive kept scans
        self._travel = 0.0

    def clear(self) -> None:
        self._scans.clear()
        self._rot = self._travel = 0.0

    def __len__(self) -> int:
        return len(self._scans)

    def add(self, odom: np.ndarray, beams: Beams, fov: tuple[float, float]) -> None:
        c, s = math.cos(odom[2]), math.sin(odom[2])
        px = odom[0] + c * beams.bx - s * beams.by
        py = odom[1] + s * beams.bx + c * beams.by
        pose = np.array(odom, float)
        scan = _SweepScan(pose, px, py, fov[0], fov[1], anchor=pose)
        if self._scans:
            # within the tolerance of where the last scan's run of replacements began (so a
            # slow turn still adds a scan every `same_pose_rad`)
            rot, travel = _step(self._scans[-1].anchor, pose)
            if travel <= self.same_pose_m and rot <= self.same_pose_rad:
                scan.anchor = self._scans[-1].anchor
                self._pop_last()
        if self._scans:
            rot, travel = _step(self._scans[-1].odom, pose)
            self._rot += rot
            self._travel += travel
        self._scans.append(scan)
        self._trim()

    def _pop_last(self) -> None:
        last = self._scans.pop()
        if self._scans:
            rot, travel = _step(self._scans[-1].odom, last.odom)
            self._rot -= rot
            self._travel -= travel

    def _trim(self) -> None:
        while len(self._scans) > 1 and (
            self._rot > self.max_rotation or self._travel > self.max_travel_m
        ):
            first = self._scans.popleft()
            rot, travel = _step(first.odom, self._scans[0].odom)
            self._rot -= rot
            self._travel -= travel
        if len(self._scans) == 1:
            self._rot = self._travel = 0.0  # no rounding residue

    def travel_m(self) -> float:
        return max(0.0, self._travel)

    def coverage(self, odom: np.ndarray, bins: int = 72) -> float:
        """Fraction of directions around the robot that some scan in the sweep looked at."""
        if not self._scans:
            return 0.0
        width = 2 * math.pi / bins
        th = np.array([sc.odom[2] for sc in self._scans]) - odom[2]
        lo = np.array([sc.fov_lo for sc in self._scans]) + th
        hi = np.array([sc.fov_hi for sc in self._scans]) + th
        first = np.floor(lo / width).astype(np.int64)
        count = np.minimum(np.floor(hi / width).astype(np.int64) - first + 1, bins)
        offs = np.arange(int(count.max()))
        cells = (first[:, None] + offs[None, :])[offs[None, :] < count[:, None]] % bins
        seen = np.zeros(bins, bool)
        seen[cells] = True
        return float(seen.mean())

    def points(
        self, odom: np.ndarray, max_points: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Up to max_points end points in the current robot frame, spread evenly over bearing
        (at most one per bearing bin, chosen at random) so no direction dominates."""
        if not self._scans:
            return np.empty(0), np.empty(0)
        px = np.concatenate([s.px for s in self._scans]) - odom[0]
        py = np.concatenate([s.py for s in self._scans]) - odom[1]
        c, s = math.cos(-odom[2]), math.sin(-odom[2])
        rx = c * px - s * py
        ry = s * px + c * py
        if rx.size <= max_points:
            return rx, ry
        b = ((np.arctan2(ry, rx) % (2 * math.pi)) / (2 * math.pi) * max_points).astype(int)
        b = np.minimum(b, max_points - 1)
        order = rng.permutation(rx.size)
        _, first = np.unique(b[order], return_index=True)
        pick = order[first]
        return rx[pick], ry[pick]


def _step(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Rotation (rad) and travel (m) from odometry pose a to b."""
    return abs(float(wrap_angle(float(b[2] - a[2])))), math.hypot(b[0] - a[0], b[1] - a[1])


@dataclass(frozen=True)
class SearchConfig:
    """Candidate lattice of the scan-fit search and how sharply the proposal follows the fit."""

    stride_m: float = 0.25
    heading_step: float = math.radians(10.0)
    max_positions: int = 12_000
    top: int = 2_000
    temperature: float = 8.0  # proposal ∝ exp(loglik * temperature / points)


def propose(
    coarse: LikelihoodField,
    fine: LikelihoodField,
    navigable: np.ndarray,
    rx: np.ndarray,
    ry: np.ndarray,
    n_out: int,
    rng: np.random.Generator,
    cfg: SearchConfig | None = None,
) -> tuple[np.ndarray, float]:
    """Particles [n_out, 3] drawn where the points (rx, ry) (robot frame) fit the map.

    Also returns the best candidate's mean log p per point under `fine` (how well it fits).
    """
    cfg = cfg or SearchConfig()
    grid = fine.grid
    res = grid.resolution_m
    iy, ix = np.nonzero(navigable)
    if iy.size == 0:
        raise ValueError("scan-fit search: the map has no navigable cell")
    m = rx.size
    if m == 0:
        raise ValueError("scan-fit search: no range readings to fit")
    s = max(1, round(cfg.stride_m / res))
    keep = ((iy % s) == rng.integers(s)) & ((ix % s) == rng.integers(s))
    if keep.sum() < 50:
        keep[:] = True
    iy, ix = iy[keep], ix[keep]
    if iy.size > cfg.max_positions:
        pick = rng.choice(iy.size, cfg.max_positions, replace=False)
        iy, ix = iy[pick], ix[pick]
    pos_x = grid.origin_xy_m[0] + (ix + 0.5) * res
    pos_y = grid.origin_xy_m[1] + (iy + 0.5) * res
    step_xy = s * res
    heads = np.arange(0.0, 2 * math.pi, cfg.heading_step) + rng.uniform(0, cfg.heading_step)
    scores = np.empty((heads.size, pos_x.size), np.float64)
    for k, th in enumerate(heads):
        c, sn = math.cos(th), math.sin(th)
        ex = pos_x[:, None] + (c * rx - sn * ry)[None, :]
        ey = pos_y[:, None] + (sn * rx + c * ry)[None, :]
        scores[k] = coarse.log_prob(ex, ey).sum(axis=1, dtype=np.float64)
    top = min(cfg.top, scores.size)
    flat = np.argpartition(scores.ravel(), scores.size - top)[scores.size - top :]
    hk, pk = np.unravel_index(flat, scores.shape)
    base = np.stack([pos_x[pk], pos_y[pk], heads[hk]], axis=1)
    # refine: a 3 x 3 x 3 neighbourhood of each coarse winner, scored on the sharp field
    o = np.array([-1.0, 0.0, 1.0]) / 3
    dx, dy, dt = np.meshgrid(o * step_xy, o * step_xy, o * cfg.heading_step, indexing="ij")
    offs = np.stack([dx.ravel(), dy.ravel(), dt.ravel()], axis=1)
    cand = (base[:, None, :] + offs[None, :, :]).reshape(-1, 3)
    ll = fine.scan_log_likelihood(cand, rx, ry)
    w = np.exp((ll - ll.max()) * cfg.temperature / m)
    w /= w.sum()
    pick = rng.choice(cand.shape[0], size=n_out, p=w)
    out = cand[pick].copy()
    out[:, 0] += rng.uniform(-step_xy / 6, step_xy / 6, n_out)
    out[:, 1] += rng.uniform(-step_xy / 6, step_xy / 6, n_out)
    out[:, 2] = wrap_angle(
        out[:, 2] + rng.uniform(-cfg.heading_step / 6, cfg.heading_step / 6, n_out)
    )
    return out, float(ll.max() / m)
