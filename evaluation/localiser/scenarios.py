"""Seeded offline experiments with `raysim`: global localisation, tracking, kidnapping.

A scenario drives a true pose with simple commands (turn in place, drive straight) at a fixed
step `dt_s`, produces odometry (`OdometrySim`) and a scan each step, and scores the filter's
estimates against the truth in simulated seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from common.geometry import wrap_angle
from common.gridmap import GridMap
from common.messages import Odometry, PoseEstimate, RangeScan
from common.scanlog import ScanEvent
from evaluation.localiser.raysim import (
    KINECT_LASER,
    LaserSpec,
    OdometrySim,
    cast_rays,
    simulate_scan,
)
from services.localiser.mcl import Localiser, LocaliserConfig

POS_TOL_M = 0.2
THETA_TOL = math.radians(5.0)
# raysim's world is the grid itself: its walls are the cell boundaries, so the filter's field
# has no inset (a real map's walls run inside their cells, see field.py)
GRID_WORLD = LocaliserConfig(surface_inset_frac=0.0)


@dataclass
class Sample:
    t_s: float
    truth: np.ndarray
    estimate: PoseEstimate

    @property
    def err_m(self) -> float:
        return math.hypot(self.estimate["x"] - self.truth[0], self.estimate["y"] - self.truth[1])

    @property
    def err_theta(self) -> float:
        return abs(float(wrap_angle(float(self.estimate["theta"] - self.truth[2]))))

    @property
    def correct(self) -> bool:
        return self.err_m < POS_TOL_M and self.err_theta < THETA_TOL


class World:
    """True pose + odometry + scans, stepped by simple motion commands."""

    def __init__(
        self,
        grid: GridMap,
        start: np.ndarray,
        rng: np.random.Generator,
        spec: LaserSpec = KINECT_LASER,
        dt_s: float = 0.1,
        slip: float = 0.01,
        slip_sd: float = 0.02,
    ) -> None:
        self.grid = grid
        self.truth = np.array(start, dtype=np.float64)
        self.rng = rng
        self.spec = spec
        self.dt_s = dt_s
        self.t_s = 0.0
        self.odom = OdometrySim.with_slip(rng, slip=slip, slip_sd=slip_sd)
        self.odom_msg = self.odom.step(self.truth, self.truth, 0)
        self.seq = 0

    def _step(self, new_truth: np.ndarray) -> tuple[Odometry, RangeScan]:
        self.t_s += self.dt_s
        stamp = round(self.t_s * 1e9)
        self.odom_msg = self.odom.step(self.truth, new_truth, stamp)
        self.truth = new_truth
        self.seq += 1
        scan = simulate_scan(self.grid, self.truth, self.spec, self.rng, stamp, self.seq)
        return self.odom_msg, scan

    def turn(self, angle: float, rate: float = 0.6) -> Iterator[tuple[Odometry, RangeScan]]:
        steps = max(1, math.ceil(abs(angle) / (rate * self.dt_s)))
        for _ in range(steps):
            p = self.truth.copy()
            p[2] = wrap_angle(float(p[2] + angle / steps))
            yield self._step(p)

    def drive(self, dist_m: float, speed: float = 0.3) -> Iterator[tuple[Odometry, RangeScan]]:
        steps = max(1, math.ceil(abs(dist_m) / (speed * self.dt_s)))
        for _ in range(steps):
            p = self.truth.copy()
            p[0] += dist_m / steps * math.cos(p[2])
            p[1] += dist_m / steps * math.sin(p[2])
            yield self._step(p)

    def free_ahead(self, bearing: float, half_width_m: float = 0.2) -> float:
        """Free distance along a world bearing for a robot-wide band."""
        x, y = float(self.truth[0]), float(self.truth[1])
        best = math.inf
        for o in (-half_width_m, 0.0, half_width_m):
            r = cast_rays(
                self.grid,
                x - o * math.sin(bearing),
                y + o * math.cos(bearing),
                np.array([bearing]),
                6.0,
            )
            best = min(best, float(r[0]))
        return best

    def freest_bearing(self) -> tuple[float, float]:
        bearings = np.linspace(-math.pi, math.pi, 36, endpoint=False)
        free = [self.free_ahead(float(b)) for b in bearings]
        k = int(np.argmax(free))
        return float(bearings[k]), float(free[k])


def random_start(grid: GridMap, rng: np.random.Generator, radius_m: float = 0.27) -> np.ndarray:
    iy, ix = np.nonzero(grid.navigable(radius_m))
    k = int(rng.integers(iy.size))
    x, y = grid.cell_to_world(float(ix[k]), float(iy[k]))
    return np.array([x, y, rng.uniform(-math.pi, math.pi)])


def _feed(loc: Localiser, world: World, scan: RangeScan, odom: Odometry) -> Sample:
    est = loc.on_scan(scan, (odom["x"], odom["y"], odom["theta"]))
    return Sample(world.t_s, world.truth.copy(), est)


@dataclass
class TrialResult:
    success: bool
    converge_s: float | None  # first time reported converged *and* correct
    false_converged: bool  # reported converged while wrong at some point
    final_err_m: float
    final_err_theta: float
    samples: list[Sample] = field(repr=False, default_factory=list)


def global_trial(
    grid: GridMap,
    seed: int,
    cfg: LocaliserConfig | None = None,
    spec: LaserSpec = KINECT_LASER,
    drive_m: float = 2.0,
    make: Callable[[GridMap, LocaliserConfig | None, int], Localiser] | None = None,
) -> TrialResult:
    """No pose hint: one turn in place, then up to `drive_m` towards the freest direction.

    Success: the final estimate is converged and within 0.2 m and 5°.
    """
    rng = np.random.default_rng(seed)
    world = World(grid, random_start(grid, rng), rng, spec)
    loc = (make or Localiser)(grid, cfg or GRID_WORLD, seed)
    samples = []
    for odom, scan in world.turn(2 * math.pi):
        samples.append(_feed(loc, world, scan, odom))
    bearing, free = world.freest_bearing()
    for odom, scan in world.turn(float(wrap_angle(bearing - float(world.truth[2])))):
        samples.append(_feed(loc, world, scan, odom))
    for odom, scan in world.drive(max(0.0, min(drive_m, free - 0.4))):
        samples.append(_feed(loc, world, scan, odom))
    last = samples[-1]
    conv = [s for s in samples if s.estimate["converged"]]
    first_ok = next((s.t_s for s in conv if s.correct), None)
    return TrialResult(
        success=bool(last.estimate["converged"] and last.correct),
        converge_s=first_ok,
        false_converged=any(not s.correct for s in conv),
        final_err_m=last.err_m,
        final_err_theta=last.err_theta,
        samples=samples,
    )


def route_trial(
    grid: GridMap,
    waypoints: list[tuple[float, float]],
    seed: int,
    cfg: LocaliserConfig | None = None,
    spec: LaserSpec = KINECT_LASER,
    slip: float = 0.02,
    kidnap_at_s: float | None = None,
    kidnap_to: np.ndarray | None = None,
) -> list[Sample]:
    """Start at waypoint 0 with a pose hint (0.1 m, 5°), then turn-and-drive through the
    waypoints with seeded wheel slip. With kidnap_at_s, the robot is carried to `kidnap_to`
    at that time (odometry sees nothing); when the filter reports "lost" it turns in place
    once, then carries on driving towards its freest direction."""
    rng = np.random.default_rng(seed)
    x0, y0 = waypoints[0]
    x1, y1 = waypoints[1]
    start = np.array([x0, y0, math.atan2(y1 - y0, x1 - x0)])
    world = World(grid, start, rng, spec, slip=slip)
    loc = Localiser(grid, cfg or GRID_WORLD, seed)
    loc.set_pose_hint(
        x0 + rng.normal(0, 0.1),
        y0 + rng.normal(0, 0.1),
        float(start[2]) + rng.normal(0, math.radians(5)),
        0.1,
        math.radians(5),
    )
    samples: list[Sample] = []
    kidnapped = False

    def run(steps: Iterator[tuple[Odometry, RangeScan]]) -> bool:
        nonlocal kidnapped
        for odom, scan in steps:
            samples.append(_feed(loc, world, scan, odom))
            if kidnap_at_s is not None and not kidnapped and world.t_s >= kidnap_at_s:
                assert kidnap_to is not None
                world.truth = np.array(kidnap_to, dtype=np.float64)
                kidnapped = True
                return False
            if kidnapped and samples[-1].estimate["mode"] == "lost":
                return False
        return True

    for bx, by in waypoints[1:]:
        # steer by the truth, as a robot following a path with a good localiser would
        tx, ty = float(world.truth[0]), float(world.truth[1])
        heading = math.atan2(by - ty, bx - tx)
        ok = run(world.turn(float(wrap_angle(heading - float(world.truth[2])))))
        ok = ok and run(world.drive(math.hypot(bx - tx, by - ty)))
        if not ok:
            break
    if kidnapped:
        t_kidnap = world.t_s
        while samples[-1].estimate["mode"] != "lost" and world.t_s - t_kidnap < 30:
            # carry on (unaware) along the freest direction until the filter notices
            bearing, free = world.freest_bearing()
            run(world.turn(float(wrap_angle(bearing - float(world.truth[2])))))
            run(world.drive(min(0.5, max(0.0, free - 0.4))))
        for odom, scan in world.turn(2 * math.pi):
            samples.append(_feed(loc, world, scan, odom))
        bearing, free = world.freest_bearing()
        for odom, scan in world.turn(float(wrap_angle(bearing - float(world.truth[2])))):
            samples.append(_feed(loc, world, scan, odom))
        for odom, scan in world.drive(max(0.0, min(2.0, free - 0.4))):
            samples.append(_feed(loc, world, scan, odom))
    return samples


def sim_log_events(
    grid: GridMap,
    seed: int,
    spec: LaserSpec = KINECT_LASER,
    legs: int = 3,
    slip: float = 0.01,
) -> list[ScanEvent]:
    """A short seeded run for a log: a turn in place, then `legs` times: face the freest
    direction and drive up to 2 m. Events carry the truth."""
    rng = np.random.default_rng(seed)
    world = World(grid, random_start(grid, rng), rng, spec, slip=slip)
    events: list[ScanEvent] = []

    def take(steps: Iterator[tuple[Odometry, RangeScan]]) -> None:
        for odom, scan in steps:
            t = world.truth
            events.append(
                ScanEvent(
                    world.t_s,
                    scan,
                    (odom["x"], odom["y"], odom["theta"]),
                    (float(t[0]), float(t[1]), float(t[2])),
                )
            )

    take(world.turn(2 * math.pi))
    for _ in range(legs):
        bearing, free = world.freest_bearing()
        take(world.turn(float(wrap_angle(bearing - float(world.truth[2])))))
        take(world.drive(max(0.0, min(2.0, free - 0.4))))
    return events
