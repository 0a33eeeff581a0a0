"""Where the robots of a fleet start: the world's `robots:` list, else one behind the other.

A robot the world does not place starts `spacing_m` ahead of the one before it (the first at the
world's start pose), facing the same way. No robot may start touching the site or another
robot: that is a world file's mistake, told before anything runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from services.sim.actors import RobotBody
from services.sim.world import World, WorldError
from services.sim.world_collision import CollisionChecker, Footprint

Pose = tuple[float, float, float]  # x, y (m), theta (rad), world frame

SPACING_M = 0.8  # between the rotation centres of robots the world does not place


def fleet_poses(
    world: World, names: list[str], first: Pose, spacing_m: float = SPACING_M
) -> list[tuple[str, Pose]]:
    listed = dict(world.robots)
    out: list[tuple[str, Pose]] = []
    for i, name in enumerate(names):
        if name in listed:
            pose = listed[name]
        elif i == 0:
            pose = first
        else:
            x, y, th = out[-1][1]
            pose = (x + spacing_m * math.cos(th), y + spacing_m * math.sin(th), th)
        out.append((name, pose))
    if len(out) > 1:
        _check_apart(world, out)
    return out


def _check_apart(world: World, placed: list[tuple[str, Pose]]) -> None:
    for name, pose in placed:
        bodies = tuple(RobotBody(o, _still(p)) for o, p in placed if o != name)
        view = World(world.name, world.source, world.outline, world.solids, bodies)
        hits = CollisionChecker(view, Footprint()).check(*pose, t=0.0)
        if hits:
            what = ", ".join(f"{h.group} {h.name}" for h in hits)
            raise WorldError(
                f"{world.source or world.name}: robot {name} starts at ({pose[0]:.2f}, "
                f"{pose[1]:.2f}) touching {what}"
            )


def _still(pose: Pose) -> Callable[[], Pose]:
    return lambda: pose
