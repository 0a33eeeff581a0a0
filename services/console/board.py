"""What the page shows, kept current by the bus callbacks (any thread) and read by the web
server: each part has a version number, so a client is sent only the parts that changed."""

from __future__ import annotations

import threading
from typing import Any

from common.messages import NavState, ObstacleEvent, Path, PoseEstimate

from . import view


class Board:
    def __init__(self, track_step_m: float = 0.05, track_points: int = 2000) -> None:
        self._lock = threading.Lock()
        self._parts: dict[str, Any] = {}
        self._versions: dict[str, int] = {}
        self._pose: PoseEstimate | None = None
        self._waypoints: list[list[float]] = []
        self.track = view.Track(track_step_m, track_points)
        self.track_total = 0  # points ever kept, so a client knows which ones it lacks
        self.alive: dict[str, bool] = {}
        self.stats: dict[str, dict[str, Any]] = {}
        self.counts = {"poses": 0, "paths": 0, "obstacles": 0, "nav": 0, "maps": 0}

    def _set(self, part: str, value: Any) -> None:
        self._parts[part] = value
        self._versions[part] = self._versions.get(part, 0) + 1

    def on_map_image(self, img: dict[str, Any]) -> None:
        """The site's map, drawn once for every robot's board."""
        with self._lock:
            self._set("map", img)
            self.counts["maps"] += 1

    def pose_now(self) -> dict[str, Any] | None:
        """The latest pose as the page draws it (for the other robots' pages)."""
        with self._lock:
            return self._parts.get("pose")

    def on_pose(self, p: PoseEstimate, _key: str = "") -> None:
        v = view.pose_view(p)
        with self._lock:
            self._pose = p
            self._set("pose", v)
            self.counts["poses"] += 1
            # an unconverged pose (global localisation) is a guess, not where it drove
            if p["converged"] and self.track.add(p["x"], p["y"]):
                self.track_total += 1
                self._set("track", None)

    def on_path(self, p: Path, _key: str = "") -> None:
        v = view.path_view(p)
        with self._lock:
            if p["waypoints"]:
                self._waypoints = [list(w) for w in p["waypoints"]]
            self._set("path", v)
            self.counts["paths"] += 1

    def on_obstacle(self, ev: ObstacleEvent, _key: str = "") -> None:
        with self._lock:
            self._set("obstacle", view.obstacle_view(ev, self._waypoints, self._pose))
            self.counts["obstacles"] += 1

    def forget_obstacle(self) -> None:
        """No obstacle events come any more (nobody watches): a page opened later is not shown
        the last one as if it were current."""
        with self._lock:
            self._parts.pop("obstacle", None)
            self._versions.pop("obstacle", None)

    def on_nav(self, n: NavState, _key: str = "") -> None:
        v = view.nav_view(n)
        with self._lock:
            self._set("nav", v)
            self.counts["nav"] += 1

    def on_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            self.alive[key.rsplit("/", 1)[-1]] = alive
            self._set("health", view.health_lines(self.alive, self.stats))

    def on_stats(self, stats: dict[str, dict[str, Any]]) -> None:
        with self._lock:
            self.stats = stats
            self._set("health", view.health_lines(self.alive, self.stats))

    def changes(self, seen: dict[str, int]) -> dict[str, Any]:
        """The parts newer than `seen` (part -> version, updated in place) as one update for
        the page; the track as the points the client lacks (`track_add`, `track_total`)."""
        out: dict[str, Any] = {}
        with self._lock:
            for part, version in self._versions.items():
                if seen.get(part, 0) >= version:
                    continue
                seen[part] = version
                if part == "track":
                    have = seen.get("track_total", 0)
                    missing = min(self.track_total - have, len(self.track.points))
                    out["track_add"] = self.track.points[len(self.track.points) - missing :]
                    out["track_total"] = self.track_total
                    seen["track_total"] = self.track_total
                else:
                    out[part] = self._parts[part]
        return out
