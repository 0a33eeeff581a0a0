"""`run`: the simulator service — plant + real firmware behind a pty, virtual Kinect, truth.

    python -m services.sim run [--world default_mission] [bus flags] [--set camera_width=640]

Outputs (simulator-only keys, read by depth_capture's sim driver, the motor gateway's port
discovery and the evaluators):
- `kinbot/sim/<robot>/depth` DepthFrame at `depth_rate_hz`, rendered from the true pose;
- `kinbot/sim/<robot>/truth` Truth at `truth_hz` while the robot moves and for its first second
  standing, then at `truth_idle_hz` (every sample is still checked for collisions);
- `kinbot/sim/<robot>/collision` Collision when the footprint touches the world (and every
  second while it does);
- `kinbot/sim/<robot>/serial` SerialPort: published at start and answered as a queryable.
Input: `kinbot/sim/<robot>/control` SimControl (teleport = kidnap; restart_actors).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from common import service
from common.bus import Publisher
from common.errors import ConfigError, ValidationError
from common.fleet import check_name, parse_robots
from common.geometry import wrap_angle
from common.messages import Collision, DepthFrame, SerialPort, SimControl, Truth
from common.service import Context
from services.sim.firmware_lib import Mode
from services.sim.fleet import fleet_poses
from services.sim.frames import Rigid2D
from services.sim.kinect import Intrinsics, Mount, NoiseModel, VirtualKinect
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim
from services.sim.world import World, load_world
from services.sim.world_collision import (
    CollisionChecker,
    Contacts,
    Footprint,
    collision_message,
    walked_into,
)
from services.sim.world_geometry import points_in_polygon

if TYPE_CHECKING:
    from services.sim.fleet_proc import BusSpec, Fleet


@dataclass(frozen=True)
class SimConfig:
    world: str = "default_mission"
    start_x: float = math.nan  # NaN: the world's start_pose
    start_y: float = math.nan
    start_theta: float = math.nan
    camera_width: int = 320  # 640 or 320
    depth_rate_hz: float = 30.0
    camera_height_m: float = 0.25
    camera_forward_m: float = 0.0
    truth_hz: float = 50.0
    # while the pose has stood still for a second: a standing robot's truth repeated 50 times a
    # second was most of what the recorder and the router handled
    truth_idle_hz: float = 5.0
    seed: int = 0
    slip_std: float = 0.002  # per-step ground/wheel travel noise, so odometry drifts
    speed_noise_std: float = 0.01
    motor_mismatch_std: float = 0.01
    thesis_protocol: bool = False  # run the firmware in the thesis' protocol mode
    link_path: str = ""  # stable symlink to the pty; "" = /tmp/kinbot-<robot>-<pid>-uart
    time_scale: float = 1.0
    # a map folder built from this world's raw scan: truth, collisions and teleports are then
    # in that map's frame (the frame the robot localises in); "" = the world frame
    map_frame: str = ""
    # a fleet: these robots (names); () = the world's `robots:` list, else the bus's robot
    robots: tuple[str, ...] = ()


class Host(Protocol):
    """What a `RobotSim` needs of the simulation it runs in (this process's `Simulator`, or a
    fleet member's process, `fleet_proc.Member`)."""

    cfg: SimConfig
    ctx: Any  # bus, log, stop, wait(s)
    fleet: bool
    to_map: Rigid2D

    def actor_time(self) -> float: ...
    def restart_actors(self) -> None: ...
    def teleport_pose(self, msg: SimControl) -> tuple[float, float, float]: ...
    def on_robot_truth(self, index: int, truth: Truth) -> None: ...


class TruthGate:
    """Whether a truth sample goes out: every one that moved and every one of the first
    `settle_s` standing (a stop and how long it lasted are figures the evaluators read off the
    samples, and a short stop may be all a router restart left to the recording), then
    `idle_hz` a second while the pose stands, so a subscriber still sees the robot standing."""

    EPS = 1e-9  # m and rad: a standing plant's pose does not change at all

    def __init__(self, idle_hz: float, settle_s: float = 1.0) -> None:
        if not idle_hz > 0:
            raise ConfigError(f"sim.truth_idle_hz must be > 0, got {idle_hz}")
        self.period_ns = int(1e9 / idle_hz)
        self.settle_ns = int(settle_s * 1e9)
        self.last: tuple[float, float, float] | None = None
        self.moved_ns = 0  # stamp of the last sample that moved
        self.sent_ns = 0

    def due(self, pose: tuple[float, float, float], stamp_ns: int) -> bool:
        last, self.last = self.last, pose
        if last is None or math.dist(pose, last) > self.EPS:
            self.moved_ns = stamp_ns
        settling = stamp_ns - self.moved_ns <= self.settle_ns
        if settling or stamp_ns - self.sent_ns >= self.period_ns:
            self.sent_ns = stamp_ns
            return True
        return False


class RobotSim:
    """One robot of the simulation: its plant with the firmware behind its own pty, its own
    virtual Kinect and collision check, on its own keys (`kinbot/sim/<robot>/...`). `world` is
    the site as this robot sees it: the other robots of the fleet are actors in it."""

    def __init__(
        self,
        sim: Host,
        robot: str,
        index: int,
        pose: tuple[float, float, float],
        world: World,
        link_pid: int = 0,  # the simulator's process id for the pty's name (0: this one's)
    ) -> None:
        cfg, ctx = sim.cfg, sim.ctx
        self.sim, self.robot, self.index, self.cfg, self.ctx = sim, robot, index, cfg, ctx
        self.world = world
        self.tag = f"{robot}: " if sim.fleet else ""  # log lines of a fleet name the robot
        seed = cfg.seed + index  # each robot its own noise, the first one's as before
        pcfg = PlantConfig(
            slip_std=cfg.slip_std,
            speed_noise_std=cfg.speed_noise_std,
            motor_mismatch_std=cfg.motor_mismatch_std,
            seed=seed,
            mode=Mode.THESIS if cfg.thesis_protocol else Mode.SAFE,
        )
        # the process id in the name: two simulators of the same robot (two runs on one
        # machine) must not take over each other's serial link; the gateway asks for the path
        pid = link_pid or os.getpid()
        link = (cfg.link_path if index == 0 else "") or f"/tmp/kinbot-{robot}-{pid}-uart"
        self.plant = PlantSim(pcfg, pose, link, cfg.time_scale, cfg.truth_hz)
        self.kinect = VirtualKinect(
            world,
            Intrinsics.kinect(cfg.camera_width),
            Mount(height_m=cfg.camera_height_m, forward_m=cfg.camera_forward_m, pitch_rad=0.0),
            NoiseModel(),
            seed=seed,
        )
        self.collider = CollisionChecker(world, Footprint())
        self.frames = 0
        self.collisions = 0
        self.truths = 0
        self.truth_gate = TruthGate(cfg.truth_idle_hz)
        self.contacts = Contacts()
        bus, key = ctx.bus, f"kinbot/sim/{robot}"
        self.depth_pub: Publisher[DepthFrame] = bus.publisher(f"{key}/depth", "DepthFrame")
        self.truth_pub: Publisher[Truth] = bus.publisher(f"{key}/truth", "Truth")
        self.collision_pub: Publisher[Collision] = bus.publisher(f"{key}/collision", "Collision")
        self.serial_pub: Publisher[SerialPort] = bus.publisher(f"{key}/serial", "SerialPort")
        bus.queryable(f"{key}/serial", "SerialPort", lambda *_: self.serial_msg())
        bus.subscribe(f"{key}/control", "SimControl", self.on_control)

    def serial_msg(self) -> SerialPort:
        return {"stamp_ns": time.time_ns(), "path": self.plant.port}

    def on_control(self, msg: SimControl, key: str) -> None:
        if msg["op"] == "teleport":
            try:
                pose = self.sim.teleport_pose(msg)
            except ValidationError as e:
                self.ctx.bus.counters.reject(key, e)
                return
            self.ctx.log.info(
                "%steleport to (%.2f, %.2f, %.2f)", self.tag, msg["x"], msg["y"], msg["theta"]
            )
            self.plant.teleport(*pose)
        elif msg["op"] == "restart_actors":
            self.sim.restart_actors()

    def on_truth(self, truth: Truth) -> None:
        """`truth` is in the world frame; what is published is in the output frame."""
        x, y, th = self.sim.to_map.apply(truth["x"], truth["y"], truth["theta"])
        if self.truth_gate.due((x, y, th), truth["stamp_ns"]):
            self.truth_pub.put({"stamp_ns": truth["stamp_ns"], "x": x, "y": y, "theta": th})
        self.truths += 1
        self.sim.on_robot_truth(self.index, truth)
        t = self.sim.actor_time()
        pose = (truth["x"], truth["y"], truth["theta"])
        hits = self.collider.check(*pose, t)
        twist = self.plant.twist() if hits else (0.0, 0.0)
        fp = self.collider.footprint
        by_actor = self.contacts.update(
            hits,
            time.monotonic(),
            lambda: all(walked_into(self.world, h, t, pose, twist, fp) for h in hits),
        )
        if by_actor is not None:
            self.collisions += 1
            msg = collision_message(hits, truth["stamp_ns"], x, y, th, by_actor)
            self.ctx.log.warning("%scollision: %s", self.tag, msg["what"])
            self.collision_pub.put(msg)

    def render_loop(self) -> None:
        period = 1.0 / self.cfg.depth_rate_hz
        nxt = time.monotonic()
        while not self.ctx.stop.is_set():
            x, y, th = self.plant.truth()
            frame = self.kinect.render(
                x, y, th, self.sim.actor_time(), stamp_ns=time.time_ns(), seq=self.frames
            )
            self.depth_pub.put(frame)
            self.frames += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:  # fell behind: skip ahead rather than burst
                nxt = time.monotonic()
            elif self.ctx.wait(max(0.0, delay)):
                break

    def stats(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "collisions": self.collisions,
            "plant_overruns": self.plant.overruns,
            "port": self.plant.port,
        }


class Simulator:
    """The site's simulation: one world, the scripted actors' clock, and the robots of the fleet
    (`robots`, else the world's `robots:` list, else the bus's robot alone). One robot runs here
    (a `RobotSim`); a fleet's robots each run in a process of their own (`fleet_proc`), each
    robot's body an obstacle in the others' worlds: their cameras see it and touching it is a
    collision."""

    def __init__(
        self, cfg: SimConfig, ctx: Context, world_name: str, bus: BusSpec | None = None
    ) -> None:
        from services.sim.fleet_proc import BusSpec, Fleet  # imports this module

        self.cfg, self.ctx = cfg, ctx
        self.world = load_world(world_name)
        self.to_map = Rigid2D.world_to_map(cfg.map_frame) if cfg.map_frame else Rigid2D()
        self.actor_t0 = 0.0
        self._clock: PlantSim | None = None
        placed = fleet_poses(self.world, self.robot_names(), self.first_pose())
        self.fleet = len(placed) > 1
        self.robots: list[RobotSim] = []
        self.members: Fleet | None = None
        if self.fleet:
            level = logging.getLevelName(ctx.log.getEffectiveLevel())
            self.members = Fleet(cfg, world_name, placed, bus or BusSpec(), level)
        else:
            name, pose = placed[0]
            self.robots.append(RobotSim(self, name, 0, pose, self.world))
            self._clock = self.robots[0].plant

    def robot_names(self) -> list[str]:
        if self.cfg.robots:
            return [check_name(r) for r in self.cfg.robots]
        if self.world.robots:
            return [name for name, _ in self.world.robots]
        return [self.ctx.robot]

    def first_pose(self) -> tuple[float, float, float]:
        """The world's start pose with the config's start_* overrides (the first robot's, when
        the world does not place it)."""
        sx, sy, st = self.world.start_pose or (0.0, 0.0, 0.0)
        c = self.cfg
        return (
            sx if math.isnan(c.start_x) else c.start_x,
            sy if math.isnan(c.start_y) else c.start_y,
            st if math.isnan(c.start_theta) else c.start_theta,
        )

    def actor_time(self) -> float:
        return 0.0 if self._clock is None else self._clock.sim_time() - self.actor_t0

    def restart_actors(self) -> None:
        if self._clock is not None:
            self.actor_t0 = self._clock.sim_time()
        self.ctx.log.info("actors restarted")

    def teleport_pose(self, msg: SimControl) -> tuple[float, float, float]:
        return teleport_pose(self.world, self.to_map, msg)

    def on_robot_truth(self, index: int, truth: Truth) -> None:
        if not self.ctx.is_ready() and all(r.truths for r in self.robots):
            self.ctx.ready()  # world loaded, every pty open, every robot's truth flowing

    def run(self) -> None:
        if self.members is not None:
            self.run_fleet(self.members)
            return
        self.ctx.waiting_for(
            "the firmware pty and the first truth sample"
            if len(self.robots) == 1
            else "the firmware ptys and the first truth sample of every robot"
        )
        for r in self.robots:
            r.plant.start()
            r.plant.add_truth_callback(r.on_truth)
        self.ctx.extra_stats = self.robots[0].stats
        k = self.robots[0].kinect.intrinsics
        uarts = (
            f"firmware UART on {self.robots[0].plant.port}"
            if len(self.robots) == 1
            else ", ".join(f"{r.robot}: firmware UART on {r.plant.port}" for r in self.robots)
        )
        self.ctx.log.info(
            "world %s; %s; camera %dx%d at %.0f Hz",
            self.world.name,
            uarts,
            k.width,
            k.height,
            self.cfg.depth_rate_hz,
        )
        renderers = []
        for r in self.robots:
            r.serial_pub.put(r.serial_msg())
            t = threading.Thread(target=r.render_loop, name=f"kinect-{r.robot}", daemon=True)
            t.start()
            renderers.append(t)
        try:
            while not self.ctx.wait(1.0):
                for r in self.robots:
                    r.serial_pub.put(r.serial_msg())
        finally:
            for t in renderers:
                t.join(1.0)
            for r in self.robots:
                r.plant.stop()

    def run_fleet(self, members: Fleet) -> None:
        self.ctx.waiting_for("every robot's firmware pty and first truth sample")
        self.ctx.extra_stats = members.stats
        members.start()
        self.ctx.log.info(
            "world %s; robots %s, each in a process of its own; camera %d wide at %.0f Hz",
            self.world.name,
            ", ".join(
                f"{n} (firmware UART on {p})"
                for (n, _), p in zip(members.robots, members.ports, strict=True)
            ),
            self.cfg.camera_width,
            self.cfg.depth_rate_hz,
        )
        try:
            while not self.ctx.wait(0.2):
                dead = members.dead()
                if dead is not None:
                    raise RuntimeError(dead)
                if not self.ctx.is_ready() and members.all_truth():
                    self.ctx.ready()  # world loaded, every pty open, every robot's truth flowing
        finally:
            members.stop()


def teleport_pose(world: World, to_map: Rigid2D, msg: SimControl) -> tuple[float, float, float]:
    """The world-frame pose of a teleport; refused without x, y and theta or off the floor
    (nothing is rendered or driven there)."""
    missing = [k for k in ("x", "y", "theta") if k not in msg]
    if missing:
        raise ValidationError(f"teleport without {', '.join(missing)}", "teleport")
    x, y, th = to_map.inverse().apply(msg["x"], msg["y"], msg["theta"])
    if not points_in_polygon(np.array([[x, y]]), world.outline)[0]:
        raise ValidationError(
            f"teleport to ({msg['x']:.2f}, {msg['y']:.2f}) is off the floor", "teleport"
        )
    return x, y, wrap_angle(th)


def add_run(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run the simulator service (plant, firmware, Kinect, truth)")
    p.add_argument("--world", help="world file or name (default: the sim block's `world`)")
    p.add_argument(
        "--robots",
        help="a fleet: r1,r2,r3 or a count (default: the world's robots, else --robot alone)",
    )
    service.add_service_args(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from services.sim.fleet_proc import BusSpec

    if args.robots:  # the same as --set robots=[...]
        try:
            robots = parse_robots(args.robots)
        except ConfigError as e:
            print(f"error: --robots: {e}", file=sys.stderr)
            return 2
        args.set = [*(args.set or []), f"robots={json.dumps(robots)}"]

    def go(cfg: SimConfig, ctx: Context) -> None:
        ctx.waiting_for(f"world {args.world or cfg.world} loaded")
        bus = BusSpec(tuple(args.connect or ()), args.config and str(args.config), tuple(args.cfg))
        Simulator(cfg, ctx, args.world or cfg.world, bus).run()

    return service.run_service("sim", SimConfig, go, args)
