"""`python -m services.console [bus flags]`: the console, a web page of the robot.

Inputs: kinbot/site/<site>/map (Map, queried at start and on each map/version), kinbot/<robot>/
pose (PoseEstimate), path (Path), nav/state (NavState), obstacle (ObstacleEvent, while a page
is open), the
liveliness tokens kinbot/<robot>/health/*, and every `stats_period_s` while a page is open the
stats replies kinbot/<robot>/*/stats (Stats).
Outputs (from the page's buttons): kinbot/<robot>/goal (Goal), pose/global (LocaliseGlobal),
stop (OperatorStop hold / release).
Serves http://<host>:<port>/ (a page and a WebSocket at /ws).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from common import service
from common.bus import Bus
from common.errors import KinbotError
from common.mapclient import MapFollower
from common.service import Context

from .board import Board
from .steer import Steering
from .web import ConsoleServer


@dataclass(frozen=True)
class ConsoleConfig:
    """The `console:` block of deploy/params.yaml."""

    host: str = "127.0.0.1"  # loopback unless configured otherwise
    port: int = 8080
    site: str = "lab"
    update_rate_hz: float = 10.0  # the page gets changes at most this often
    stats_period_s: float = 2.0  # every service's stats are asked this often
    stats_timeout_s: float = 1.0
    track_step_m: float = 0.05  # the driven track keeps a pose this far from the last one
    track_points: int = 2000


def follow_map(follower: MapFollower, board: Board, ctx: Context) -> None:
    while True:
        grid = follower.next_map()
        if grid is None:
            return
        board.on_map(grid)
        ctx.log.info("map version %d", grid.version)


def poll_stats(cfg: ConsoleConfig, board: Board, ctx: Context, pages: Callable[[], int]) -> None:
    """Every service's stats, while a page is open to show them (each query costs every
    service a reply)."""
    key = f"kinbot/{ctx.robot}/*/stats"
    while not ctx.wait(cfg.stats_period_s):
        if not pages():
            continue
        try:
            replies = ctx.bus.get(key, "Stats", None, None, cfg.stats_timeout_s)
        except KinbotError as e:
            ctx.log.debug("stats query failed: %s", e)
            continue
        stats: dict[str, dict[str, Any]] = {}
        for r in replies:
            if r.msg is not None:
                stats[str(r.msg.get("service", r.key))] = dict(r.msg)
        board.on_stats(stats)


class WhileWatched:
    """The obstacle events (30 a second, each ~150 us to decode and check) are subscribed to
    only while a page is open: a console nobody watches costs the robot almost nothing. Pose,
    path and nav state stay subscribed (a few a second; the driven track is kept for the next
    page)."""

    def __init__(self, bus: Bus, board: Board) -> None:
        self.bus, self.board = bus, board
        self._handle: Any = None
        self._lock = threading.Lock()

    def pages(self, n: int) -> None:
        with self._lock:
            if n and self._handle is None:
                key = self.bus.key("obstacle")
                self._handle = self.bus.subscribe(key, "ObstacleEvent", self.board.on_obstacle)
            elif not n and self._handle is not None:
                self.bus.undeclare(self._handle)
                self._handle = None
                self.board.forget_obstacle()


def run(cfg: ConsoleConfig, ctx: Context) -> None:
    bus = ctx.bus
    board = Board(cfg.track_step_m, cfg.track_points)
    bus.subscribe(bus.key("pose"), "PoseEstimate", board.on_pose)
    bus.subscribe(bus.key("path"), "Path", board.on_path)
    bus.subscribe(bus.key("nav/state"), "NavState", board.on_nav)
    bus.watch_alive(bus.key("health/*"), board.on_alive)
    follower = MapFollower(bus, cfg.site, ctx.stop, ctx.log)
    steering = Steering(bus)
    watched = WhileWatched(bus, board)
    server = ConsoleServer(board, steering, ctx.log, cfg.update_rate_hz, watched.pages)
    ctx.extra_stats = lambda: {
        "pages": len(server.sockets),
        "commands_sent": steering.sent,
        **board.counts,
    }
    started = threading.Event()
    web = threading.Thread(
        target=server.serve, args=(cfg.host, cfg.port, started), name="web", daemon=True
    )
    web.start()
    started.wait()
    if not server.url:
        raise KinbotError(f"console: cannot serve on {cfg.host}:{cfg.port}")
    workers = [
        threading.Thread(target=follow_map, args=(follower, board, ctx), name="map", daemon=True),
        threading.Thread(
            target=poll_stats,
            args=(cfg, board, ctx, lambda: len(server.sockets)),
            name="stats",
            daemon=True,
        ),
    ]
    for w in workers:
        w.start()
    ctx.log.info("console on %s", server.url)
    ctx.ready()  # the page is served; the map and the robot show up on it as they come
    ctx.wait()
    server.stop()
    web.join(1.5)


def main(argv: list[str] | None = None) -> int:
    return service.main("console", ConsoleConfig, run, argv)
