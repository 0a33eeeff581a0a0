"""A fleet's mission in the simulator: several robots on one site, each with its own goal.

`run_fleet(spec)` starts the all-in-one profile for `spec.robots` (every per-robot node once per
robot, one site planner, map store and recorder), tells each localiser where its robot stands
(as an operator placing the robots would), sends every goal at once, waits until each robot's
navigator has arrived or failed, stops everything and scores each robot from the recording.
A robot named in `spec.kills` has every process of its own killed for good once its truth
passes the given test (the others are then waited for alone).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.bus import Bus, open_bus
from common.messages import NavState, Truth
from common.paths import ROOT
from common.router import free_port
from common.waiting import Deadline
from evaluation.demo import score as scoring
from evaluation.demo.mission import Tee, start_ready
from services.launch.bringup import Stack
from services.launch.graph import load_profile
from services.launch.naming import fresh_recording
from services.map_store import default_map
from services.sim.frames import Rigid2D


@dataclass
class FleetSpec:
    world: str = "worlds/fleet.yaml"  # lists the robots and where they start
    # every robot of the run, with its goal in the world frame (m); None: it stays where it is
    goals: dict[str, tuple[float, float] | None] = field(default_factory=dict)
    out_dir: Path = ROOT / "runs" / "fleet"
    map_dir: Path = ROOT / "maps" / "default"
    map_world: str = "default"  # the world whose raw scan map_dir is built from
    raw_scan_points: int = 3_000_000
    site: str = "lab"
    seed: int = 0
    camera_width: int = 320
    depth_rate_hz: float = 30.0  # each robot's camera
    timeout_s: float = 300.0  # from the goals to the last arrival
    ready_timeout_s: float = 300.0
    # robot -> (another robot, s): its goal is sent once the other robot's motor has been
    # paused (by its obstacle watch) this long; robots not named here get theirs at once
    after_pause: dict[str, tuple[str, float]] = field(default_factory=dict)
    # robot -> a test of its truth (world frame x, y in m): once it holds, every per-robot
    # process of that robot is SIGKILLed (its process group) and left down (not restarted); the
    # run then waits for the other robots only
    kills: dict[str, Callable[[float, float], bool]] = field(default_factory=dict)
    hint_pose: bool = True  # tell each localiser its robot's true start (else: global search)
    quiet: bool = False

    @property
    def robots(self) -> list[str]:
        return list(self.goals)


@dataclass
class FleetResult:
    scores: dict[str, scoring.MissionScore]
    recording: Path
    log: Path
    ready_s: float
    killed: dict[str, float] = field(default_factory=dict)  # robot -> wall time of its kill (s)


class FleetWatch:
    """Each robot's latest truth and nav state."""

    def __init__(self, bus: Bus, robots: list[str]) -> None:
        self.truth: dict[str, Truth] = {}
        self.nav: dict[str, NavState] = {}
        self.paused_since: dict[str, float] = {}  # robot -> monotonic s its motor paused
        self._lock = threading.Lock()
        for r in robots:
            bus.subscribe(f"kinbot/{r}/motor/state", "MotorState", self._motor(r))
            bus.subscribe(f"kinbot/sim/{r}/truth", "Truth", self._put(self.truth, r))
            bus.subscribe(f"kinbot/{r}/nav/state", "NavState", self._put(self.nav, r))

    def _put(self, into: dict[str, Any], robot: str) -> Callable[[Any, str], None]:
        def put(msg: Any, _key: str) -> None:
            with self._lock:
                into[robot] = msg

        return put

    def _motor(self, robot: str) -> Callable[[Any, str], None]:
        def put(msg: Any, _key: str) -> None:
            with self._lock:
                if msg["state"] != "paused":
                    self.paused_since.pop(robot, None)
                else:
                    self.paused_since.setdefault(robot, time.monotonic())

        return put

    def paused_for(self, robot: str) -> float:
        with self._lock:
            since = self.paused_since.get(robot)
        return 0.0 if since is None else time.monotonic() - since

    def done(self, robot: str) -> bool:
        with self._lock:
            n = self.nav.get(robot)
        return (
            n is not None
            and n.get("goal_id") == f"fleet-{robot}"
            and n["state"]
            in (
                "arrived",
                "failed",
            )
        )


def run_fleet(spec: FleetSpec) -> FleetResult:
    def say(text: str) -> None:
        if not spec.quiet:
            print(f"{'fleet':>14} | {text}", flush=True)

    spec.out_dir.mkdir(parents=True, exist_ok=True)
    default_map.ensure_map(spec.map_dir, say, spec.map_world, spec.raw_scan_points, spec.seed)
    to_map = Rigid2D.world_to_map(spec.map_dir)
    router = f"tcp/127.0.0.1:{free_port()}"
    mcap = fresh_recording(spec.out_dir, "fleet")
    state = spec.out_dir / f"state-{mcap.stem.removeprefix('fleet-')}"
    log_path = mcap.with_suffix(".log")
    robots = spec.robots
    values = {
        "router": router,
        "robot": robots[0],
        "robots": ",".join(robots),
        "site": spec.site,
        "world": spec.world,
        "map": str(spec.map_dir),
        "state": str(state),
        "recording": str(mcap),
    }
    sim = ["--set", f"camera_width={spec.camera_width}", "--set", f"seed={spec.seed}"]
    sim += ["--set", f"depth_rate_hz={spec.depth_rate_hz}"]
    extra = {"sim": sim, "console": ["--set", f"port={free_port()}"]}
    with open(log_path, "w") as log:
        out = log if spec.quiet else Tee(log, False)
        stack = Stack(load_profile("all-in-one"), values, out=out, extra=extra)
        bus: Bus | None = None
        ready_s = 0.0
        killed: dict[str, float] = {}
        try:
            what = f"router {router}; robots {', '.join(robots)}; starting"
            ready_s = start_ready(stack, spec.ready_timeout_s, say, what)
            bus = open_bus(router, robots[0])
            watch = FleetWatch(bus, robots)
            while len(watch.truth) < len(robots):
                time.sleep(0.1)
            if spec.hint_pose:
                for r in robots:
                    t = watch.truth[r]
                    hint = {"stamp_ns": time.time_ns(), "x": t["x"], "y": t["y"]}
                    bus.publish(f"kinbot/{r}/pose/hint", "PoseHint", {**hint, "theta": t["theta"]})
            driving = [r for r, g in spec.goals.items() if g is not None]
            waiting = [r for r in driving if r in spec.after_pause]

            def send(r: str) -> None:
                gx, gy = spec.goals[r]  # type: ignore[misc]
                x, y, _ = to_map.apply(gx, gy)
                goal = {"stamp_ns": time.time_ns(), "x": x, "y": y, "id": f"fleet-{r}"}
                bus.publish(f"kinbot/{r}/goal", "Goal", goal)  # type: ignore[union-attr]
                say(f"{r}: goal ({x:.2f}, {y:.2f}) in the map frame (world {gx:.2f}, {gy:.2f})")

            for r in driving:
                if r not in waiting:
                    send(r)
            deadline = Deadline(spec.timeout_s)
            to_world = to_map.inverse()
            while not deadline.expired() and not all(
                watch.done(r) for r in driving if r not in killed
            ):
                for r, hit in spec.kills.items():
                    t = watch.truth[r]
                    if r not in killed and hit(*to_world.apply(t["x"], t["y"])[:2]):
                        killed[r] = kill_robot(stack, r)
                        say(f"killed every process of {r} (kill -9), left down")
                for r in list(waiting):
                    other, wait_s = spec.after_pause[r]
                    if watch.paused_for(other) >= wait_s:
                        say(f"{other} paused {wait_s:g} s: {r} drives off")
                        send(r)
                        waiting.remove(r)
                    elif watch.done(other) or other in killed:
                        say(f"{other} ended before it paused: {r} gets no goal")
                        waiting.remove(r)
                        driving.remove(r)
                time.sleep(0.1)
            time.sleep(1.0)
        finally:
            if bus is not None:
                bus.close()
            stack.close()
    scores = {r: scoring.score(scoring.load(mcap, r)) for r in robots}
    (mcap.with_suffix(".json")).write_text(
        json.dumps({r: s.as_dict() for r, s in scores.items()}, indent=2)
    )
    return FleetResult(scores, mcap, log_path, ready_s, killed)


def kill_robot(stack: Stack, robot: str) -> float:
    """Every per-robot node of `robot` (`<node>@<robot>`) SIGKILLed for good; the wall time of
    the kill (s)."""
    t = time.time()
    stack.sup.kill([c.name for c in stack.sup.children if c.name.endswith(f"@{robot}")])
    return t
