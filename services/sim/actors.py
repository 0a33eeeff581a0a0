"""Scripted actors: people walking polylines and boxes that appear at a given time; and the
bodies of a fleet's other robots, posed wherever their plant has them.

An actor's shape is fixed; only its pose changes with simulation time t (seconds). `solid_at(t)`
gives the actor's `Solid` in the world frame, or None while it is absent.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.sim.world_geometry import Solid


@dataclass(frozen=True)
class Person:
    name: str
    path: np.ndarray  # [N, 2] waypoints (m)
    speed: float  # m/s
    start_time: float = 0.0
    loop: bool = False
    before_start: str = "wait"  # "wait" at the first point | "absent"
    after_end: str = "stay"  # "stay" at the last point | "absent"
    radius: float = 0.22
    height: float = 1.7

    def _route(self) -> np.ndarray:
        return np.vstack([self.path, self.path[:1]]) if self.loop else self.path

    def position_at(self, t: float) -> tuple[float, float, float] | None:
        """(x, y, heading) at time t, or None while absent."""
        route = self._route()
        seg = np.diff(route, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        total = float(seg_len.sum())
        if t < self.start_time:
            if self.before_start == "absent":
                return None
            return float(route[0, 0]), float(route[0, 1]), _heading(seg[0])
        s = (t - self.start_time) * self.speed
        if self.loop and total > 0:
            s = math.fmod(s, total)
        elif s >= total:
            if self.after_end == "absent":
                return None
            return float(route[-1, 0]), float(route[-1, 1]), _heading(seg[-1])
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        f = (s - cum[i]) / seg_len[i] if seg_len[i] > 0 else 0.0
        p = route[i] + f * seg[i]
        return float(p[0]), float(p[1]), _heading(seg[i])

    def shape(self) -> Solid:
        return Solid("cylinder", self.name, "actor", 0.0, 0.0, 0.0, self.height, radius=self.radius)

    def solid_at(self, t: float) -> Solid | None:
        pose = self.position_at(t)
        return None if pose is None else self.shape().moved(*pose)


@dataclass(frozen=True)
class AppearingBox:
    name: str
    center: tuple[float, float]
    size: tuple[float, float, float]
    appear_time: float
    yaw: float = 0.0
    disappear_time: float = math.inf

    def shape(self) -> Solid:
        return Solid(
            "box", self.name, "actor", 0.0, 0.0, 0.0, self.size[2], sx=self.size[0], sy=self.size[1]
        )

    def position_at(self, t: float) -> tuple[float, float, float] | None:
        if self.appear_time <= t < self.disappear_time:
            return self.center[0], self.center[1], self.yaw
        return None

    def solid_at(self, t: float) -> Solid | None:
        pose = self.position_at(t)
        return None if pose is None else self.shape().moved(*pose)


@dataclass(frozen=True)
class RobotBody:
    """Another robot of the fleet, as a box over its footprint (the collision footprint's
    dimensions: 0.40 m wide, 0.30 m ahead of and 0.05 m behind its rotation centre). `pose` gives
    its world pose now (x, y, theta: m, rad); the simulation time t is not needed for it."""

    name: str
    pose: Callable[[], tuple[float, float, float]]
    width_m: float = 0.40
    front_m: float = 0.30
    rear_m: float = 0.05
    height_m: float = 0.28

    def shape(self) -> Solid:
        length = self.front_m + self.rear_m
        return Solid(
            "box", self.name, "robot", 0.0, 0.0, 0.0, self.height_m, sx=length, sy=self.width_m
        )

    def position_at(self, t: float) -> tuple[float, float, float]:
        x, y, th = self.pose()
        ahead = (self.front_m - self.rear_m) / 2  # the box centre, ahead of the rotation centre
        return x + ahead * math.cos(th), y + ahead * math.sin(th), th

    def solid_at(self, t: float) -> Solid:
        return self.shape().moved(*self.position_at(t))


Actor = Person | AppearingBox | RobotBody


def _heading(d: np.ndarray) -> float:
    return math.atan2(float(d[1]), float(d[0]))
