"""Differential-drive plant running the real firmware core.

Two DC motors with a first-order speed response to PWM duty (braking when the duty is
zero, as the MD10C driver does), wheels of radius 7.5 cm on a 0.36 m track, 40 encoder
edges per wheel turn, optional seeded slip and speed noise. The firmware core is stepped
at its 24 Hz tick; the plant is integrated at `step_hz` (960 Hz by default, 40 steps per
tick), and each encoder edge is handed to the firmware the step it happens.

Frames: world x/y in metres, theta in radians counter-clockwise from +x; the pose is
the midpoint of the wheel axle (the rotation centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from services.sim.firmware_lib import Firmware, Mode


@dataclass
class PlantConfig:
    wheel_radius_m: float = 0.075
    track_m: float = 0.36
    counts_per_rev: int = 40
    top_speed_mps: float = 0.5  # wheel surface speed at 100 % duty
    tau_drive_s: float = 0.08  # speed time constant while driven
    tau_brake_s: float = 0.03  # ... with zero duty (driver brakes)
    deadband: float = 0.05  # |duty| below this does not overcome friction
    step_hz: float = 960.0
    tick_hz: float = 24.0
    slip_std: float = 0.0  # ground/wheel travel ratio noise per step (fraction)
    speed_noise_std: float = 0.0  # multiplicative noise on each motor's target speed
    motor_mismatch_std: float = 0.0  # fixed per-motor strength error (fraction)
    seed: int | None = None
    mode: Mode = Mode.SAFE
    watchdog_ms: int | None = None  # None: firmware default for the mode
    stall_ms: int = 1000

    def __post_init__(self) -> None:
        for name in (
            "wheel_radius_m",
            "track_m",
            "top_speed_mps",
            "tau_drive_s",
            "tau_brake_s",
            "step_hz",
            "tick_hz",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"PlantConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.counts_per_rev <= 0:
            raise ValueError(f"PlantConfig.counts_per_rev must be > 0, got {self.counts_per_rev}")
        if self.step_hz < 10 * self.tick_hz:
            raise ValueError("PlantConfig.step_hz must be at least 10 x tick_hz")

    @property
    def count_m(self) -> float:
        return 2 * math.pi * self.wheel_radius_m / self.counts_per_rev


class Plant:
    """Wheels + firmware, advanced in fixed steps; not thread-safe."""

    def __init__(
        self,
        config: PlantConfig | None = None,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.cfg = config or PlantConfig()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.fw = Firmware(self.cfg.mode, self.cfg.watchdog_ms, self.cfg.stall_ms)
        self.dt = 1.0 / self.cfg.step_hz
        self.steps_per_tick = max(1, round(self.cfg.step_hz / self.cfg.tick_hz))
        self.t_s = 0.0
        self.step_index = 0
        self.x, self.y, self.theta = (float(v) for v in pose)
        self.vel = [0.0, 0.0]  # wheel surface speed, m/s, + forward
        self.wheel_m = [0.0, 0.0]  # wheel surface travel since start
        self.gain = [
            1.0 + self.cfg.motor_mismatch_std * float(self.rng.standard_normal()) for _ in range(2)
        ]
        # where the wheels sit between two stripes at start: unknown on a real robot
        self.phase = [
            float(self.rng.uniform()) if self.cfg.seed is not None else 0.5 for _ in range(2)
        ]
        self._edge_index = [0, 0]
        self.edges = [0, 0]

    @property
    def now_ms(self) -> int:
        return int(self.t_s * 1000.0)

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)

    @property
    def moving(self) -> bool:
        return max(abs(self.vel[0]), abs(self.vel[1])) > 1e-3

    @property
    def twist(self) -> tuple[float, float]:
        """(v m/s, omega rad/s) of the body from the wheels' surface speeds (before slip)."""
        left, right = self.vel
        return 0.5 * (left + right), (right - left) / self.cfg.track_m

    def teleport(self, x: float, y: float, theta: float) -> None:
        """Move the robot without the wheels knowing (kidnap tests)."""
        self.x, self.y, self.theta = float(x), float(y), float(theta)

    def rx(self, data: bytes) -> None:
        """Bytes that have fully arrived at the firmware UART now."""
        self.fw.rx(data, self.now_ms)

    def tx(self) -> bytes:
        """Bytes the firmware has queued for transmission."""
        return self.fw.tx()

    def step(self) -> None:
        cfg = self.cfg
        dt = self.dt
        ground = [0.0, 0.0]
        for side in (0, 1):
            duty = self.fw.duty(side)
            if abs(duty) < cfg.deadband:
                target, tau = 0.0, (cfg.tau_brake_s if duty == 0.0 else cfg.tau_drive_s)
            else:
                target, tau = cfg.top_speed_mps * duty * self.gain[side], cfg.tau_drive_s
                if cfg.speed_noise_std:
                    target *= 1.0 + cfg.speed_noise_std * float(self.rng.standard_normal())
            self.vel[side] += (target - self.vel[side]) * (1.0 - math.exp(-dt / tau))
            d = self.vel[side] * dt
            self.wheel_m[side] += d
            slip = cfg.slip_std * float(self.rng.standard_normal()) if cfg.slip_std else 0.0
            ground[side] = d * (1.0 - slip)
            self._edges(side)
        dl, dr = ground
        dd = 0.5 * (dl + dr)
        dth = (dr - dl) / cfg.track_m
        mid = self.theta + 0.5 * dth
        self.x += dd * math.cos(mid)
        self.y += dd * math.sin(mid)
        self.theta = wrap_angle(self.theta + dth)
        self.step_index += 1
        self.t_s = self.step_index * dt
        if self.step_index % self.steps_per_tick == 0:
            self.fw.tick(self.now_ms)

    def _edges(self, side: int) -> None:
        idx = math.floor(self.wheel_m[side] / self.cfg.count_m + self.phase[side])
        n = abs(idx - self._edge_index[side])
        self._edge_index[side] = idx
        for _ in range(n):
            self.fw.edge(side)
        self.edges[side] += n

    def run(self, seconds: float) -> None:
        """Advance without any serial traffic (tests of the plant alone)."""
        for _ in range(round(seconds / self.dt)):
            self.step()

    def close(self) -> None:
        self.fw.close()
