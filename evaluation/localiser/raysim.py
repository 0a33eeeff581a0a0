"""A small, seeded 2D ray-cast simulator on a `GridMap`, for tests and offline experiments.

- `cast_rays`: exact-enough ranges from a point along world-frame bearings; any non-FREE cell
  (occupied or unknown) stops a ray, leaving the map gives no return.
- `LaserSpec` + `simulate_scan`: a RangeScan dict like the Kinect's virtual laser (57° FOV,
  0.5-5.5 m, noise growing with range², dropouts).
- `OdometrySim`: encoder odometry from the true motion, with per-wheel scale error (slip),
  random per-step slip and encoder quantisation; produces Odometry dicts.
- `SimRobot`: a simulated robot for the thesis' procedure (turn / measure / move callables).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.geometry import wrap_angle
from common.gridmap import FREE, GridMap
from common.messages import Odometry, RangeScan
from services.localiser.motion import integrate_wheels


def cast_rays(
    grid: GridMap,
    x: float | np.ndarray,
    y: float | np.ndarray,
    bearings: np.ndarray,
    max_range_m: float,
    step_m: float | None = None,
) -> np.ndarray:
    """Distance (m) from (x, y) to the first non-free cell along each world bearing; inf if none
    within max_range_m or the ray leaves the map first; 0 from inside an obstacle.

    x, y may be scalars or arrays broadcastable with `bearings` (one origin per ray). Marches in
    steps of a quarter cell (or step_m) and returns the midpoint of the last free and the first
    blocked step (error <= step / 2). Rays are processed in chunks to bound memory."""
    bearings = np.asarray(bearings, dtype=np.float64)
    xs, ys, bearings = np.broadcast_arrays(
        np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), bearings
    )
    shape = bearings.shape
    xs, ys, bs = xs.ravel(), ys.ravel(), bearings.ravel()
    step = step_m if step_m is not None else grid.resolution_m / 4
    t = np.arange(0.0, max_range_m + step, step)
    out = np.empty(bs.size)
    chunk = max(1, 2_000_000 // t.size)
    ox, oy = grid.origin_xy_m
    h, w = grid.shape
    blocked_cells = grid.occ != FREE
    for s in range(0, bs.size, chunk):
        sl = slice(s, s + chunk)
        px = xs[sl, None] + np.cos(bs[sl])[:, None] * t[None, :]
        py = ys[sl, None] + np.sin(bs[sl])[:, None] * t[None, :]
        ix = np.floor((px - ox) / grid.resolution_m).astype(np.int32)
        iy = np.floor((py - oy) / grid.resolution_m).astype(np.int32)
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        blocked = np.zeros(ix.shape, bool)
        blocked[inside] = blocked_cells[iy[inside], ix[inside]]
        stop = blocked | ~inside
        first = np.argmax(stop, axis=1)
        rows = np.arange(stop.shape[0])
        hit = stop[rows, first] & blocked[rows, first]
        r = np.where(first == 0, 0.0, t[first] - step / 2)
        out[sl] = np.where(hit & (r <= max_range_m), r, np.inf)
    return out.reshape(shape)


@dataclass(frozen=True)
class LaserSpec:
    """A virtual planar range sensor. Noise sd = noise_sd_m + noise_quad * r² (Kinect-like)."""

    fov: float = math.radians(57.0)
    beams: int = 160
    range_min_m: float = 0.5
    range_max_m: float = 5.5
    noise_sd_m: float = 0.005
    noise_quad: float = 0.002
    dropout: float = 0.02
    origin_forward_m: float = 0.10
    frame_id: str = "laser"

    @property
    def angle_increment(self) -> float:
        return self.fov / max(self.beams - 1, 1)

    @property
    def angle_min(self) -> float:
        return -self.fov / 2


KINECT_LASER = LaserSpec()
CARMEN_LASER = LaserSpec(
    fov=math.pi,
    beams=181,
    range_min_m=0.05,
    range_max_m=8.0,
    noise_sd_m=0.01,
    noise_quad=0.0,
    dropout=0.0,
    origin_forward_m=0.0,
    frame_id="front_laser",
)


def simulate_scan(
    grid: GridMap,
    pose: np.ndarray | tuple[float, float, float],
    spec: LaserSpec,
    rng: np.random.Generator,
    stamp_ns: int = 0,
    seq: int = 0,
) -> RangeScan:
    """A RangeScan seen from the true robot pose (x, y, theta)."""
    x, y, th = (float(v) for v in pose)
    ox = x + spec.origin_forward_m * math.cos(th)
    oy = y + spec.origin_forward_m * math.sin(th)
    angles = spec.angle_min + spec.angle_increment * np.arange(spec.beams)
    r = cast_rays(grid, ox, oy, th + angles, spec.range_max_m)
    finite = np.isfinite(r)
    sd = spec.noise_sd_m + spec.noise_quad * np.where(finite, r, 0.0) ** 2
    noisy = r + rng.normal(0.0, 1.0, r.size) * sd
    bad = ~finite | (noisy < spec.range_min_m) | (noisy > spec.range_max_m)
    bad |= rng.random(r.size) < spec.dropout
    ranges = np.where(bad, np.nan, noisy).astype(np.float32)
    return {
        "stamp_ns": int(stamp_ns),
        "seq": int(seq),
        "frame_id": spec.frame_id,
        "angle_min": spec.angle_min,
        "angle_increment": spec.angle_increment,
        "range_min_m": spec.range_min_m,
        "range_max_m": spec.range_max_m,
        "ranges_m": ranges,
        "origin_forward_m": spec.origin_forward_m,
    }


@dataclass
class OdometrySim:
    """Encoder odometry of a differential-drive robot following a true trajectory.

    Each wheel's measured travel = true travel * (1 + scale error) * (1 + per-step slip noise),
    then quantised to whole encoder counts (count_m; 0 disables). The dead-reckoned pose
    integrates the measured wheel travel with the thesis' equations (`integrate_wheels`).
    """

    rng: np.random.Generator
    track_m: float = 0.36
    count_m: float = 0.4712389 / 40  # wheel circumference / 40 counts per turn
    scale_left: float = 0.0
    scale_right: float = 0.0
    slip_sd: float = 0.02
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose: np.ndarray = field(init=False)
    left_m: float = field(init=False, default=0.0)
    right_m: float = field(init=False, default=0.0)
    _true_left: float = field(init=False, default=0.0)
    _true_right: float = field(init=False, default=0.0)
    seq: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.pose = np.array(self.start, dtype=np.float64)

    @classmethod
    def with_slip(cls, rng: np.random.Generator, slip: float = 0.01, **kw: Any) -> OdometrySim:
        """Random per-wheel scale errors of about +-slip (fraction of travel)."""
        sl, sr = rng.normal(0.0, slip, 2)
        return cls(rng=rng, scale_left=float(sl), scale_right=float(sr), **kw)

    def step(self, prev_true: np.ndarray, cur_true: np.ndarray, stamp_ns: int) -> Odometry:
        """Odometry after the robot moved from prev_true to cur_true (map-frame true poses)."""
        dth = float(wrap_angle(float(cur_true[2] - prev_true[2])))
        mid = float(prev_true[2]) + dth / 2
        dd = float(
            (cur_true[0] - prev_true[0]) * math.cos(mid)
            + (cur_true[1] - prev_true[1]) * math.sin(mid)
        )
        dl_true = dd - dth * self.track_m / 2
        dr_true = dd + dth * self.track_m / 2
        slip = self.rng.normal(0.0, self.slip_sd, 2) if self.slip_sd > 0 else np.zeros(2)
        self._true_left += dl_true * (1 + self.scale_left) * (1 + slip[0])
        self._true_right += dr_true * (1 + self.scale_right) * (1 + slip[1])
        if self.count_m > 0:
            new_l = round(self._true_left / self.count_m) * self.count_m
            new_r = round(self._true_right / self.count_m) * self.count_m
        else:
            new_l, new_r = self._true_left, self._true_right
        self.pose = integrate_wheels(
            self.pose, new_l - self.left_m, new_r - self.right_m, self.track_m
        )
        self.left_m, self.right_m = new_l, new_r
        self.seq += 1
        moving = abs(dd) > 1e-6 or abs(dth) > 1e-6
        return {
            "stamp_ns": int(stamp_ns),
            "seq": self.seq,
            "x": float(self.pose[0]),
            "y": float(self.pose[1]),
            "theta": float(self.pose[2]),
            "left_m": float(self.left_m),
            "right_m": float(self.right_m),
            "moving": bool(moving),
        }


def first_obstacle_in_band(
    grid: GridMap,
    poses: np.ndarray,
    band_m: float = 0.06,
    max_range_m: float = 5.5,
    rays: int = 3,
    step_m: float | None = None,
) -> np.ndarray:
    """Distance straight ahead of each pose [..., 3] to the first obstacle within a band
    `band_m` wide (the thesis' 6 cm band): the minimum over `rays` parallel rays across the
    band; inf if none within max_range_m."""
    poses = np.asarray(poses, dtype=np.float64)
    x, y, th = poses[..., 0:1], poses[..., 1:2], poses[..., 2:3]
    offs = np.linspace(-band_m / 2, band_m / 2, rays)
    r = cast_rays(
        grid,
        x - offs * np.sin(th),
        y + offs * np.cos(th),
        np.broadcast_to(th, (*x.shape[:-1], rays)),
        max_range_m,
        step_m,
    )
    return r.min(axis=-1)


@dataclass
class SimRobot:
    """A simulated robot for `thesis_filter.run_thesis_localisation`: it turns and drives with
    seeded noise and measures the first obstacle in a 6 cm band with range noise."""

    grid: GridMap
    pose: np.ndarray
    rng: np.random.Generator
    turn_sd: float = math.radians(1.0)
    move_sd_m: float = 0.01
    range_sd_m: float = 0.02
    max_range_m: float = 5.5
    turn_rate: float = math.radians(30.0)  # rad/s, for the simulated clock
    speed_m_s: float = 0.2
    measure_s: float = 1.0
    time_s: float = 0.0

    def turn(self, angle: float) -> None:
        self.pose[2] = wrap_angle(float(self.pose[2] + angle + self.rng.normal(0, self.turn_sd)))
        self.time_s += abs(angle) / self.turn_rate

    def measure(self) -> float:
        self.time_s += self.measure_s
        r = float(first_obstacle_in_band(self.grid, self.pose, max_range_m=self.max_range_m))
        return r + float(self.rng.normal(0, self.range_sd_m)) if math.isfinite(r) else r

    def move(self, distance_m: float) -> float:
        """Drive forward; stops short of an obstacle (keeps 0.25 m). Returns the odometry
        distance (what the robot believes it drove)."""
        ahead = float(
            first_obstacle_in_band(
                self.grid, self.pose, band_m=0.4, max_range_m=distance_m + 1, rays=5
            )
        )
        d = max(0.0, min(distance_m, ahead - 0.25))
        actual = d + float(self.rng.normal(0, self.move_sd_m)) if d > 0 else 0.0
        self.pose[0] += actual * math.cos(self.pose[2])
        self.pose[1] += actual * math.sin(self.pose[2])
        self.time_s += d / self.speed_m_s
        return d
