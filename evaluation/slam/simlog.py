"""A seeded scan log from a world of ours: the robot drives a route, a virtual laser ray-casts
each scan in the world's obstacle map (`evaluation.localiser.raysim`), and odometry drifts from
the truth by per-step scale and heading noise plus a heading bias per metre."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from common.gridmap import GridMap
from common.odombuf import carry
from common.paths import ROOT
from common.scanlog import ScanEvent
from evaluation.localiser.raysim import CARMEN_LASER, LaserSpec, simulate_scan

# office_loop's ring corridor, anticlockwise from the south-west corner, and on past the
# start so the loop closes over ground already seen (m)
OFFICE_LOOP_ROUTE = [(1.5, 1.25), (12.5, 1.25), (12.5, 7.35), (1.5, 7.35), (1.5, 1.25), (6.0, 1.25)]


@dataclass(frozen=True)
class OdomNoise:
    scale_sd: float = 0.02  # per-step relative error of distance driven
    turn_sd_rad: float = math.radians(0.3)  # per-step heading noise
    bias_rad_per_m: float = math.radians(1.5)  # heading drift per metre driven


def world_grid(name: str = "office_loop", resolution_m: float = 0.05) -> GridMap:
    from services.sim.world import load_world, obstacle_map

    return obstacle_map(load_world(ROOT / "worlds" / f"{name}.yaml"), resolution_m)


def route_poses(route: list[tuple[float, float]], step_m: float) -> np.ndarray:
    """Poses every `step_m` along the route's segments, heading along each; turns in place at
    the corners in steps of at most 10 degrees."""
    out: list[tuple[float, float, float]] = []
    th_prev: float | None = None
    for (x0, y0), (x1, y1) in itertools.pairwise(route):
        th = math.atan2(y1 - y0, x1 - x0)
        if th_prev is not None:
            turn = math.remainder(th - th_prev, math.tau)
            n = math.ceil(abs(turn) / math.radians(10))
            out += [(x0, y0, th_prev + turn * k / n) for k in range(1, n)]
        n = max(1, round(math.hypot(x1 - x0, y1 - y0) / step_m))
        out += [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, th) for k in range(n)]
        th_prev = th
    out.append((*route[-1], th_prev or 0.0))
    return np.array(out)


def odometry_step(
    odom: tuple[float, float, float],
    truth_from: np.ndarray,
    truth_to: np.ndarray,
    noise: OdomNoise,
    rng: np.random.Generator,
) -> tuple[float, float, float]:
    """The odometry pose after the robot moved truth_from -> truth_to, with the noise's scale
    and heading errors drawn from `rng` (two draws)."""
    step = carry((0.0, 0.0, 0.0), tuple(truth_from), tuple(truth_to))  # robot frame
    dist = math.hypot(step[0], step[1])
    scale = 1.0 + rng.normal(0.0, noise.scale_sd)
    dth = step[2] + rng.normal(0.0, noise.turn_sd_rad) + noise.bias_rad_per_m * dist
    return carry(odom, (0.0, 0.0, 0.0), (step[0] * scale, step[1] * scale, dth))


def simulated_log(
    grid: GridMap,
    route: list[tuple[float, float]],
    seed: int = 0,
    step_m: float = 0.1,
    laser: LaserSpec = CARMEN_LASER,
    noise: OdomNoise | None = None,
    dt_s: float = 0.2,
) -> list[ScanEvent]:
    """Scan events along the route: truth poses, drifting odometry starting at the truth."""
    noise = noise or OdomNoise()
    rng = np.random.default_rng(seed)
    truth = route_poses(route, step_m)
    odom = tuple(truth[0])
    events: list[ScanEvent] = []
    for k, pose in enumerate(truth):
        if k:
            odom = odometry_step(odom, truth[k - 1], pose, noise, rng)
        t = k * dt_s
        scan = simulate_scan(grid, pose, laser, rng, stamp_ns=round(t * 1e9), seq=k + 1)
        p = (float(pose[0]), float(pose[1]), float(pose[2]))
        events.append(ScanEvent(t, scan, (float(odom[0]), float(odom[1]), float(odom[2])), p))
    return events
