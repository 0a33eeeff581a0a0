"""`run`: the simulator service — plant + real firmware behind a pty, virtual Kinect, truth.

    python -m services.sim run [--world default_mission] [bus flags] [--set camera_width=640]

Outputs (simulator-only keys, read by depth_capture's sim driver, the motor gateway's port
discovery and the evaluators):
- `kinbot/sim/<robot>/depth` DepthFrame at `depth_rate_hz`, rendered from the true pose;
- `kinbot/sim/<robot>/truth` Truth at `truth_hz`;
- `kinbot/sim/<robot>/collision` Collision when the footprint touches the world (and every
  second while it does);
- `kinbot/sim/<robot>/serial` SerialPort: published at start and answered as a queryable.
Input: `kinbot/sim/<robot>/control` SimControl (teleport = kidnap; restart_actors).
"""

from __future__ import annotations

import argparse
import math
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from common import service
from common.bus import Publisher
from common.errors import ValidationError
from common.geometry import wrap_angle
from common.messages import Collision, DepthFrame, SerialPort, SimControl, Truth
from common.service import Context
from services.sim.firmware_lib import Mode
from services.sim.frames import Rigid2D
from services.sim.kinect import Intrinsics, Mount, NoiseModel, VirtualKinect
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim
from services.sim.world import load_world
from services.sim.world_collision import CollisionChecker, Footprint, collision_message
from services.sim.world_geometry import points_in_polygon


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


class Simulator:
    def __init__(self, cfg: SimConfig, ctx: Context, world_name: str) -> None:
        self.cfg, self.ctx = cfg, ctx
        self.world = load_world(world_name)
        sx, sy, st = self.world.start_pose or (0.0, 0.0, 0.0)
        pose = (
            sx if math.isnan(cfg.start_x) else cfg.start_x,
            sy if math.isnan(cfg.start_y) else cfg.start_y,
            st if math.isnan(cfg.start_theta) else cfg.start_theta,
        )
        pcfg = PlantConfig(
            slip_std=cfg.slip_std,
            speed_noise_std=cfg.speed_noise_std,
            motor_mismatch_std=cfg.motor_mismatch_std,
            seed=cfg.seed,
            mode=Mode.THESIS if cfg.thesis_protocol else Mode.SAFE,
        )
        # the process id in the name: two simulators of the same robot (two runs on one
        # machine) must not take over each other's serial link; the gateway asks for the path
        link = cfg.link_path or f"/tmp/kinbot-{ctx.robot}-{os.getpid()}-uart"
        self.plant = PlantSim(pcfg, pose, link, cfg.time_scale, cfg.truth_hz)
        self.kinect = VirtualKinect(
            self.world,
            Intrinsics.kinect(cfg.camera_width),
            Mount(height_m=cfg.camera_height_m, forward_m=cfg.camera_forward_m, pitch_rad=0.0),
            NoiseModel(),
            seed=cfg.seed,
        )
        self.collider = CollisionChecker(self.world, Footprint())
        self.to_map = Rigid2D.world_to_map(cfg.map_frame) if cfg.map_frame else Rigid2D()
        self.actor_t0 = 0.0
        self.frames = 0
        self.collisions = 0
        self._last_collision_s = -1e9
        bus, sim = ctx.bus, f"kinbot/sim/{ctx.robot}"
        self.depth_pub: Publisher[DepthFrame] = bus.publisher(f"{sim}/depth", "DepthFrame")
        self.truth_pub: Publisher[Truth] = bus.publisher(f"{sim}/truth", "Truth")
        self.collision_pub: Publisher[Collision] = bus.publisher(f"{sim}/collision", "Collision")
        self.serial_pub: Publisher[SerialPort] = bus.publisher(f"{sim}/serial", "SerialPort")
        bus.queryable(f"{sim}/serial", "SerialPort", lambda *_: self.serial_msg())
        bus.subscribe(f"{sim}/control", "SimControl", self.on_control)

    def actor_time(self) -> float:
        return self.plant.sim_time() - self.actor_t0

    def serial_msg(self) -> SerialPort:
        return {"stamp_ns": time.time_ns(), "path": self.plant.port}

    def on_control(self, msg: SimControl, key: str) -> None:
        if msg["op"] == "teleport":
            try:
                pose = self.teleport_pose(msg)
            except ValidationError as e:
                self.ctx.bus.counters.reject(key, e)
                return
            self.ctx.log.info("teleport to (%.2f, %.2f, %.2f)", msg["x"], msg["y"], msg["theta"])
            self.plant.teleport(*pose)
        elif msg["op"] == "restart_actors":
            self.actor_t0 = self.plant.sim_time()
            self.ctx.log.info("actors restarted")

    def teleport_pose(self, msg: SimControl) -> tuple[float, float, float]:
        """The world-frame pose of a teleport; refused without x, y and theta or off the floor
        (nothing is rendered or driven there)."""
        missing = [k for k in ("x", "y", "theta") if k not in msg]
        if missing:
            raise ValidationError(f"teleport without {', '.join(missing)}", "teleport")
        x, y, th = self.to_map.inverse().apply(msg["x"], msg["y"], msg["theta"])
        if not points_in_polygon(np.array([[x, y]]), self.world.outline)[0]:
            raise ValidationError(
                f"teleport to ({msg['x']:.2f}, {msg['y']:.2f}) is off the floor", "teleport"
            )
        return x, y, wrap_angle(th)

    def on_truth(self, truth: Truth) -> None:
        """`truth` is in the world frame; what is published is in the output frame."""
        x, y, th = self.to_map.apply(truth["x"], truth["y"], truth["theta"])
        self.truth_pub.put({"stamp_ns": truth["stamp_ns"], "x": x, "y": y, "theta": th})
        if not self.ctx.is_ready():  # world loaded, pty open, truth flowing
            self.ctx.ready()
        hits = self.collider.check(truth["x"], truth["y"], truth["theta"], self.actor_time())
        if hits:
            now = time.monotonic()
            if now - self._last_collision_s >= 1.0:
                self._last_collision_s = now
                self.collisions += 1
                msg = collision_message(hits, truth["stamp_ns"], x, y, th)
                self.ctx.log.warning("collision: %s", msg["what"])
                self.collision_pub.put(msg)
        else:
            self._last_collision_s = -1e9

    def render_loop(self) -> None:
        period = 1.0 / self.cfg.depth_rate_hz
        nxt = time.monotonic()
        while not self.ctx.stop.is_set():
            x, y, th = self.plant.truth()
            frame = self.kinect.render(
                x, y, th, self.actor_time(), stamp_ns=time.time_ns(), seq=self.frames
            )
            self.depth_pub.put(frame)
            self.frames += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:  # fell behind: skip ahead rather than burst
                nxt = time.monotonic()
            elif self.ctx.wait(max(0.0, delay)):
                break

    def run(self) -> None:
        self.ctx.waiting_for("the firmware pty and the first truth sample")
        port = self.plant.start()
        self.plant.add_truth_callback(self.on_truth)
        self.ctx.extra_stats = lambda: {
            "frames": self.frames,
            "collisions": self.collisions,
            "plant_overruns": self.plant.overruns,
            "port": self.plant.port,
        }
        self.ctx.log.info(
            "world %s; firmware UART on %s; camera %dx%d at %.0f Hz",
            self.world.name,
            port,
            self.kinect.intrinsics.width,
            self.kinect.intrinsics.height,
            self.cfg.depth_rate_hz,
        )
        self.serial_pub.put(self.serial_msg())
        renderer = threading.Thread(target=self.render_loop, name="kinect", daemon=True)
        renderer.start()
        try:
            while not self.ctx.wait(1.0):
                self.serial_pub.put(self.serial_msg())
        finally:
            renderer.join(1.0)
            self.plant.stop()


def add_run(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run the simulator service (plant, firmware, Kinect, truth)")
    p.add_argument("--world", help="world file or name (default: the sim block's `world`)")
    service.add_service_args(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    def go(cfg: SimConfig, ctx: Context) -> None:
        ctx.waiting_for(f"world {args.world or cfg.world} loaded")
        Simulator(cfg, ctx, args.world or cfg.world).run()

    return service.run_service("sim", SimConfig, go, args)
