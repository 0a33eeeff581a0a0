"""One complete mission in the simulator: every service as a real process over its own router.

`run_mission(spec)` builds the map from a raw scan when needed, starts the router, the
simulator, every service and the recorder, sends the goal, restarts the actors' clock when the
robot has driven past `actors_at_x`, waits for the navigator to arrive or fail, stops
everything (the recording is finalised), and scores the run from its MCAP file.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.bus import Bus, ZenohTransport, zenoh_config
from services.demo import score as scoring
from services.launch.supervisor import Child, Supervisor
from services.sim.frames import Rigid2D

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ["sim", "map_store", "depth_capture", "motor_gateway", "localiser", "planner",
            "obstacle_watch", "navigator", "recorder"]  # fmt: skip


@dataclass
class MissionSpec:
    world: str = "worlds/mission.yaml"
    map_world: str = "default"  # the static site the raw scan is made of
    goal: tuple[float, float] = (10.5, 3.6)  # world frame of the simulator (m)
    out_dir: Path = ROOT / "runs" / "demo"
    map_dir: Path = ROOT / "maps" / "default"
    scan_points: int = 3_000_000
    # restart the actors' clock once the robot's world x passes this (None: at once)
    actors_at_x: float | None = 4.6
    timeout_s: float = 300.0
    robot: str = "r1"
    site: str = "lab"
    camera_width: int = 320
    seed: int = 0
    sim_args: list[str] = field(default_factory=list)
    # (seconds of driving, process name): SIGKILL that process once the navigator has been
    # driving that long (fault scenarios)
    kill: tuple[float, str] | None = None
    quiet: bool = False


@dataclass
class MissionResult:
    score: scoring.MissionScore
    recording: Path
    report: Path | None
    log: Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ensure_map(spec: MissionSpec, say: Callable[[str], None]) -> Path:
    """The map folder of `map_world`, built from a fresh raw scan unless it is up to date."""
    world_file = ROOT / "worlds" / f"{spec.map_world}.yaml"
    meta = spec.map_dir / "meta.json"
    scan = spec.map_dir.parent / f"{spec.map_dir.name}.scan.ply"
    stamp = spec.map_dir / "world.sha256"
    from services.map_store.mapfolder import sha256_file

    want = f"{sha256_file(world_file)} {spec.scan_points}"
    if meta.exists() and stamp.exists() and stamp.read_text() == want:
        say(f"map {spec.map_dir} is up to date")
        return spec.map_dir
    spec.map_dir.parent.mkdir(parents=True, exist_ok=True)
    say(f"raw scan of {spec.map_world} ({spec.scan_points} points) -> {scan}")
    subprocess.run([sys.executable, "-m", "services.sim", "scan", spec.map_world, "--points",
                    str(spec.scan_points), "--out", str(scan), "--seed", str(spec.seed)], check=True)  # fmt: skip
    say(f"map pipeline {scan} -> {spec.map_dir}")
    subprocess.run([sys.executable, "-m", "services.map_store", "build", str(scan), "--out",
                    str(spec.map_dir), "--force"], check=True)  # fmt: skip
    stamp.write_text(want)
    return spec.map_dir


def _children(spec: MissionSpec, router: str, mcap: Path, state: Path) -> list[Child]:
    py = sys.executable
    bus = ["--connect", router, "--robot", spec.robot]
    site = ["--set", f"site={spec.site}"]
    cmds: dict[str, list[str]] = {
        "router": ["-m", "common.router", "--listen", router],
        "sim": ["-m", "services.sim", "run", "--world", spec.world, *bus, "--set", f"map_frame={spec.map_dir}",
                "--set", f"camera_width={spec.camera_width}", "--set", f"seed={spec.seed}", *spec.sim_args],
        "map_store": ["-m", "services.map_store", "serve", "--map", str(spec.map_dir), "--state", str(state),
                      *bus, *site],
        "depth_capture": ["-m", "services.depth_capture", *bus],
        "motor_gateway": ["-m", "services.motor_gateway", *bus],
        "localiser": ["-m", "services.localiser", "serve", *bus, *site],
        "planner": ["-m", "services.planner", "serve", *bus, *site],
        "obstacle_watch": ["-m", "services.obstacle_watch", *bus, *site],
        "navigator": ["-m", "services.navigator", *bus, *site],
        "recorder": ["-m", "services.recorder", "record", "--out", str(mcap), *bus],
    }  # fmt: skip
    # the recorder must not be restarted into the same file, and a killed service stays dead
    return [Child(n, [py, *c], restart=n not in ("recorder",)) for n, c in cmds.items()]


def _bus(router: str, robot: str) -> Bus:
    import argparse

    ns = argparse.Namespace(config=None, connect=[router], listen=None, cfg=[], robot=robot)
    return Bus(ZenohTransport(zenoh_config(ns)), robot)


class Watch:
    """What the orchestrator needs to see live: truth, nav state, motor state."""

    def __init__(self, bus: Bus, robot: str, quiet: bool = False) -> None:
        self.quiet = quiet
        self.truth: dict[str, Any] | None = None
        self.nav: dict[str, Any] | None = None
        self.motor: list[tuple[float, dict[str, Any]]] = []
        self.moving_since_kill: float | None = None
        self._lock = threading.Lock()
        bus.subscribe(f"kinbot/sim/{robot}/truth", "Truth", lambda m, k: setattr(self, "truth", m))
        bus.subscribe(f"kinbot/{robot}/nav/state", "NavState", self._on_nav)

    def _on_nav(self, m: dict[str, Any], _k: str) -> None:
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
    stamp = time.strftime("%Y%m%d-%H%M%S")
    mcap = spec.out_dir / f"mission-{stamp}.mcap"
    state = spec.out_dir / f"mapstate-{stamp}"
    log_path = spec.out_dir / f"mission-{stamp}.log"
    log = open(log_path, "w")

    class Tee:
        def write(self, s: str) -> None:
            log.write(s)
            if not spec.quiet:
                sys.stdout.write(s)

        def flush(self) -> None:
            log.flush()
            sys.stdout.flush()

        def isatty(self) -> bool:
            return False

    children = _children(spec, router, mcap, state)
    sup = Supervisor(children, out=Tee())  # type: ignore[arg-type]
    stop, ready = threading.Event(), threading.Event()
    runner = threading.Thread(target=sup.run, args=(stop, ready), daemon=True)
    runner.start()
    ready.wait(30)
    try:
        bus = _bus(router, spec.robot)
    except BaseException:
        stop.set()  # never leave the services running
        runner.join(30)
        log.close()
        raise
    final_map = None
    killed_at: float | None = None
    try:
        say(f"router {router}; waiting for {len(SERVICES) - 1} services")
        deadline = time.monotonic() + 90
        want = {f"kinbot/{spec.robot}/health/{n}" for n in SERVICES}
        while time.monotonic() < deadline:
            alive = set(bus.alive(f"kinbot/{spec.robot}/health/*", 1.0))
            if want <= alive:
                break
            time.sleep(0.5)
        else:
            raise RuntimeError(f"services not up after 90 s: missing {sorted(want - alive)}")
        watch = Watch(bus, spec.robot, spec.quiet)
        while watch.truth is None:
            time.sleep(0.1)
        time.sleep(1.0)  # the recorder sees the goal too
        say(
            f"goal ({goal_x:.2f}, {goal_y:.2f}) in the map frame (world {spec.goal[0]:.2f}, {spec.goal[1]:.2f})"
        )
        bus.publish(f"kinbot/{spec.robot}/goal", "Goal",
                    {"stamp_ns": time.time_ns(), "x": goal_x, "y": goal_y, "id": "demo"})  # fmt: skip
        t_goal = time.monotonic()
        actors_started = spec.actors_at_x is None
        driving_since: float | None = None
        while time.monotonic() - t_goal < spec.timeout_s:
            time.sleep(0.05)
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
                driving_since = driving_since or time.monotonic()
            else:
                driving_since = None
            if (spec.kill and killed_at is None and driving_since is not None
                    and time.monotonic() - driving_since >= spec.kill[0]):  # fmt: skip
                target = next(c for c in children if c.name == spec.kill[1])
                target.restart = False
                if target.proc is not None:
                    target.proc.kill()
                killed_at = time.monotonic()
                say(f"killed {spec.kill[1]}")
            if (
                nav is not None
                and nav["state"] in ("arrived", "failed")
                and nav.get("goal_id") == "demo"
            ):
                break
            # the stop after a kill is scored from the recording: a few seconds of it suffice
            if killed_at is not None and time.monotonic() - killed_at > 4.0:
                break
        replies = bus.get(
            f"kinbot/site/{spec.site}/map", "Map", {"layers": ["occ"]}, "MapRequest", 3.0
        )
        if replies and replies[0].msg is not None:
            from common.gridmap import GridMap

            m = replies[0].msg
            final_map = GridMap(m["occ"], m["resolution_m"], tuple(m["origin"]), m["version"])
        time.sleep(1.0)
    finally:
        bus.close()
        stop.set()
        runner.join(30)
        log.close()
    rec = scoring.load(mcap, spec.robot)
    sc = scoring.score(rec)
    report = None
    try:
        from services.demo.report import draw
        from services.map_store.mapfolder import load_map_folder

        base = load_map_folder(spec.map_dir).grid
        report = draw(base, final_map, rec, sc, mcap.with_suffix(".png"))
    except Exception as e:  # noqa: BLE001 - a report that cannot be drawn must not hide the score
        say(f"no report: {e}")
    (mcap.with_suffix(".json")).write_text(json.dumps(sc.as_dict(), indent=2))
    return MissionResult(sc, mcap, report, log_path)
