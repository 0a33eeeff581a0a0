"""One complete mission in the simulator: every service as a real process over its own router.

`run_mission(spec)` builds the map from a raw scan when needed, starts the router, the
simulator, every service and the recorder, sends the goal, restarts the actors' clock when the
robot has driven past `actors_at_x`, waits for the navigator to arrive or fail, stops
everything (the recording is finalised), and scores the run from its MCAP file.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.bus import Bus, Reply, open_bus
from common.messages import Map, MotorState, NavState, Truth
from common.paths import ROOT
from common.router import free_port
from common.waiting import Deadline
from evaluation.demo import score as scoring
from services.launch.bringup import NotReady, Stack
from services.launch.graph import load_profile
from services.launch.naming import fresh_recording
from services.map_store import default_map
from services.sim.frames import Rigid2D


@dataclass
class MissionSpec:
    world: str = "worlds/mission.yaml"
    map_world: str = "default"  # the static site the raw scan is made of
    goal: tuple[float, float] = (10.5, 3.6)  # world frame of the simulator (m)
    out_dir: Path = ROOT / "runs" / "demo"
    map_dir: Path = ROOT / "maps" / "default"
    # map_dir is a map folder made elsewhere (the mapper's 3-D scan of a drive, ...): used as it
    # is, never rebuilt from a raw scan of map_world
    prebuilt_map: bool = False
    raw_scan_points: int = 3_000_000
    # restart the actors' clock once the robot's world x passes this (None: at once)
    actors_at_x: float | None = 4.6
    timeout_s: float = 300.0  # from the goal to arrival
    ready_timeout_s: float = 300.0  # from the start to every node ready
    robot: str = "r1"
    site: str = "lab"
    camera_width: int = 320
    seed: int = 0
    sim_args: list[str] = field(default_factory=list)
    # (seconds of driving, node name): SIGKILL that node once the navigator has been driving
    # that long in total; the launcher restarts it, as `make up` does (fault scenarios)
    kills: list[tuple[float, str]] = field(default_factory=list)
    # start every node after a random delay in [0, max_delay_s] seeded by this, needs ignored
    shuffle_seed: int | None = None
    max_delay_s: float = 10.0
    quiet: bool = False
    console_port: int = 0  # 0: any free port


@dataclass
class MissionResult:
    score: scoring.MissionScore
    recording: Path
    report: Path | None
    log: Path
    ready_s: float = 0.0  # start to every node ready
    recoveries: dict[str, float | None] = field(default_factory=dict)  # node -> s to ready again
    faults: list[tuple[str, float]] = field(default_factory=list)  # (node, wall time s of its kill)
    goal_s: float = 0.0  # wall time the goal was sent (s)
    answered: dict[str, bool] = field(default_factory=dict)  # declared queryable -> it answered


class MissionError(RuntimeError):
    """The mission could not run (a node never got ready): the message says which and why."""


def ensure_map(spec: MissionSpec, say: Callable[[str], None]) -> Path:
    if spec.prebuilt_map:
        from services.map_store.mapfolder import MapFolderError, load_map_folder

        try:
            load_map_folder(spec.map_dir)
        except MapFolderError as e:
            raise MissionError(str(e)) from None
        say(f"map {spec.map_dir} (made elsewhere)")
        return spec.map_dir
    return default_map.ensure_map(
        spec.map_dir, say, spec.map_world, spec.raw_scan_points, spec.seed
    )


def stack_for(spec: MissionSpec, router: str, mcap: Path, state: Path, out: Any) -> Stack:
    """The all-in-one profile of the process graph with the mission's world, map and recording."""
    values = {
        "router": router,
        "robot": spec.robot,
        "site": spec.site,
        "world": spec.world,
        "map": str(spec.map_dir),
        "state": str(state),
        "recording": str(mcap),
    }
    extra = {
        "sim": [
            "--set",
            f"camera_width={spec.camera_width}",
            "--set",
            f"seed={spec.seed}",
            *spec.sim_args,
        ],
        # a port of its own, so that missions and `make up` can run side by side
        "console": ["--set", f"port={spec.console_port or free_port()}"],
    }
    return Stack(
        load_profile("all-in-one"),
        values,
        out=out,
        extra=extra,
        shuffle_seed=spec.shuffle_seed,
        max_delay_s=spec.max_delay_s,
    )


class Tee:
    """The nodes' output into the run's log file, and on stdout unless `quiet`."""

    def __init__(self, log: Any, quiet: bool) -> None:
        self.log, self.quiet = log, quiet

    def write(self, s: str) -> None:
        self.log.write(s)
        if not self.quiet:
            sys.stdout.write(s)

    def flush(self) -> None:
        self.log.flush()
        sys.stdout.flush()

    def isatty(self) -> bool:
        return False


class Watch:
    """What the orchestrator needs to see live: truth, nav state, motor state."""

    def __init__(self, bus: Bus, robot: str, quiet: bool = False) -> None:
        self.quiet = quiet
        self.truth: Truth | None = None
        self.nav: NavState | None = None
        self.motor: list[tuple[float, MotorState]] = []
        self.moving_since_kill: float | None = None
        self._lock = threading.Lock()
        bus.subscribe(f"kinbot/sim/{robot}/truth", "Truth", lambda m, k: setattr(self, "truth", m))
        bus.subscribe(f"kinbot/{robot}/nav/state", "NavState", self._on_nav)

    def _on_nav(self, m: NavState, _k: str) -> None:
        with self._lock:
            if not self.quiet and (self.nav is None or m["state"] != self.nav["state"]):
                print(f"{'mission':>14} | nav: {m['state']} {m.get('reason', '')}", flush=True)
            self.nav = m


def run_mission(spec: MissionSpec) -> MissionResult:
    def say(text: str) -> None:
        if not spec.quiet:
            print(f"{'mission':>14} | {text}", flush=True)

    spec.out_dir.mkdir(parents=True, exist_ok=True)
    ensure_map(spec, say)
    to_map = Rigid2D.world_to_map(spec.map_dir)  # truth and goals are in the map's frame
    goal_x, goal_y, _ = to_map.apply(*spec.goal)
    router = f"tcp/127.0.0.1:{free_port()}"
    mcap = fresh_recording(spec.out_dir, "mission")  # never another run's name
    stamp = mcap.stem.removeprefix("mission-")
    state = spec.out_dir / f"state-{stamp}"
    log_path = mcap.with_suffix(".log")
    log = open(log_path, "w")

    stack = stack_for(spec, router, mcap, state, Tee(log, spec.quiet))
    final_map = None
    recoveries: dict[str, float | None] = {}
    faults: list[tuple[str, float]] = []
    ready_s, goal_s = 0.0, 0.0
    answered: dict[str, bool] = {}
    bus: Bus | None = None
    try:
        ready_s = start_ready(stack, spec.ready_timeout_s, say, f"router {router}; starting")
        bus = open_bus(router, spec.robot)
        answered = probe_answers(stack, bus)
        watch = Watch(bus, spec.robot, spec.quiet)
        while watch.truth is None:
            time.sleep(0.1)
        say(
            f"goal ({goal_x:.2f}, {goal_y:.2f}) in the map frame (world {spec.goal[0]:.2f}, {spec.goal[1]:.2f})"
        )
        goal = {"stamp_ns": time.time_ns(), "x": goal_x, "y": goal_y, "id": "demo"}
        bus.publish(f"kinbot/{spec.robot}/goal", "Goal", goal)
        mission, goal_s = Deadline(spec.timeout_s), time.time()
        actors_started = spec.actors_at_x is None
        driven_s, last_tick = 0.0, time.monotonic()
        kills = sorted(spec.kills)
        killed: dict[str, float] = {}
        while not mission.expired():
            time.sleep(0.05)
            now = time.monotonic()
            tr = watch.truth
            world_x = to_map.inverse().apply(tr["x"], tr["y"])[0] if tr is not None else -math.inf
            if not actors_started and world_x >= (spec.actors_at_x or 0):
                bus.publish(
                    f"kinbot/sim/{spec.robot}/control", "SimControl", {"op": "restart_actors"}
                )
                actors_started = True
                say(f"actors started at world x = {world_x:.2f} m")
            nav = watch.nav
            if nav is not None and nav["state"] == "driving":
                driven_s += now - last_tick
            last_tick = now
            recovering = [n for n in killed if n not in recoveries]
            if kills and driven_s >= kills[0][0] and not recovering:
                name = kills.pop(0)[1]
                killed[name] = kill_node(stack, name)
                faults.append((name, time.time()))
                say(f"killed {name} (kill -9) after {driven_s:.1f} s of driving")
            for name, t_kill in list(killed.items()):
                c = stack.child(name)
                if name not in recoveries and c.ready_at is not None and c.ready_at > t_kill:
                    recoveries[name] = c.ready_at - t_kill
                    say(f"{name} ready again {recoveries[name]:.1f} s after its kill")
            if (
                nav is not None
                and nav["state"] in ("arrived", "failed")
                and nav.get("goal_id") == "demo"
            ):
                break
        for name in killed:
            recoveries.setdefault(name, None)
        replies: list[Reply[Map]] = bus.get(
            f"kinbot/site/{spec.site}/map", "Map", {"layers": ["occ"]}, "MapRequest", 3.0
        )
        if replies and replies[0].msg is not None:
            from common.gridmap import GridMap

            m = replies[0].msg
            ox, oy = m["origin"]
            final_map = GridMap(m["occ"], m["resolution_m"], (ox, oy), m["version"])
        time.sleep(1.0)
    finally:
        if bus is not None:
            bus.close()
        stack.close()
        log.close()
    rec = scoring.load(mcap, spec.robot)
    sc = scoring.score(rec)
    report = None
    try:
        from evaluation.demo.report import draw
        from services.map_store.mapfolder import load_map_folder

        base = load_map_folder(spec.map_dir).grid
        report = draw(base, final_map, rec, sc, mcap.with_suffix(".png"))
    except Exception as e:  # noqa: BLE001 - a report that cannot be drawn must not hide the score
        say(f"no report: {e}")
    (mcap.with_suffix(".json")).write_text(json.dumps(sc.as_dict(), indent=2))
    return MissionResult(sc, mcap, report, log_path, ready_s, recoveries, faults, goal_s, answered)


def start_ready(stack: Stack, timeout_s: float, say: Callable[[str], None], what: str) -> float:
    """Start `stack` and wait until every node is ready (s); MissionError names those not."""
    stack.start()
    say(f"{what} {len(stack.sup.children)} nodes in dependency order")
    try:
        ready_s = stack.wait_ready(timeout_s)
    except NotReady as e:
        raise MissionError(str(e)) from None
    say(f"every node ready after {ready_s:.1f} s")
    return ready_s


def probe_answers(stack: Stack, bus: Bus) -> dict[str, bool]:
    """Ask every queryable the graph declares, with no request: any reply (an answer or a
    refusal of the empty request) shows the node declared it."""
    out = {}
    for node in stack.graph.nodes.values():
        for key in node.keys("answers", stack.readiness.values):
            # twice: one query in a busy second may go unanswered (seen once, from the localiser)
            out[key] = any(bool(bus.transport.get(key, None, 2.0)) for _ in range(2))
    return out


def kill_node(stack: Stack, name: str) -> float:
    """SIGKILL `name` and wait for its death; the monotonic time of death (s)."""
    c = stack.child(name)
    p = c.proc
    if p is not None and p.poll() is None:
        p.kill()
        p.wait()
    # only now: while it lived, the supervisor could still see it ready
    c.ready_at = None  # ready again once its restart holds the token
    return time.monotonic()
