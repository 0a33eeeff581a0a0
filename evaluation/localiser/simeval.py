"""The localiser measured in the full simulator: every service a real process, scored on truth.

`run_simeval(spec)` builds (or reuses) the map of the world from the simulator's raw scan,
starts router + sim + map_store + depth_capture + motor_gateway once, and then:

- global localisation, per seeded random start (uniform over the world's ground-truth
  navigable area, random heading, no hint): teleport the robot there, start a fresh localiser
  process with the trial's own seed and no saved pose (LocaliseGlobal on
  `kinbot/<robot>/pose/global` would restart global localisation in the running one, but its
  random state would then depend on every trial before), turn in place 360°, then, while not
  localised, drive up to `drive_budget_m` in short straight moves, each towards the direction
  with the most free space ahead on the *built map* (from the robot's true pose expressed in
  the map frame, as a navigator on a known map would; the localiser learns nothing from it).
  Success: a pose reported converged within `pos_tol_m` / `theta_tol_deg` of the truth within
  that budget; its time is counted from the start of the turn. Each turn made to face a
  driving direction is reported (`turn_deg`).
- kidnap, after a successful trial: teleport to another random pose at least `kidnap_min_m`
  away, then the same turn / drives; time until the localiser reports lost (mode "lost" or
  converged false) and until it is converged and correct again.
- tracking: from the world's route start, localise as above, then drive the route (turns and
  forwards, aimed at each waypoint from the truth) and take the RMS error of every pose
  published during the drive.

Truth is in the world frame; poses are compared in the map frame (`Rigid2D`).
"""

from __future__ import annotations

import itertools
import math
import shutil
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from common.bus import Bus, Publisher, open_bus
from common.geometry import wrap_angle
from common.gridmap import FREE, GridMap
from common.messages import (
    MotionCommand,
    MotionCommandKind,
    MotorState,
    PoseEstimate,
    SimControl,
    Truth,
)
from common.odombuf import OdomBuffer
from common.paths import ROOT
from common.procgroup import stop_group
from common.router import free_port
from common.waiting import Deadline, wait_until
from evaluation.localiser.simeval_geom import (
    best_heading,
    drive_layer,
    pose_error,
    rms,
    sample_poses,
    signed_error,
)
from services.launch.bringup import Stack
from services.launch.graph import load_profile
from services.launch.supervisor import Child
from services.map_store.default_map import ensure_map
from services.sim.frames import Rigid2D

# tracking routes, world frame: start pose (x, y, theta_deg), then waypoints
ROUTES: dict[str, tuple[tuple[float, float, float], list[tuple[float, float]]]] = {
    # along the corridor, into room C through its door, back out, west along the corridor
    "default": ((1.0, 0.8, 0.0), [(10.0, 0.8), (10.0, 2.9), (10.0, 0.8), (8.0, 0.8)]),
    # down the west corridor, east along the south one, up the east one: 0.8 m beside the
    # path of the walker who loops the ring, so that it passes the robot rather than through it
    "office_loop": ((2.2, 4.5, -90.0), [(2.2, 2.0), (11.7, 2.0), (11.7, 5.0)]),
}


# truth (50 Hz) is interpolated across gaps of up to 2 x this, else the closest sample this near
TRUTH_GAP_NS = 50_000_000


@dataclass
class SimEvalSpec:
    world: str = "default"
    starts: int = 20
    seed: int = 0
    kidnaps: int = 3  # kidnaps after the first successful trials
    tracking: bool = True
    robot: str = "r1"
    site: str = "lab"
    # the raw scan's size, as `make demo` makes it: at 1 M points an office floor of ~150 m²
    # keeps unseen holes in its floor where no start can be localised
    raw_scan_points: int = 3_000_000
    map_root: Path = ROOT / "maps" / "simeval"
    pos_tol_m: float = 0.2
    theta_tol_deg: float = 5.0
    drive_budget_m: float = 2.0
    step_m: float = 0.5  # one straight move while searching
    kidnap_min_m: float = 2.0
    kidnap_limit_s: float = 60.0  # give up a kidnap recovery after this long
    # tracking route (start x, y, theta_deg; waypoints), world frame; None: ROUTES[world]
    route: tuple[tuple[float, float, float], list[tuple[float, float]]] | None = None
    sim_args: list[str] = field(default_factory=list)
    workdir: Path | None = None  # process log, pty link, map state; None: a new temporary folder
    log: IO[str] | None = None  # progress lines (None: quiet)


@dataclass
class Trial:
    index: int
    start: tuple[float, float, float]  # world frame, theta rad
    success: bool = False
    converge_s: float = math.nan  # first converged + correct pose, s after the turn began
    first_converged_s: float = math.nan  # first pose reported converged (right or wrong)
    wrong_converged: int = 0  # poses reported converged but outside the tolerance
    err_m: float = math.nan  # error of the first correct pose (or of the last pose)
    err_deg: float = math.nan
    est: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # that pose, world frame
    driven_m: float = 0.0
    turn_deg: float = 0.0  # all turning, the 360° included
    lost_s: float = math.nan  # kidnap only: first pose with mode "lost" or converged false
    lost_mode_s: float = math.nan  # kidnap only: first pose with mode "lost"
    note: str = ""


@dataclass
class Tracking:
    route_m: float = 0.0
    driven_m: float = 0.0
    duration_s: float = 0.0
    poses: int = 0
    scored: int = 0  # poses with a truth sample within 0.1 s of their stamp
    unconverged: int = 0
    rms_m: float = math.nan
    rms_deg: float = math.nan
    max_m: float = math.nan
    max_deg: float = math.nan
    # diagnostic: the truth time offset (truth at pose stamp + lag) that minimises the RMS
    best_lag_ms: int = 0
    rms_m_best_lag: float = math.nan
    # diagnostic: mean error (map frame) and the RMS position error about it
    bias_m: tuple[float, float] = (math.nan, math.nan)
    bias_deg: float = math.nan
    rms_m_unbiased: float = math.nan
    rms_along_m: float = math.nan  # error component along the true heading
    rms_across_m: float = math.nan
    localise: Trial | None = None
    # every pose of the drive: [s since the drive began, dx m, dy m, dtheta deg, converged]
    series: list[list[float]] = field(default_factory=list)


@dataclass
class SimEvalResult:
    world: str
    seed: int
    trials: list[Trial]
    kidnaps: list[Trial]
    tracking: Tracking | None
    wall_s: float
    log_path: str

    def summary(self) -> dict[str, Any]:
        ok = [t for t in self.trials if t.success]
        kid_ok = [t for t in self.kidnaps if t.success]
        out: dict[str, Any] = {
            "world": self.world,
            "seed": self.seed,
            "starts": len(self.trials),
            "success_rate": len(ok) / len(self.trials) if self.trials else math.nan,
            "median_converge_s": statistics.median(t.converge_s for t in ok) if ok else math.nan,
            "max_converge_s": max((t.converge_s for t in ok), default=math.nan),
            "wrong_converged_trials": sum(1 for t in self.trials if t.wrong_converged),
            "kidnaps": len(self.kidnaps),
            "kidnap_recovered": len(kid_ok),
            "kidnap_median_lost_s": _median([t.lost_s for t in self.kidnaps]),
            "kidnap_median_lost_mode_s": _median([t.lost_mode_s for t in self.kidnaps]),
            "kidnap_median_recover_s": _median([t.converge_s for t in kid_ok]),
            "kidnap_max_recover_s": max((t.converge_s for t in kid_ok), default=math.nan),
            "wall_s": self.wall_s,
        }
        if self.tracking is not None:
            tr = self.tracking
            out.update(
                tracking_rms_m=tr.rms_m,
                tracking_rms_deg=tr.rms_deg,
                tracking_driven_m=tr.driven_m,
                tracking_poses=tr.poses,
                tracking_unconverged=tr.unconverged,
            )
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "summary": self.summary(),
            "trials": [asdict(t) for t in self.trials],
            "kidnaps": [asdict(t) for t in self.kidnaps],
            "tracking": asdict(self.tracking) if self.tracking else None,
            "log": self.log_path,
        }


def _median(v: list[float]) -> float:
    v = [x for x in v if math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def format_text(res: SimEvalResult) -> str:
    lines = [
        f"world {res.world}, seed {res.seed}: global localisation from {len(res.trials)} starts"
    ]
    head = (
        f"{'#':>3} {'start x':>7} {'y':>6} {'deg':>5} {'ok':>3} {'conv s':>7} {'err m':>6} "
        f"{'err°':>5} {'drive m':>7} {'turn°':>6} {'wrong':>5}  note"
    )
    lines.append(head)
    for t in [*res.trials, *res.kidnaps]:
        tag = "k" if any(t is k for k in res.kidnaps) else ""
        lines.append(
            f"{tag + str(t.index):>3} {t.start[0]:7.2f} {t.start[1]:6.2f} "
            f"{math.degrees(t.start[2]):5.0f} {'yes' if t.success else 'no':>3} "
            f"{t.converge_s:7.1f} {t.err_m:6.3f} {t.err_deg:5.1f} {t.driven_m:7.2f} "
            f"{t.turn_deg:6.0f} {t.wrong_converged:5d}  {t.note}"
        )
    s = res.summary()
    lines.append(
        f"success {s['success_rate'] * 100:.0f} % ({len(res.trials)} starts), median time to "
        f"converge {s['median_converge_s']:.1f} s (max {s['max_converge_s']:.1f} s)"
    )
    if res.kidnaps:
        lines.append(
            f"kidnap: recovered {s['kidnap_recovered']}/{s['kidnaps']}, lost reported after "
            f"{s['kidnap_median_lost_s']:.1f} s (median; mode 'lost' after "
            f"{s['kidnap_median_lost_mode_s']:.1f} s), recovered after "
            f"{s['kidnap_median_recover_s']:.1f} s (median, max {s['kidnap_max_recover_s']:.1f})"
        )
    if res.tracking is not None:
        tr = res.tracking
        lines.append(
            f"tracking: {tr.driven_m:.1f} m in {tr.duration_s:.0f} s, {tr.poses} poses "
            f"({tr.unconverged} not converged): RMS {tr.rms_m * 100:.1f} cm / {tr.rms_deg:.2f}°, "
            f"max {tr.max_m * 100:.1f} cm / {tr.max_deg:.2f}°; RMS {tr.rms_m_best_lag * 100:.1f} cm "
            f"with the truth {tr.best_lag_ms:+d} ms off the pose stamps; mean error "
            f"({tr.bias_m[0] * 100:+.1f}, {tr.bias_m[1] * 100:+.1f}) cm {tr.bias_deg:+.2f}°, RMS "
            f"about it {tr.rms_m_unbiased * 100:.1f} cm; along the heading "
            f"{tr.rms_along_m * 100:.1f} cm, across {tr.rms_across_m * 100:.1f} cm"
        )
    lines.append(f"wall time {res.wall_s:.0f} s; process log {res.log_path}")
    return "\n".join(lines)


# ---------------------------------------------------------------- processes


class SimStack:
    """The simulator and the services the localiser needs, from the process graph's all-in-one
    profile; the localiser itself is started per trial (its own seed, no resumed pose)."""

    NODES = ("router", "sim", "map_store", "depth_capture", "motor_gateway")

    def __init__(
        self, spec: SimEvalSpec, map_dir: Path, start: tuple[float, float, float], workdir: Path
    ) -> None:
        self.spec = spec
        self.router = f"tcp/127.0.0.1:{free_port()}"
        self.log_path = workdir / "stack.log"
        self._log = open(self.log_path, "w")
        graph = load_profile("all-in-one")
        self.localiser = graph.nodes["localiser"]
        for name in [n for n in graph.nodes if n not in self.NODES]:
            del graph.nodes[name]
        self.values = {
            "router": self.router,
            "robot": spec.robot,
            "site": spec.site,
            "world": spec.world,
            "map": str(map_dir),
            "state": str(workdir / "state"),
            "recording": str(workdir / "unused.mcap"),
        }
        x, y, th = start
        # truth in the world frame: the evaluator maps it itself (w2m)
        sim = [
            "--set",
            "map_frame=",
            "--set",
            f"seed={spec.seed}",
            "--set",
            f"start_x={x}",
            "--set",
            f"start_y={y}",
            "--set",
            f"start_theta={th}",
            "--set",
            f"link_path={workdir / 'uart'}",
            *spec.sim_args,
        ]
        self.stack = Stack(graph, self.values, out=self._log, extra={"sim": sim})
        self.stack.start()
        self.loc: Child | None = None

    def wait_ready(self, deadline_s: float) -> None:
        self.stack.wait_ready(deadline_s)

    def start_localiser(self, seed: int) -> None:
        self.stop_localiser()
        # each trial starts from nothing: no pose resumed from the trial before
        argv = self.localiser.argv(self.values, ["--set", f"seed={seed}", "--set", "state_dir="])
        self.loc = Child("localiser", [sys.executable, *argv])
        self.stack.sup.start(self.loc)

    def stop_localiser(self) -> None:
        c, self.loc = self.loc, None
        if c is not None and c.proc is not None:
            stop_group(c.proc, c.stop_s)

    def close(self) -> None:
        self.stop_localiser()
        self.stack.close()
        self._log.close()


# ---------------------------------------------------------------- the evaluator on the bus


class Evaluator:
    """Watches truth, poses and motor state; drives the robot; scores one trial at a time."""

    def __init__(self, spec: SimEvalSpec, bus: Bus, w2m: Rigid2D, grid: GridMap) -> None:
        self.spec, self.bus, self.w2m, self.grid = spec, bus, w2m, grid
        self.m2w = w2m.inverse()
        self.free = drive_layer(grid)
        self.lock = threading.Lock()
        self.truth = OdomBuffer(maxlen=20_000)  # truth samples (world frame) by stamp
        self.motor: MotorState | None = None
        self.cmd_id = int(time.time()) % 100_000 * 1000  # never repeats a gateway's earlier ids
        self.trial: Trial | None = None
        self.t0_ns = 0
        self.poses = 0
        self.lost_seen = False
        # tracking: (stamp ns, x, y, theta (map frame), converged) of every pose
        self.track: list[tuple[int, float, float, float, bool]] | None = None
        # the truth's odometer (world frame), teleports left out
        self.odo_m = 0.0
        self.odo_rad = 0.0
        self._prev_truth: tuple[float, float, float] | None = None
        self.tol = (spec.pos_tol_m, math.radians(spec.theta_tol_deg))
        r = spec.robot
        bus.subscribe(f"kinbot/sim/{r}/truth", "Truth", self._on_truth)
        bus.subscribe(f"kinbot/{r}/pose", "PoseEstimate", self._on_pose)
        bus.subscribe(f"kinbot/{r}/motor/state", "MotorState", self._on_motor)
        self.cmd: Publisher[MotionCommand] = bus.publisher(f"kinbot/{r}/motor/cmd", "MotionCommand")
        self.control: Publisher[SimControl] = bus.publisher(f"kinbot/sim/{r}/control", "SimControl")

    # -- callbacks
    def _on_truth(self, m: Truth, _k: str) -> None:
        with self.lock:
            self.truth.add(int(m["stamp_ns"]), (m["x"], m["y"], m["theta"]))
            prev, self._prev_truth = self._prev_truth, (m["x"], m["y"], m["theta"])
            if prev is not None:
                step = math.hypot(m["x"] - prev[0], m["y"] - prev[1])
                if step < 0.1:  # a larger step between two 50 Hz samples is a teleport
                    self.odo_m += step
                    self.odo_rad += abs(wrap_angle(m["theta"] - prev[2]))

    def _on_motor(self, m: MotorState, _k: str) -> None:
        with self.lock:
            self.motor = m

    def _on_pose(self, p: PoseEstimate, _k: str) -> None:
        with self.lock:
            self.poses += 1
            tr, stamp = self.trial, int(p["stamp_ns"])
            if (tr is None and self.track is None) or stamp < self.t0_ns:
                return
            if self.track is not None:
                self.track.append((stamp, p["x"], p["y"], p["theta"], bool(p["converged"])))
                return
            w = self.truth.at(stamp, TRUTH_GAP_NS)
            if w is None:
                return
            e_m, e_th = pose_error((p["x"], p["y"], p["theta"]), self.w2m.apply(*w))
            if tr is None:
                return
            t = (stamp - self.t0_ns) / 1e9
            if not self.lost_seen and (p["mode"] == "lost" or not p["converged"]):
                self.lost_seen = True
                tr.lost_s = t
            if p["mode"] == "lost" and math.isnan(tr.lost_mode_s):
                tr.lost_mode_s = t
            if tr.success:
                return
            tr.err_m, tr.err_deg = e_m, math.degrees(e_th)
            tr.est = self.m2w.apply(p["x"], p["y"], p["theta"])
            if p["converged"]:
                if math.isnan(tr.first_converged_s):
                    tr.first_converged_s = t
                if e_m < self.tol[0] and e_th < self.tol[1]:
                    tr.success, tr.converge_s = True, t
                else:
                    tr.wrong_converged += 1

    # -- helpers
    def say(self, text: str) -> None:
        if self.spec.log is not None:
            print(f"simeval | {text}", file=self.spec.log, flush=True)

    def truth_world(self, timeout_s: float = 10.0) -> tuple[float, float, float]:
        def fresh() -> tuple[float, float, float] | None:
            with self.lock:
                last = self.truth.newest()
            return last[1] if last is not None and time.time_ns() - last[0] < 500_000_000 else None

        pose = wait_until(fresh, timeout_s, interval_s=0.05)
        if pose is None:
            raise RuntimeError("no truth from the simulator")
        return pose

    def wait_poses(self, n: int = 3, timeout_s: float = 60.0) -> None:
        with self.lock:
            target = self.poses + n

        def arrived() -> bool:
            with self.lock:
                return self.poses >= target

        if not wait_until(arrived, timeout_s, interval_s=0.05):
            raise RuntimeError(f"no pose from the localiser within {timeout_s:.0f} s")

    def teleport(self, pose: tuple[float, float, float]) -> None:
        self.control.put(
            {
                "stamp_ns": time.time_ns(),
                "op": "teleport",
                "x": pose[0],
                "y": pose[1],
                "theta": pose[2],
            }
        )

        def there() -> bool:
            x, y, _ = self.truth_world()
            return math.hypot(x - pose[0], y - pose[1]) < 0.02

        if not wait_until(there, 5.0, interval_s=0.05):
            raise RuntimeError(f"teleport to {pose} not seen in the truth")

    def done(self) -> bool:
        with self.lock:
            return self.trial is not None and self.trial.success

    def move(self, kind: MotionCommandKind, magnitude: int, stop_when_done: bool = True) -> str:
        """One MotionCommand; returns its final state ("done", "stopped", "fault", "early")."""
        self.cmd_id += 1
        cid = self.cmd_id
        self.cmd.put({"stamp_ns": time.time_ns(), "id": cid, "kind": kind, "magnitude": magnitude})
        # generous: 0.05 m/s and 15°/s would be far slower than the robot
        deadline = Deadline(10.0 + (magnitude / 5 if kind == "forward" else magnitude / 15))
        while not deadline.expired():
            with self.lock:
                st = self.motor
            if (
                st is not None
                and st["command_id"] == cid
                and st["state"] in ("done", "stopped", "fault")
            ):
                return str(st["state"])
            if stop_when_done and self.done():
                self.cmd_id += 1
                self.cmd.put(
                    {"stamp_ns": time.time_ns(), "id": self.cmd_id, "kind": "stop", "magnitude": 0}
                )
                self._wait_still()
                return "early"
            time.sleep(0.02)
        raise RuntimeError(f"motion {kind} {magnitude} (id {cid}) did not finish")

    def _wait_still(self, timeout_s: float = 3.0) -> None:
        deadline = Deadline(timeout_s)
        prev = self.truth_world()
        while not deadline.expired():
            time.sleep(0.1)
            now = self.truth_world()
            if (
                math.hypot(now[0] - prev[0], now[1] - prev[1]) < 1e-3
                and abs(wrap_angle(now[2] - prev[2])) < 1e-3
            ):
                return
            prev = now

    def odometer(self) -> tuple[float, float]:
        """Distance (m) and rotation (rad) the true robot has covered so far."""
        with self.lock:
            return self.odo_m, self.odo_rad

    def turn(self, angle: float, stop_when_done: bool = True) -> str:
        deg = round(math.degrees(abs(angle)))
        if deg < 2:
            return "done"
        return self.move("left" if angle > 0 else "right", deg, stop_when_done)

    def forward(self, dist_m: float, stop_when_done: bool = True) -> str:
        return self.move("forward", round(dist_m * 100), stop_when_done)

    # -- procedures
    def localise(self, tr: Trial, turns: int = 1) -> None:
        """Turn(s) in place, then up to drive_budget_m of straight moves, until localised."""
        spec = self.spec
        m0, r0 = self.odometer()
        with self.lock:
            self.t0_ns = time.time_ns()
            self.lost_seen = False
            self.trial = tr

        def driven() -> float:
            return self.odometer()[0] - m0

        try:
            for _ in range(turns):
                if self.turn(math.tau) == "early":
                    return
            while not self.done() and driven() < spec.drive_budget_m - 0.05:
                x, y, th = self.w2m.apply(*self.truth_world())
                h, run = best_heading(self.free, self.grid, x, y, th)
                step = min(spec.step_m, run - 0.15, spec.drive_budget_m - driven())
                if step < 0.1:
                    tr.note = f"boxed in on the map ({run:.2f} m free)"
                    break
                if self.turn(wrap_angle(h - th)) == "early":
                    return
                if self.forward(step) in ("early", "fault"):
                    break
            wait_until(self.done, 1.0, interval_s=0.05)  # the last poses of the last move
        finally:
            with self.lock:
                self.trial = None
            m1, r1 = self.odometer()
            tr.driven_m, tr.turn_deg = m1 - m0, math.degrees(r1 - r0)
            if not tr.success:
                e = tr.est
                why = (
                    "not converged"
                    if math.isnan(tr.first_converged_s)
                    else (f"wrong pose ({e[0]:.2f}, {e[1]:.2f}, {math.degrees(e[2]):.0f}°)")
                )
                tr.note = f"{why}; {tr.note}" if tr.note else why

    def drive_route(self, waypoints: list[tuple[float, float]], out: Tracking) -> None:
        """Aim at each waypoint from the truth, drive there in moves of at most 2 m."""
        t0 = time.monotonic()
        m0 = self.odometer()[0]
        with self.lock:
            self.t0_ns = time.time_ns()
            self.track = []
        try:
            for wx, wy in waypoints:
                for _ in range(20):
                    x, y, th = self.truth_world()
                    d = math.hypot(wx - x, wy - y)
                    if d < 0.08:
                        break
                    self.turn(wrap_angle(math.atan2(wy - y, wx - x) - th), False)
                    self.forward(min(d, 2.0), False)
            time.sleep(0.5)
        finally:
            with self.lock:
                poses, self.track = self.track or [], None
        out.duration_s = time.monotonic() - t0
        out.driven_m = self.odometer()[0] - m0
        out.poses = len(poses)
        out.unconverged = sum(1 for p in poses if not p[4])
        scored = self.track_errors(poses, 0)
        out.scored = len(scored)
        out.series = [
            [
                round((p[0] - self.t0_ns) / 1e9, 3),
                round(e[0], 4),
                round(e[1], 4),
                round(math.degrees(e[2]), 3),
                float(p[4]),
            ]
            for p, e in scored
        ]
        errs = [e for _, e in scored]
        if errs:
            arr = np.array(errs)
            dist = np.hypot(arr[:, 0], arr[:, 1])
            out.rms_m, out.max_m = rms(list(dist)), float(dist.max())
            out.rms_deg = math.degrees(rms(list(arr[:, 2])))
            out.max_deg = math.degrees(float(np.abs(arr[:, 2]).max()))
            # diagnostic: a constant offset is the map's placement in the world, not tracking
            bias = arr.mean(axis=0)
            out.bias_m = (float(bias[0]), float(bias[1]))
            out.bias_deg = math.degrees(float(bias[2]))
            out.rms_m_unbiased = rms(list(np.hypot(arr[:, 0] - bias[0], arr[:, 1] - bias[1])))
            # along the robot's heading (odometry scale, featureless corridors) and across it
            c, sn = np.cos(arr[:, 3]), np.sin(arr[:, 3])
            out.rms_along_m = rms(list(arr[:, 0] * c + arr[:, 1] * sn))
            out.rms_across_m = rms(list(-arr[:, 0] * sn + arr[:, 1] * c))
        # diagnostic: how much of the error is timing (pose stamp vs truth stamp)
        best = (math.inf, 0)
        for lag_ms in range(-150, 151, 10):
            e = self.track_errors(poses, lag_ms * 1_000_000)
            if e:
                best = min(best, (rms([math.hypot(v[0], v[1]) for _, v in e]), lag_ms))
        out.best_lag_ms, out.rms_m_best_lag = best[1], best[0]

    def track_errors(
        self, poses: list[tuple[int, float, float, float, bool]], lag_ns: int
    ) -> list[tuple[tuple[int, float, float, float, bool], tuple[float, float, float, float]]]:
        """(pose, (dx, dy, dtheta, truth theta)): errors (map frame) of the poses against the
        truth at stamp + lag_ns; poses with no truth sample within 0.1 s are left out."""
        out = []
        with self.lock:
            for pose in poses:
                w = self.truth.at(pose[0] + lag_ns, TRUTH_GAP_NS)
                if w is not None:
                    t = self.w2m.apply(*w)
                    out.append((pose, (*signed_error(pose[1:4], t), t[2])))
        return out


# ---------------------------------------------------------------- the run


def prepare_map(spec: SimEvalSpec) -> tuple[Path, Rigid2D]:
    map_dir = spec.map_root / f"{spec.world}-{spec.raw_scan_points // 1000}k"
    ensure_map(
        map_dir,
        lambda s: None if spec.log is None else print(f"simeval | {s}", file=spec.log),
        spec.world,
        spec.raw_scan_points,
        spec.seed,
    )
    scan_json = map_dir.parent / f"{map_dir.name}.scan.ply.json"
    return map_dir, Rigid2D.world_to_map(map_dir, scan_json)


Route = tuple[tuple[float, float, float], list[tuple[float, float]]]


def route_of(world: str, truth: GridMap, route: Route | None = None) -> Route:
    """The tracking route (start theta in rad), checked to stay in the navigable area."""
    if route is None:
        if world not in ROUTES:
            raise ValueError(f"no tracking route for world {world!r} (have {sorted(ROUTES)})")
        route = ROUTES[world]
    (sx, sy, sdeg), wps = route
    pts = [(sx, sy), *wps]
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        for f in np.linspace(0, 1, max(2, int(math.hypot(bx - ax, by - ay) / 0.025))):
            i, j = truth.world_to_cell(ax + f * (bx - ax), ay + f * (by - ay))
            if not (0 <= j < truth.shape[0] and 0 <= i < truth.shape[1]) or truth.occ[j, i] != FREE:
                raise ValueError(
                    f"route of {world!r}: segment ({ax}, {ay}) -> ({bx}, {by}) leaves "
                    "the navigable area"
                )
    return (sx, sy, math.radians(sdeg)), wps


def run_simeval(spec: SimEvalSpec) -> SimEvalResult:
    from services.map_store.mapfolder import load_map_folder
    from services.sim.world import ground_truth_map, load_world

    t_start = time.monotonic()
    world = load_world(spec.world)
    truth_map = ground_truth_map(world)
    route = route_of(spec.world, truth_map, spec.route) if spec.tracking else None
    map_dir, w2m = prepare_map(spec)
    grid = load_map_folder(map_dir).grid
    rng = np.random.default_rng(spec.seed)
    starts = sample_poses(truth_map, spec.starts, rng)
    kid_rng = np.random.default_rng(spec.seed + 1)
    workdir = spec.workdir or Path(tempfile.mkdtemp(prefix=f"kinbot-simeval-{spec.world}-"))
    workdir.mkdir(parents=True, exist_ok=True)
    first = starts[0] if starts else (route[0] if route else (1.0, 1.0, 0.0))
    stack = SimStack(spec, map_dir, first, workdir)
    try:
        stack.wait_ready(300)
        bus = open_bus(stack.router, spec.robot)
    except BaseException:
        stack.close()
        raise
    ev = Evaluator(spec, bus, w2m, grid)
    trials: list[Trial] = []
    kidnaps: list[Trial] = []
    tracking: Tracking | None = None
    try:
        ev.truth_world(30)
        ev.say(f"services up; map {map_dir}, world->map yaw {math.degrees(w2m.yaw):.1f}°")
        for i, start in enumerate(starts):
            tr = Trial(i, start)
            stack.stop_localiser()
            ev.teleport(start)
            stack.start_localiser(spec.seed * 1000 + i)
            ev.wait_poses()
            ev.localise(tr)
            trials.append(tr)
            ev.say(
                f"start {i}: ({start[0]:.2f}, {start[1]:.2f}, {math.degrees(start[2]):.0f}°) "
                f"{'ok' if tr.success else 'FAIL'} {tr.converge_s:.1f} s err {tr.err_m:.3f} m "
                f"{tr.err_deg:.1f}° drive {tr.driven_m:.2f} m {tr.note}"
            )
            if tr.success and len(kidnaps) < spec.kidnaps:
                kidnaps.append(kidnap(ev, spec, kid_rng, truth_map, i))
        if route is not None:
            tracking = Tracking(route_m=_route_length(route))
            stack.stop_localiser()
            ev.teleport(route[0])
            stack.start_localiser(spec.seed * 1000 + 999)
            ev.wait_poses()
            tr = Trial(-1, route[0])
            ev.localise(tr)
            tracking.localise = tr
            if tr.success:
                ev.drive_route(route[1], tracking)
                ev.say(
                    f"tracking: {tracking.driven_m:.1f} m, RMS {tracking.rms_m * 100:.1f} cm "
                    f"{tracking.rms_deg:.2f}°"
                )
            else:
                ev.say("tracking: global localisation at the route start failed; no drive")
    finally:
        bus.close()
        stack.close()
        shutil.rmtree(workdir / "state", ignore_errors=True)
    return SimEvalResult(
        spec.world,
        spec.seed,
        trials,
        kidnaps,
        tracking,
        time.monotonic() - t_start,
        str(stack.log_path),
    )


def kidnap(
    ev: Evaluator, spec: SimEvalSpec, rng: np.random.Generator, truth_map: GridMap, after: int
) -> Trial:
    here = ev.truth_world()
    for _ in range(100):
        pose = sample_poses(truth_map, 1, rng)[0]
        if math.hypot(pose[0] - here[0], pose[1] - here[1]) >= spec.kidnap_min_m:
            break
    tr = Trial(after, pose)
    ev.teleport(pose)
    # recovery needs a fresh sweep after lost is detected: allow a second turn
    ev.localise(tr, turns=2)
    lost = f"lost after {tr.lost_s:.1f} s (mode lost {tr.lost_mode_s:.1f} s)"
    tr.note = f"{lost}; {tr.note}" if tr.note else lost
    ev.say(
        f"kidnap after start {after} to ({pose[0]:.2f}, {pose[1]:.2f}): lost after "
        f"{tr.lost_s:.1f} s, {'recovered' if tr.success else 'NOT recovered'} "
        f"{tr.converge_s:.1f} s"
    )
    return tr


def _route_length(route: Route) -> float:
    pts = [route[0][:2], *route[1]]
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(pts)))
