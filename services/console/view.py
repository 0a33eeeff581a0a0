"""Bus messages -> the small JSON objects the page draws (pure functions, no I/O).

Everything is in the map frame, metres and radians, rounded to what a screen can show.
"""

from __future__ import annotations

import base64
import itertools
import math
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from common.gridmap import GridMap
from common.messages import NavState, ObstacleEvent, Path, PoseEstimate

# grey levels of the map image: free, occupied, unknown
FREE, OCCUPIED, UNKNOWN = 255, 30, 170


def map_image(grid: GridMap) -> dict[str, Any]:
    """The map as a PNG data URL, row 0 at the top (largest y), with what places it."""
    occ = np.asarray(grid.occ)
    img = np.full(occ.shape, UNKNOWN, dtype=np.uint8)
    img[(occ >= 0) & (occ < 50)] = FREE
    img[occ >= 50] = OCCUPIED
    ok, png = cv2.imencode(".png", img[::-1])
    if not ok:
        raise ValueError("map image: PNG encoding failed")
    h, w = occ.shape
    return {
        "version": grid.version,
        "png": "data:image/png;base64," + base64.b64encode(png.tobytes()).decode(),
        "width": w,
        "height": h,
        "resolution_m": grid.resolution_m,
        "origin": [float(grid.origin_xy_m[0]), float(grid.origin_xy_m[1])],
    }


def pose_view(p: PoseEstimate) -> dict[str, Any]:
    """Pose with a 2-sigma position radius (m) and heading spread (rad) from the covariance."""
    cov = list(p["cov"]) if len(p["cov"]) == 9 else [0.0] * 9
    sxy = math.sqrt(max(cov[0], 0.0) + max(cov[4], 0.0))
    return {
        "stamp_ms": p["stamp_ns"] / 1e6,  # wall clock: the page can tell its age
        "x": round(p["x"], 3),
        "y": round(p["y"], 3),
        "theta": round(p["theta"], 4),
        "sigma_m": round(2 * sxy, 3),
        "sigma_theta": round(2 * math.sqrt(max(cov[8], 0.0)), 4),
        "converged": bool(p["converged"]),
        "mode": p["mode"],
    }


def path_view(p: Path) -> dict[str, Any]:
    return {
        "goal_id": p["goal_id"],
        "status": p["status"],
        "message": p["message"],
        "waypoints": [[round(w[0], 3), round(w[1], 3)] for w in p["waypoints"]],
        "length_m": round(p["length_m"], 2),
        "map_version": p["map_version"],
    }


def nav_view(n: NavState) -> dict[str, Any]:
    return {
        "state": n["state"],
        "reason": n["reason"],
        "goal": n["goal"],
        "goal_id": n["goal_id"],
        "segment": n["segment"],
        "segments": n["segments"],
        "progress": round(n["progress"], 3),
    }


def point_along(waypoints: Sequence[Sequence[float]], distance_m: float) -> list[float] | None:
    """The point `distance_m` along the polyline (clamped to its ends); None if it is empty."""
    if not waypoints:
        return None
    left = max(distance_m, 0.0)
    for a, b in itertools.pairwise(waypoints):
        seg = math.dist(a[:2], b[:2])
        if left <= seg and seg > 0:
            t = left / seg
            return [round(a[0] + t * (b[0] - a[0]), 3), round(a[1] + t * (b[1] - a[1]), 3)]
        left -= seg
    return [round(waypoints[-1][0], 3), round(waypoints[-1][1], 3)]


def obstacle_view(
    ev: ObstacleEvent, waypoints: Sequence[Sequence[float]], pose: PoseEstimate | None
) -> dict[str, Any]:
    """The event, the corridor the watch checks (a polygon) and the points blocking it (both
    map frame, rounded to cm), and where on the path it blocks: the watch reports the distance
    along the path from the robot, so the point is found from the robot's nearest place on the
    path."""
    at = None
    if ev["blocked"] and waypoints:
        start = 0.0
        if pose is not None:
            start = distance_along(waypoints, (pose["x"], pose["y"]))
        at = point_along(waypoints, start + ev["distance_m"])
    return {
        "blocked": bool(ev["blocked"]),
        "state": ev["state"],
        "distance_m": round(ev["distance_m"], 2),
        "points": ev["points"],
        "reason": ev.get("reason", ""),
        "at": at,
        "corridor": _rounded(ev.get("corridor", [])),
        "blocking": _rounded(ev.get("blocking_points", [])),
    }


def _rounded(points: Sequence[Sequence[float]]) -> list[list[float]]:
    return [[round(p[0], 2), round(p[1], 2)] for p in points]


def distance_along(waypoints: Sequence[Sequence[float]], xy: tuple[float, float]) -> float:
    """Distance along the polyline to its point nearest `xy` (m)."""
    best, best_d, done = 0.0, math.inf, 0.0
    for a, b in itertools.pairwise(waypoints):
        ax, ay, bx, by = a[0], a[1], b[0], b[1]
        seg = math.hypot(bx - ax, by - ay)
        t = 0.0 if seg == 0 else ((xy[0] - ax) * (bx - ax) + (xy[1] - ay) * (by - ay)) / seg**2
        t = min(max(t, 0.0), 1.0)
        d = math.hypot(ax + t * (bx - ax) - xy[0], ay + t * (by - ay) - xy[1])
        if d < best_d:
            best, best_d = done + t * seg, d
        done += seg
    return best


class Track:
    """The driven track, downsampled: a pose is kept only `min_step_m` from the last kept one,
    and only the newest `max_points` are kept."""

    def __init__(self, min_step_m: float = 0.05, max_points: int = 2000) -> None:
        self.min_step_m, self.max_points = min_step_m, max_points
        self.points: list[list[float]] = []

    def add(self, x: float, y: float) -> bool:
        """True if the point was kept."""
        if self.points and math.dist(self.points[-1], (x, y)) < self.min_step_m:
            return False
        self.points.append([round(x, 3), round(y, 3)])
        del self.points[: -self.max_points]
        return True


def health_lines(alive: dict[str, bool], stats: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per service seen (by its token or its stats reply), sorted by name."""
    out = []
    for name in sorted(set(alive) | set(stats)):
        s = stats.get(name, {})
        out.append(
            {
                "service": name,
                "alive": bool(alive.get(name, False)),
                "waiting_for": s.get("waiting_for", ""),
                "uptime_s": round(float(s.get("uptime_s", 0.0)), 1),
                "messages_in": s.get("messages_in"),
                "errors": s.get("errors"),
            }
        )
    return out
