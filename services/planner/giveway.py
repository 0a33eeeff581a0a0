"""What the site planner knows of the other robots for the give-way rule (`yielding.py`).

Fed from each robot's `kinbot/<robot>/nav/state` (is it driving a goal?), `kinbot/<robot>/path`
(the path it drives: the planner's own or one its navigator asked for) and its poses. Callbacks
store under the lock; the planner's worker asks.
"""

from __future__ import annotations

import threading

import numpy as np

from common.messages import NavState, Path

from .yielding import Other, YieldOptions, ahead_of, meets_head_on

# nav states in which a robot follows (or is about to follow) its path; not `localising`: the
# planner's path for a robot still localising starts from a pose that may be far off
DRIVING = ("planning", "turning", "driving", "paused", "replanning")


class GiveWay:
    def __init__(self, robots: list[str], opts: YieldOptions) -> None:
        self.robots = list(robots)  # in rank order: the first ranks highest
        self.opts = opts
        self.lock = threading.Lock()
        self.nav: dict[str, NavState] = {}
        self.driven: dict[str, Path] = {}
        self.xy: dict[str, tuple[float, float]] = {}
        # robot -> (the robot it waits for, its yield spot)
        self.waiting: dict[str, tuple[str, tuple[float, float]]] = {}

    def on_nav(self, robot: str, msg: NavState) -> None:
        with self.lock:
            self.nav[robot] = msg

    def on_path(self, robot: str, msg: Path) -> None:
        if msg["status"] == "OK" and msg["waypoints"]:
            with self.lock:
                self.driven[robot] = msg

    def on_pose(self, robot: str, x: float, y: float) -> None:
        with self.lock:
            self.xy[robot] = (x, y)

    def moving(self, robot: str) -> Other | None:
        """Where `robot` is and the rest of the path it drives, while it drives a goal."""
        with self.lock:
            nav, path, xy = self.nav.get(robot), self.driven.get(robot), self.xy.get(robot)
        if nav is None or path is None or xy is None or nav["state"] not in DRIVING:
            return None
        if path["goal_id"] != nav["goal_id"]:
            return None
        return Other(robot, xy, ahead_of(path["waypoints"], xy))

    def ahead(self, robot: str) -> np.ndarray | None:
        """The rest of the path `robot` drives, from its pose (None while it drives nothing)."""
        other = self.moving(robot)
        return None if other is None else other.ahead

    def blocker(self, robot: str, ahead: np.ndarray) -> Other | None:
        """The highest-ranked robot above `robot`, driving, whose path meets `ahead` head-on
        (one that gives way to `robot` itself, on its way to its yield spot, does not count)."""
        with self.lock:
            for_us = {r for r, (to, _) in self.waiting.items() if to == robot}
        for name in self.robots[: self.robots.index(robot)]:
            other = None if name in for_us else self.moving(name)
            if other is not None and meets_head_on(ahead, other.ahead, self.opts):
                return other
        return None

    def still_blocked(self, robot: str, ahead: np.ndarray) -> Other | None:
        """The robot `robot` waits for, while its path still meets `ahead` head-on."""
        with self.lock:
            held = self.waiting.get(robot)
        if held is None:
            return None
        other = self.moving(held[0])
        if other is not None and meets_head_on(ahead, other.ahead, self.opts):
            return other
        return None

    def wait(self, robot: str, other: str, spot: tuple[float, float]) -> None:
        with self.lock:
            self.waiting[robot] = (other, spot)

    def release(self, robot: str) -> None:
        with self.lock:
            self.waiting.pop(robot, None)

    def spot(self, robot: str) -> tuple[str, tuple[float, float]] | None:
        with self.lock:
            return self.waiting.get(robot)
