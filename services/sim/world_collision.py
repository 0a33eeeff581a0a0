"""Collision check of the robot's footprint against the world geometry and the actors at time t.

The footprint is a rectangle in the robot frame (x forward, y left, origin at the rotation
centre): from `-rear_m` to `+front_m` along x and `+-width_m/2` along y. The original robot is
0.40 m wide and 0.35 m long with the camera 0.30 m behind the front edge at the rotation centre,
hence front 0.30 m, rear 0.05 m. Only solids with a part below the robot's height count (a table
top above the robot does not; its legs do). Leaving the floor outline counts as a hit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common.messages import Collision
from services.sim.world import ROBOT_HEIGHT_M, World
from services.sim.world_geometry import Solid, points_in_polygon


@dataclass(frozen=True)
class Footprint:
    width_m: float = 0.40
    front_m: float = 0.30
    rear_m: float = 0.05
    height_m: float = ROBOT_HEIGHT_M

    def corners(self, x: float, y: float, theta: float) -> np.ndarray:
        """Footprint corners [4, 2] in the world frame, counter-clockwise."""
        hw = self.width_m / 2
        local = np.array(
            [[-self.rear_m, -hw], [self.front_m, -hw], [self.front_m, hw], [-self.rear_m, hw]]
        )
        c, s = math.cos(theta), math.sin(theta)
        return local @ np.array([[c, s], [-s, c]]) + (x, y)


@dataclass(frozen=True)
class Hit:
    name: str  # solid name, or "outline" when the footprint leaves the floor
    group: str  # "wall" | "furniture" | "actor" | "outline"


class CollisionChecker:
    """Collision checks against one world; static solids are indexed once (bounding circles
    for a cheap first pass), actors are posed per call."""

    def __init__(self, world: World, footprint: Footprint | None = None) -> None:
        self.world = world
        self.footprint = footprint or Footprint()
        fp = self.footprint
        self._static = [s for s in world.solids if s.overlaps_height(0.0, fp.height_m)]
        self._centres = np.array([(s.cx, s.cy) for s in self._static]).reshape(-1, 2)
        self._radii = np.array([_bounding_radius(s) for s in self._static])
        self._reach = math.hypot(max(fp.front_m, fp.rear_m), fp.width_m / 2)

    def check(self, x: float, y: float, theta: float, t: float | None = None) -> list[Hit]:
        """Everything the footprint at pose (x, y, theta) overlaps at time t; [] when clear."""
        fp = self.footprint
        rect = fp.corners(x, y, theta)
        hits: list[Hit] = []
        if len(self._static):
            d = np.hypot(self._centres[:, 0] - x, self._centres[:, 1] - y)
            for i in np.flatnonzero(d < self._radii + self._reach):
                s = self._static[i]
                if _overlaps(rect, s):
                    hits.append(Hit(s.name, s.group))
        if t is not None:
            for s in self.world.actor_solids(t):
                if s.overlaps_height(0.0, fp.height_m) and _overlaps(rect, s):
                    hits.append(Hit(s.name, s.group))
        if _leaves_polygon(rect, self.world.outline):
            hits.append(Hit("outline", "outline"))
        return hits


def check_collision(
    world: World,
    x: float,
    y: float,
    theta: float,
    t: float | None = None,
    footprint: Footprint | None = None,
) -> list[Hit]:
    """One-off check; for repeated checks keep a `CollisionChecker`."""
    return CollisionChecker(world, footprint).check(x, y, theta, t)


def _bounding_radius(s: Solid) -> float:
    return s.radius if s.kind == "cylinder" else math.hypot(s.sx, s.sy) / 2


def _overlaps(rect: np.ndarray, s: Solid) -> bool:
    if s.kind == "cylinder":
        return _convex_circle(rect, np.array([s.cx, s.cy]), s.radius)
    return _convex_convex(rect, s.footprint())


def _convex_convex(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons (touching counts as no overlap)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pa = a @ normals.T
        pb = b @ normals.T
        if np.any((pa.max(axis=0) <= pb.min(axis=0)) | (pb.max(axis=0) <= pa.min(axis=0))):
            return False
    return True


def _convex_circle(poly: np.ndarray, c: np.ndarray, r: float) -> bool:
    if points_in_polygon(c[None, :], poly)[0]:
        return True
    return _dist_point_to_polyline(c, np.vstack([poly, poly[:1]])) < r


def _dist_point_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    tt = np.clip(
        np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1
    )
    d = a + tt[:, None] * ab - p
    return float(np.sqrt((d**2).sum(axis=1)).min())


def _leaves_polygon(rect: np.ndarray, outline: np.ndarray) -> bool:
    if not points_in_polygon(rect, outline).all():
        return True
    # all corners inside; a concave outline corner may still poke into the rectangle
    return bool(points_in_polygon(outline, rect).any())


STILL_MPS = 0.02  # the footprint's speed towards a contact below which it was not moving into it


def walked_into(
    world: World,
    hit: Hit,
    t: float,
    pose: tuple[float, float, float],
    twist: tuple[float, float],
    footprint: Footprint,
    dt: float = 0.1,
) -> bool:
    """Whether actor `hit` walked into the robot at time t (s): at the footprint's point
    nearest the actor, the robot (world pose (x, y, theta), twist (v m/s, omega rad/s)) moved
    towards it at most STILL_MPS while the actor (its pose `dt` s earlier and now) closed in."""
    actor = next((a for a in world.actors if a.name == hit.name), None)
    if hit.group != "actor" or actor is None:
        return False
    now, before = actor.position_at(t), actor.position_at(t - dt)
    if now is None or before is None:
        return False
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    to_local = np.array([[c, s], [-s, c]])  # world -> robot frame
    centre = to_local @ (now[0] - x, now[1] - y)
    hw = footprint.width_m / 2
    near = np.array(
        [np.clip(centre[0], -footprint.rear_m, footprint.front_m), np.clip(centre[1], -hw, hw)]
    )
    normal = centre - near if np.hypot(*(centre - near)) > 1e-6 else centre
    normal = normal / max(float(np.hypot(*normal)), 1e-9)  # robot -> actor
    v, w = twist
    robot_closing = float(np.dot((v - w * near[1], w * near[0]), normal))
    actor_v = to_local @ ((now[0] - before[0]) / dt, (now[1] - before[1]) / dt)
    return robot_closing <= STILL_MPS and float(np.dot(actor_v, -normal)) > STILL_MPS


class Contacts:
    """Collision events from the hits of each truth sample: one event when a contact begins
    and one a second (`every_s`) while it goes on, each told as the contact began."""

    def __init__(self, every_s: float = 1.0) -> None:
        self.every_s = every_s
        self._last_s = -math.inf
        self._by_actor: bool | None = None

    def update(self, hits: list[Hit], now_s: float, by_actor: Callable[[], bool]) -> bool | None:
        """`by_actor` of the event due now (`by_actor()` is asked at a contact's first
        sample), or None: no contact, or one reported less than `every_s` ago."""
        if not hits:
            self._last_s, self._by_actor = -math.inf, None
            return None
        if self._by_actor is None:
            self._by_actor = by_actor()
        if now_s - self._last_s < self.every_s:
            return None
        self._last_s = now_s
        return self._by_actor


def collision_message(
    hits: list[Hit], stamp_ns: int, x: float, y: float, theta: float, by_actor: bool = False
) -> Collision:
    """The Collision message (`kinbot/sim/<robot>/collision`) for a non-empty list of hits;
    `by_actor`: each of them walked into the robot (`walked_into`)."""
    what = ", ".join(f"{h.group} {h.name}" for h in hits)
    return {
        "stamp_ns": int(stamp_ns),
        "x": float(x),
        "y": float(y),
        "theta": float(theta),
        "what": what,
        "by_actor": bool(by_actor),
    }
