"""`python -m services.console [bus flags]`: the console, a web page of each robot.

Inputs, for each robot (`robots`, else the bus's robot): kinbot/<robot>/pose (PoseEstimate),
path (Path), nav/state (NavState), obstacle (ObstacleEvent, while a page of that robot is
open), the liveliness tokens kinbot/<robot>/health/*, and every `stats_period_s` while a page of
it is open the stats replies kinbot/<robot>/*/stats (Stats); kinbot/site/<site>/map (Map,
queried at start and on each map/version).
Outputs (from a robot page's buttons): kinbot/<robot>/goal (Goal), pose/global
(LocaliseGlobal), stop (OperatorStop hold / release).
Serves http://<host>:<port>/?robot=<robot> (a page and a WebSocket at /ws?robot=<robot>; the
first robot without one); each page also draws the other robots where they are.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from common import service
from common.bus import Bus
from common.errors import KinbotError
from common.mapclient import MapFollower
from common.service import Context

from . import view
from .board import Board
from .steer import Steering
from .web import ConsoleServer, RobotPage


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
    # a fleet's robots, a page each (`/?robot=r2`); [] = the bus's robot only
    robots: list[str] = field(default_factory=list)


def follow_map(follower: MapFollower, boards: list[Board], ctx: Context) -> None:
    while True:
        grid = follower.next_map()
        if grid is None:
            return
        img = view.map_image(grid)  # once for every robot's page
        for board in boards:
            board.on_map_image(img)
        ctx.log.info("map version %d", grid.version)


def poll_stats(
    cfg: ConsoleConfig, robot: str, board: Board, ctx: Context, pages: Callable[[], int]
) -> None:
    """Every service's stats of `robot`, while a page of it is open to show them (each query
    costs every service a reply)."""
    key = f"kinbot/{robot}/*/stats"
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
    """A robot's obstacle events (30 a second, each ~150 us to decode and check) are
    subscribed to only while a page of it is open: a console nobody watches costs the robot
    almost nothing. Pose, path and nav state stay subscribed (a few a second; the driven track
    is kept for the next page)."""

    def __init__(self, bus: Bus, board: Board, robot: str | None = None) -> None:
        self.bus, self.board = bus, board
        self.key = f"kinbot/{robot or bus.robot}/obstacle"
        self._handle: Any = None
        self._lock = threading.Lock()

    def pages(self, n: int) -> None:
        with self._lock:
            if n and self._handle is None:
                self._handle = self.bus.subscribe(self.key, "ObstacleEvent", self.board.on_obstacle)
            elif not n and self._handle is not None:
                self.bus.undeclare(self._handle)
                self._handle = None
                self.board.forget_obstacle()


def robot_page(cfg: ConsoleConfig, bus: Bus, robot: str) -> tuple[RobotPage, WhileWatched]:
    """One robot's board fed from its keys, and its buttons."""
    board = Board(cfg.track_step_m, cfg.track_points)
    base = f"kinbot/{robot}"
    bus.subscribe(f"{base}/pose", "PoseEstimate", board.on_pose)
    bus.subscribe(f"{base}/path", "Path", board.on_path)
    bus.subscribe(f"{base}/nav/state", "NavState", board.on_nav)
    bus.watch_alive(f"{base}/health/*", board.on_alive)
    return RobotPage(board, Steering(bus, robot)), WhileWatched(bus, board, robot)


def run(cfg: ConsoleConfig, ctx: Context) -> None:
    bus = ctx.bus
    robots = list(cfg.robots) or [ctx.robot]
    pages: dict[str, RobotPage] = {}
    watched: dict[str, WhileWatched] = {}
    for r in robots:
        pages[r], watched[r] = robot_page(cfg, bus, r)
    follower = MapFollower(bus, cfg.site, ctx.stop, ctx.log)
    server = ConsoleServer(
        pages, ctx.log, cfg.update_rate_hz, lambda robot, n: watched[robot].pages(n)
    )
    ctx.extra_stats = lambda: {
        "pages": server.open_pages(),
        "commands_sent": sum(p.steering.sent for p in pages.values()),
        **{
            k: sum(p.board.counts[k] for p in pages.values()) for k in pages[robots[0]].board.counts
        },
    }
    started = threading.Event()
    web = threading.Thread(
        target=server.serve, args=(cfg.host, cfg.port, started), name="web", daemon=True
    )
    web.start()
    started.wait()
    if not server.url:
        raise KinbotError(f"console: cannot serve on {cfg.host}:{cfg.port}")
    boards = [p.board for p in pages.values()]
    workers = [threading.Thread(target=follow_map, args=(follower, boards, ctx), name="map")]
    for r in robots:
        args = (cfg, r, pages[r].board, ctx, lambda r=r: server.open_pages(r))
        workers.append(threading.Thread(target=poll_stats, args=args, name=f"stats-{r}"))
    for w in workers:
        w.daemon = True
        w.start()
    ctx.log.info("console on %s (robots: %s)", server.url, ", ".join(robots))
    ctx.ready()  # the page is served; the map and the robot show up on it as they come
    ctx.wait()
    server.stop()
    web.join(1.5)


def main(argv: list[str] | None = None) -> int:
    return service.main("console", ConsoleConfig, run, argv)
