"""The robots on the site, where each stands now: a robot is never a static obstacle.

A fleet's map store follows every robot's pose (`kinbot/<robot>/pose`) and refuses a patch whose
polygon reaches within `body_m` of another robot's latest pose (code ON_ROBOT): one robot's
obstacle watch, stopped in front of another robot for its static time, would otherwise burn that
robot into the site map, where it stays after the robot has driven off. A fleet's localiser
follows the other robots' poses and leaves out the beams that end on one (`near`): a robot is not
in the map it matches the scan against.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from common.messages import PoseEstimate


class RobotsOnSite:
    def __init__(
        self, body_m: float, fresh_s: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.body_m, self.fresh_s, self.clock = body_m, fresh_s, clock
        self._at: dict[str, tuple[float, float, float]] = {}  # robot -> x, y, monotonic s
        self._lock = threading.Lock()

    def on_pose(self, robot: str, pose: PoseEstimate) -> None:
        with self._lock:
            self._at[robot] = (float(pose["x"]), float(pose["y"]), self.clock())

    def follow(self, robot: str) -> Callable[[PoseEstimate, str], None]:
        """The bus callback of `robot`'s pose key."""
        return lambda pose, _key: self.on_pose(robot, pose)

    def under(self, polygon: list[list[float]], patcher: str) -> tuple[str, float, float] | None:
        """(robot, x, y) of another robot with a fresh pose the polygon reaches, if any."""
        poly = np.asarray(polygon, float).reshape(-1, 2)
        now = self.clock()
        with self._lock:
            at = dict(self._at)
        for robot, (x, y, t) in sorted(at.items()):
            if robot != patcher and now - t <= self.fresh_s and reaches(poly, x, y, self.body_m):
                return robot, x, y
        return None

    def near(self, x: np.ndarray, y: np.ndarray, but: str) -> np.ndarray:
        """Which of the points (x, y) (m, map frame) lie within `body_m` of a robot other than
        `but` with a fresh pose: a bool array of their shape."""
        now = self.clock()
        with self._lock:
            at = [
                (px, py)
                for r, (px, py, t) in self._at.items()
                if r != but and now - t <= self.fresh_s
            ]
        hit = np.zeros(np.shape(x), dtype=bool)
        for px, py in at:
            hit |= np.hypot(x - px, y - py) < self.body_m
        return hit


def reaches(poly: np.ndarray, x: float, y: float, r: float) -> bool:
    """Does polygon `poly` [N, 2] come within r of (x, y) (or hold it)?"""
    if len(poly) < 3:
        return False
    a, b = poly, np.roll(poly, -1, axis=0)
    ab, ap = b - a, np.array([x, y]) - a
    t = np.clip(
        np.einsum("ij,ij->i", ap, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1
    )
    d = a + t[:, None] * ab - (x, y)
    if float(np.sqrt((d**2).sum(axis=1)).min()) < r:
        return True
    # inside: a ray to +x crosses the edges an odd number of times
    ys, ye = a[:, 1], b[:, 1]
    cross = (ys > y) != (ye > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = a[:, 0] + (y - ys) * (b[:, 0] - a[:, 0]) / (ye - ys)
    return bool(np.count_nonzero(cross & (xs > x)) % 2 == 1)
