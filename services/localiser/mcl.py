"""Monte Carlo localisation with KLD sampling, augmented-MCL lost detection and scan-fit recovery.

Frames: particles and estimates are in the map frame; odometry poses in the odom frame; scan
beams in the robot frame (see `scan`).

Modes (PoseEstimate.mode):
- "global": no pose known. Scans are gathered into a sweep (the robot turns in place once);
  when the sweep covers enough directions, or the robot has driven `sweep_travel_m`, the
  scan-fit search (`scanfit.propose`) draws particles where the sweep fits, then ordinary MCL
  runs until the estimate converges.
- "hint": started from a pose hint with a spread; plain MCL until converged.
- "tracking": converged and fitting; KLD keeps the set small.
- "lost": the fit fell (per-beam likelihood of the estimate, and w_fast/w_slow of augmented
  MCL) for several updates. A fresh sweep is gathered and the scan-fit search replaces most
  particles; back to "tracking" once converged again.

Converged means: best cluster holds >= converge_cluster of the weight, its position spread
(largest std) <= converge_std_xy_m, heading std <= converge_std_theta, and the scan fit at the
estimate is at least converge_fit. It is reported, never assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.geometry import wrap_angle
from common.gridmap import GridMap
from common.messages import PoseEstimate, PoseEstimateMode, RangeScan
from services.localiser.beams import Beams, beams_from_scan
from services.localiser.estimate import PoseStats, pose_stats
from services.localiser.field import LikelihoodField
from services.localiser.motion import OdometryNoise, odometry_delta, sample_motion
from services.localiser.sampling import (
    KldConfig,
    effective_sample_size,
    kld_count,
    low_variance_indices,
    normalise_log,
)
from services.localiser.scanfit import SearchConfig, Sweep, propose


@dataclass(frozen=True)
class LocaliserConfig:
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    kld: KldConfig = field(default_factory=KldConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    sigma_hit_m: float = 0.08
    coarse_sigma_m: float = 0.3
    z_hit: float = 0.9
    z_rand: float = 0.1
    max_range_m: float = 5.5
    max_dist_m: float = 2.0
    unknown_edges: bool = True
    # the likelihood field's zero this many cells inside the occupied region: a wall crosses its
    # boundary cells, on average, in their middle (field.py)
    surface_inset_frac: float = 0.5
    max_beams: int = 30  # beams per scan in the measurement update
    beam_gamma: float = 0.5  # exponent on a scan's likelihood: beams are correlated
    robot_radius_m: float = 0.27
    global_particles: int = 20_000
    proposal_particles: int = 5_000
    hint_particles: int = 2_000
    resample_ess_frac: float = 0.5
    update_min_trans_m: float = 0.02
    update_min_rot: float = math.radians(2.0)
    converge_cluster: float = 0.8
    converge_std_xy_m: float = 0.15
    converge_std_theta: float = math.radians(5.0)
    converge_fit: float = 0.5
    fit_tolerance_m: float = 0.15  # a beam "fits" when its end point is this close to a wall
    fit_smoothing: float = 0.3  # weight of the newest scan in the smoothed fit
    sweep_coverage: float = 0.9
    sweep_travel_m: float = 1.5
    sweep_points: int = 72
    sweep_beams_per_scan: int = 40
    alpha_slow: float = 0.02
    alpha_fast: float = 0.3
    lost_fit: float = 0.3
    lost_ratio: float = 0.3
    lost_updates: int = 5
    random_inject_max: float = 0.05  # cap on the augmented-MCL random fraction when tracking
    recovery_keep: float = 0.1  # fraction of the old set kept when recovery particles arrive

    def __post_init__(self) -> None:
        if not (math.isfinite(self.surface_inset_frac) and 0 <= self.surface_inset_frac <= 1):
            raise ValueError(f"surface_inset_frac must be in [0, 1], got {self.surface_inset_frac}")
        if not (0 < self.resample_ess_frac <= 1):
            raise ValueError(f"resample_ess_frac must be in (0, 1], got {self.resample_ess_frac}")
        if self.max_beams < 1 or self.sweep_points < 3:
            raise ValueError("max_beams must be >= 1 and sweep_points >= 3")
        if not (0 < self.alpha_slow < self.alpha_fast <= 1):
            raise ValueError("need 0 < alpha_slow < alpha_fast <= 1")


class Localiser:
    """The localiser's filter. Feed `on_scan` (with the odometry pose of the scan's time);
    read `estimate()` (a PoseEstimate dict). Not thread-safe: one caller at a time."""

    def __init__(self, grid: GridMap, cfg: LocaliserConfig | None = None, seed: int = 0) -> None:
        self.cfg = cfg = cfg or LocaliserConfig()
        self.grid = grid
        self.rng = np.random.default_rng(seed)
        sigma = max(cfg.sigma_hit_m, grid.resolution_m)
        common = {
            "z_hit": cfg.z_hit,
            "z_rand": cfg.z_rand,
            "max_range_m": cfg.max_range_m,
            "max_dist_m": cfg.max_dist_m,
            "unknown_edges": cfg.unknown_edges,
            "surface_inset_m": cfg.surface_inset_frac * grid.resolution_m,
        }
        self.field = LikelihoodField(grid, sigma_hit_m=sigma, **common)  # type: ignore[arg-type]
        self.coarse = LikelihoodField(
            grid,
            sigma_hit_m=max(cfg.coarse_sigma_m, sigma),
            **common,  # type: ignore[arg-type]
        )
        self.navigable = grid.navigable(cfg.robot_radius_m)
        if not self.navigable.any():
            raise ValueError(f"map has no cell navigable for robot radius {cfg.robot_radius_m} m")
        self.sweep = Sweep(max_travel_m=cfg.sweep_travel_m + 0.5)
        self.particles = np.zeros((0, 3))
        self.logw = np.zeros(0)
        self.mode: PoseEstimateMode = "global"
        self.searched = False
        self.converged = False
        self.fit = 0.0
        self.w_slow = 0.0
        self.w_fast = 0.0
        self.lost_count = 0
        self.updates = 0
        self.stamp_ns = 0
        self._odom: np.ndarray | None = None
        self._moved_trans = 0.0
        self._moved_rot = 0.0
        self._stats: PoseStats | None = None
        self.start_global()

    # ---- initialisation -------------------------------------------------------------------
    def start_global(self) -> None:
        """Forget the pose: particles uniform over the navigable area, wait for a sweep."""
        self.particles = self.uniform_particles(self.cfg.global_particles)
        self.logw = np.zeros(self.particles.shape[0])
        self.mode = "global"
        self.searched = False
        self._reset_health()
        self.sweep.clear()

    def set_pose_hint(
        self, x: float, y: float, theta: float, std_xy_m: float = 0.5, std_theta: float = 0.5
    ) -> None:
        """Start from a pose hint (map frame) with a Gaussian spread."""
        if not all(math.isfinite(v) for v in (x, y, theta, std_xy_m, std_theta)):
            raise ValueError("pose hint: x, y, theta and spreads must be finite")
        n = self.cfg.hint_particles
        p = np.empty((n, 3))
        p[:, 0] = self.rng.normal(x, std_xy_m, n)
        p[:, 1] = self.rng.normal(y, std_xy_m, n)
        p[:, 2] = wrap_angle(self.rng.normal(theta, std_theta, n))
        self.particles = p
        self.logw = np.zeros(n)
        self.mode = "hint"
        self.searched = True
        self.updates = 0  # weigh the next scan even if the robot has not moved since
        self._reset_health()

    def adopt(self, other: Localiser) -> None:
        """Continue from `other`'s state (particles, mode, health, sweep, odometry reference):
        for a new version of the same site's map, so that nothing is lost; the next measurement
        update weighs the particles against this filter's map."""
        self.particles = other.particles.copy()
        self.logw = other.logw.copy()
        self.mode = other.mode
        self.searched = other.searched
        self.converged = other.converged
        self.fit = other.fit
        self.w_slow, self.w_fast = other.w_slow, other.w_fast
        self.lost_count = other.lost_count
        self.updates = other.updates
        self.stamp_ns = other.stamp_ns
        self._odom = None if other._odom is None else other._odom.copy()
        self._moved_trans, self._moved_rot = other._moved_trans, other._moved_rot
        self._stats = other._stats
        self.sweep = other.sweep

    def rebase_odometry(self) -> None:
        """The odometry frame was reset (e.g. the motor gateway restarted): the next scan's
        odometry pose becomes the reference, with no motion applied. The sweep is in the old
        odom frame, so it is dropped."""
        self._odom = None
        self.sweep.clear()

    def _reset_health(self) -> None:
        self.converged = False
        self.fit = 0.0
        self.w_slow = self.w_fast = 0.0
        self.lost_count = 0
        self._stats = None

    def uniform_particles(self, n: int) -> np.ndarray:
        iy, ix = np.nonzero(self.navigable)
        pick = self.rng.integers(0, iy.size, n)
        res = self.grid.resolution_m
        p = np.empty((n, 3))
        p[:, 0] = self.grid.origin_xy_m[0] + (ix[pick] + self.rng.random(n)) * res
        p[:, 1] = self.grid.origin_xy_m[1] + (iy[pick] + self.rng.random(n)) * res
        p[:, 2] = self.rng.uniform(-math.pi, math.pi, n)
        return p

    # ---- inputs ---------------------------------------------------------------------------
    def on_scan(self, scan: RangeScan, odom_pose: tuple[float, float, float]) -> PoseEstimate:
        """One filter step: motion from the odometry pose (odom frame) at the scan's time, then
        the measurement update with the RangeScan dict. Returns the PoseEstimate."""
        odom = np.array(odom_pose, dtype=np.float64)
        if odom.shape != (3,) or not np.all(np.isfinite(odom)):
            raise ValueError(f"odometry pose must be 3 finite numbers, got {odom_pose!r}")
        self.stamp_ns = int(scan.get("stamp_ns", 0))
        if self.at_rest(odom):
            # standing still with nothing to weigh: no motion, no update (it waits for
            # update_min_trans_m / _rot); a sweep keeps the newest scan of a pose
            if not self.searched:
                self._add_to_sweep(scan, odom)
            return self.estimate()
        beams = beams_from_scan(scan, self.cfg.max_beams)
        self._motion(odom)
        if not self.searched:  # the sweep is only read by the search (and cleared when lost)
            self._add_to_sweep(scan, odom)
        if not self.searched:
            ready = self.sweep.coverage(odom) >= self.cfg.sweep_coverage
            ready |= self.sweep.travel_m() >= self.cfg.sweep_travel_m
            if ready:
                self._search(odom, beams)
                return self.estimate()
            if self.mode != "lost":
                return self.estimate()
        moved = (
            self._moved_trans >= self.cfg.update_min_trans_m
            or self._moved_rot >= self.cfg.update_min_rot
        )
        if (moved or self.updates == 0) and beams.size > 0:
            self._measure(beams)
            self._moved_trans = self._moved_rot = 0.0
        return self.estimate()

    def _add_to_sweep(self, scan: RangeScan, odom: np.ndarray) -> None:
        n_raw = len(np.asarray(scan["ranges_m"]).ravel())
        a0 = float(scan["angle_min"])
        fov = (a0, a0 + float(scan["angle_increment"]) * max(n_raw - 1, 0))
        self.sweep.add(odom, beams_from_scan(scan, self.cfg.sweep_beams_per_scan), fov)

    def at_rest(self, odom: np.ndarray | tuple[float, float, float]) -> bool:
        """True when a scan at odometry pose `odom` would change nothing: no motion since the
        last scan, and the filter waits neither for a first scan in its sweep nor for the
        first measurement update after a hint or a search."""
        if self._odom is None or (self.updates == 0 and self.searched):
            return False
        if not self.searched and len(self.sweep) == 0:
            return False
        d = odometry_delta(self._odom, np.asarray(odom, dtype=np.float64))
        return abs(d[1]) < 1e-6 and abs(d[0]) + abs(d[2]) < 1e-6

    def _motion(self, odom: np.ndarray) -> None:
        if self._odom is None:
            self._odom = odom
            return
        delta = odometry_delta(self._odom, odom)
        self._odom = odom
        if abs(delta[1]) < 1e-6 and abs(delta[0]) + abs(delta[2]) < 1e-6:
            return
        self._moved_trans += abs(delta[1])
        self._moved_rot += abs(delta[0]) + abs(delta[2])
        if self.searched or self.mode == "lost":
            sample_motion(self.particles, delta, self.cfg.noise, self.rng)

    def _search(self, odom: np.ndarray, beams: Beams) -> None:
        rx, ry = self.sweep.points(odom, self.cfg.sweep_points, self.rng)
        if rx.size < 5:
            return  # nothing to fit yet (e.g. all beams without return); keep gathering
        fresh, _ = propose(
            self.coarse,
            self.field,
            self.navigable,
            rx,
            ry,
            self.cfg.proposal_particles,
            self.rng,
            self.cfg.search,
        )
        if self.mode == "lost" and self.particles.shape[0] > 0:
            keep_n = int(self.cfg.recovery_keep * fresh.shape[0])
            w = normalise_log(self.logw)
            old = self.particles[low_variance_indices(w, keep_n, self.rng)] if keep_n else fresh[:0]
            fresh = np.concatenate([fresh, old])
        self.particles = fresh
        self.logw = np.zeros(fresh.shape[0])
        self.searched = True
        self.updates = 0
        self.w_slow = self.w_fast = 0.0
        # the sweep's own last scan is weighed by the ordinary update
        if beams.size > 0:
            self._measure(beams)

    def _measure(self, beams: Beams) -> None:
        cfg = self.cfg
        ll = self.field.scan_log_likelihood(self.particles, beams.bx, beams.by)
        w_prev = normalise_log(self.logw)
        # augmented MCL: average per-beam likelihood (geometric mean over beams)
        w_avg = float(w_prev @ np.exp(ll / beams.size - self.field.log_best))
        if self.w_slow == 0.0:
            self.w_slow = self.w_fast = w_avg
        else:
            self.w_slow += cfg.alpha_slow * (w_avg - self.w_slow)
            self.w_fast += cfg.alpha_fast * (w_avg - self.w_fast)
        self.logw = self.logw + cfg.beam_gamma * ll
        self.logw -= self.logw.max()
        self.updates += 1
        w = normalise_log(self.logw)
        if effective_sample_size(w) < cfg.resample_ess_frac * w.size:
            self._resample(w)
            w = normalise_log(self.logw)
        self._stats = pose_stats(self.particles, w)
        self._health(beams)

    def _resample(self, w: np.ndarray) -> None:
        cfg = self.cfg
        n = kld_count(self.particles, w, cfg.kld, self.rng)
        n_rand = 0
        if self.mode == "tracking" and self.w_slow > 0:
            frac = max(0.0, 1.0 - self.w_fast / self.w_slow)
            n_rand = int(min(frac, cfg.random_inject_max) * n)
        idx = low_variance_indices(w, n - n_rand, self.rng)
        parts = [self.particles[idx]]
        if n_rand:
            parts.append(self.uniform_particles(n_rand))
        self.particles = np.concatenate(parts)
        self.logw = np.zeros(self.particles.shape[0])

    def _health(self, beams: Beams) -> None:
        cfg = self.cfg
        st = self._stats
        assert st is not None
        c, s = math.cos(st.theta), math.sin(st.theta)
        ex = st.x + c * beams.bx - s * beams.by
        ey = st.y + s * beams.bx + c * beams.by
        fit_now = float(np.mean(self.field.distance(ex, ey) <= cfg.fit_tolerance_m))
        first = self.updates <= 1
        self.fit = fit_now if first else self.fit + cfg.fit_smoothing * (fit_now - self.fit)
        self.converged = (
            st.cluster_weight >= cfg.converge_cluster
            and st.std_xy_m <= cfg.converge_std_xy_m
            and st.std_theta <= cfg.converge_std_theta
            and self.fit >= cfg.converge_fit
        )
        ratio = self.w_fast / self.w_slow if self.w_slow > 0 else 1.0
        if self.mode == "tracking":
            bad = self.fit < cfg.lost_fit or ratio < cfg.lost_ratio
            self.lost_count = self.lost_count + 1 if bad else 0
            if self.lost_count >= cfg.lost_updates:
                self.mode = "lost"
                self.converged = False
                self.searched = False  # keep filtering, but gather a fresh sweep for recovery
                self.sweep.clear()
                self.lost_count = 0
        elif self.converged and self.searched:
            # from "lost", only once the recovery search has run: the old set was wrong
            self.mode = "tracking"
            self.lost_count = 0

    # ---- outputs --------------------------------------------------------------------------
    def estimate(self) -> PoseEstimate:
        """The PoseEstimate (map frame)."""
        st = self._stats
        if st is None:
            w = normalise_log(self.logw) if self.logw.size else np.ones(0)
            if w.size:
                st = self._stats = pose_stats(self.particles, w)
        if st is None:
            x = y = th = 0.0
            cov = np.diag([1e6, 1e6, math.pi**2])
            cw = 0.0
        else:
            x, y, th, cov, cw = st.x, st.y, st.theta, st.cov, st.cluster_weight
        confidence = float(np.clip(cw * self.fit, 0.0, 1.0)) if self.searched else 0.0
        return {
            "stamp_ns": int(self.stamp_ns),
            "x": float(x),
            "y": float(y),
            "theta": float(th),
            "cov": [float(v) for v in np.asarray(cov).ravel()],
            "converged": bool(self.converged and self.searched),
            "confidence": confidence,
            "particles": int(self.particles.shape[0]),
            "mode": self.mode,
        }
