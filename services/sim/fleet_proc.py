"""A fleet's robots, each in a process of its own: its plant and firmware loop, its camera and
its bus session, so that one robot's rendering never holds up another robot's serial replies
(in one process the robots share one interpreter lock: with three, the plants' truth came at
45 ms instead of 20 ms at the 99th percentile, against the gateway's 60 ms reply timeout).

The simulator's process (`Fleet`) starts one `Member` per robot and shares with them, in shared
memory: every robot's world pose (each member writes its own, reads the others' for the bodies
its camera sees and its footprint touches), the actors' clock origin (time.monotonic, the same
in every process) and per-robot counters (truth samples, frames, collisions, plant overruns).
A member that dies ends the simulator (the launcher restarts it whole).
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.bus import open_bus
from common.messages import SimControl, Truth
from common.service import setup_logging
from services.sim.actors import RobotBody
from services.sim.frames import Rigid2D
from services.sim.main import RobotSim, SimConfig, teleport_pose
from services.sim.world import load_world

COUNTS = 4  # per robot: truth samples, frames, collisions, plant overruns
Pose = tuple[float, float, float]


@dataclass(frozen=True)
class BusSpec:
    """How a member joins the bus (the simulator's own flags)."""

    connect: tuple[str, ...] = ()
    config: str | None = None
    overrides: tuple[str, ...] = ()


@dataclass(frozen=True)
class MemberSpec:
    cfg: SimConfig
    world: str
    robots: tuple[tuple[str, Pose], ...]  # the whole fleet, placed
    index: int  # this member's robot
    bus: BusSpec
    parent_pid: int
    log_level: str = "INFO"


class _Ctx:
    """The part of a service context a `RobotSim` uses."""

    def __init__(self, bus: Any, log: logging.Logger, stop: threading.Event) -> None:
        self.bus, self.log, self.stop = bus, log, stop

    def wait(self, timeout_s: float | None = None) -> bool:
        return self.stop.wait(timeout_s)


class Member:
    """One robot's simulation in its own process: the `Host` of its `RobotSim`."""

    fleet = True

    def __init__(self, spec: MemberSpec, shared: dict[str, Any], bus: Any, log: logging.Logger):
        self.spec, self.shared, self.cfg = spec, shared, spec.cfg
        self.stop = threading.Event()
        self.ctx = _Ctx(bus, log, self.stop)
        self.world = load_world(spec.world)
        self.to_map = Rigid2D.world_to_map(self.cfg.map_frame) if self.cfg.map_frame else Rigid2D()
        name, pose = spec.robots[spec.index]
        others = tuple(
            RobotBody(other, self._pose_of(j))
            for j, (other, _) in enumerate(spec.robots)
            if j != spec.index
        )
        view = dataclasses.replace(self.world, actors=self.world.actors + others)
        self.robot = RobotSim(self, name, spec.index, pose, view, link_pid=spec.parent_pid)
        self._put_pose(spec.index, pose)

    def _pose_of(self, j: int) -> Any:
        poses = self.shared["poses"]
        return lambda: (poses[3 * j], poses[3 * j + 1], poses[3 * j + 2])

    def _put_pose(self, i: int, pose: Pose) -> None:
        self.shared["poses"][3 * i : 3 * i + 3] = list(pose)

    def actor_time(self) -> float:
        return (time.monotonic() - self.shared["epoch"].value) * self.cfg.time_scale

    def restart_actors(self) -> None:
        self.shared["epoch"].value = time.monotonic()
        self.ctx.log.info("actors restarted")

    def teleport_pose(self, msg: SimControl) -> Pose:
        return teleport_pose(self.world, self.to_map, msg)

    def on_robot_truth(self, index: int, truth: Truth) -> None:
        self._put_pose(index, (truth["x"], truth["y"], truth["theta"]))
        self.shared["counts"][COUNTS * index] += 1

    def run(self) -> None:
        r, counts, base = self.robot, self.shared["counts"], COUNTS * self.spec.index
        r.plant.start()
        r.plant.add_truth_callback(r.on_truth)
        renderer = threading.Thread(target=r.render_loop, name="kinect", daemon=True)
        renderer.start()
        beat = 0
        try:
            while not self.stop.wait(0.2):
                counts[base + 1 : base + 4] = [r.frames, r.collisions, r.plant.overruns]
                if self.shared["stop"].is_set() or os.getppid() != self.spec.parent_pid:
                    self.stop.set()
                beat += 1
                if beat % 5 == 1:
                    r.serial_pub.put(r.serial_msg())
        finally:
            self.stop.set()
            renderer.join(1.0)
            r.plant.stop()


def member_main(spec: MemberSpec, shared: dict[str, Any]) -> None:
    """A member process: its own logging and bus session, until the fleet stops."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the simulator stops the members
    log = setup_logging("sim", spec.log_level)
    b = spec.bus
    bus = open_bus(b.connect, spec.robots[spec.index][0], b.config, (), b.overrides)
    try:
        member = Member(spec, shared, bus, log)
        signal.signal(signal.SIGTERM, lambda *_: member.stop.set())
        member.run()
    finally:
        bus.close()


class Fleet:
    """The members of a fleet, seen from the simulator's process."""

    def __init__(
        self,
        cfg: SimConfig,
        world: str,
        robots: list[tuple[str, Pose]],
        bus: BusSpec,
        log_level: str,
    ) -> None:
        ctx = mp.get_context("spawn")  # a fresh interpreter: no zenoh session or thread forked
        n = len(robots)
        self.robots = robots
        self.shared = {
            "poses": ctx.Array("d", 3 * n, lock=False),
            "counts": ctx.Array("q", COUNTS * n, lock=False),
            "epoch": ctx.Value("d", time.monotonic(), lock=False),
            "stop": ctx.Event(),
        }
        me = os.getpid()
        self.ports = [f"/tmp/kinbot-{name}-{me}-uart" for name, _ in robots]
        self.procs = [
            ctx.Process(
                target=member_main,
                args=(MemberSpec(cfg, world, tuple(robots), i, bus, me, log_level), self.shared),
                name=f"sim-{name}",
                daemon=True,
            )
            for i, (name, _) in enumerate(robots)
        ]

    def start(self) -> None:
        for p in self.procs:
            p.start()

    def count(self, i: int, k: int) -> int:
        return int(self.shared["counts"][COUNTS * i + k])

    def all_truth(self) -> bool:
        return all(self.count(i, 0) > 0 for i in range(len(self.robots)))

    def dead(self) -> str | None:
        """The first member that has ended, with its exit code, if any."""
        for (name, _), p in zip(self.robots, self.procs, strict=True):
            if not p.is_alive():
                return f"robot {name}'s simulation ended (exit {p.exitcode})"
        return None

    def stats(self) -> dict[str, Any]:
        per = {
            name: {
                "frames": self.count(i, 1),
                "collisions": self.count(i, 2),
                "plant_overruns": self.count(i, 3),
                "port": self.ports[i],
            }
            for i, (name, _) in enumerate(self.robots)
        }
        first = per[self.robots[0][0]]
        return {**first, "collisions": sum(p["collisions"] for p in per.values()), "robots": per}

    def stop(self) -> None:
        self.shared["stop"].set()
        for p in self.procs:
            p.join(3.0)
        for p in self.procs:
            if p.is_alive():
                p.terminate()
                p.join(1.0)
        for port in self.ports:  # a member killed before its cleanup leaves its link behind
            Path(port).unlink(missing_ok=True)
