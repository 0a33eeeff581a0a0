"""The aiohttp server: the page, its static files and one WebSocket per open page.

It runs its own event loop on its own thread; the bus callbacks only write the Board. Every
`1 / update_rate_hz` each client is sent the parts that changed since it was last sent any.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from common.errors import MessageError

from .board import Board
from .steer import Steering

STATIC = Path(__file__).parent / "static"


def same_origin(origin: str | None, host: str | None) -> bool:
    """A WebSocket from our own page (or from a tool that sends no Origin): another site open
    in the same browser must not steer the robot through it."""
    if origin is None:
        return True
    return host is not None and urlsplit(origin).netloc == host


@dataclass
class RobotPage:
    """What one robot's page reads (its board) and sends (its steering)."""

    board: Board
    steering: Steering


class ConsoleServer:
    """Serves a page per robot (`/?robot=r2`, the first robot without one); each page also
    gets the site's other robots' poses (`others`) and the robots' names (`robots`)."""

    def __init__(
        self,
        pages: dict[str, RobotPage],
        log: logging.Logger,
        update_rate_hz: float,
        on_pages: Callable[[str, int], None] = lambda _r, _n: None,
    ) -> None:
        if not pages:
            raise ValueError("a console needs at least one robot")
        self.pages, self.log = pages, log
        self.robots = list(pages)
        self.on_pages = on_pages  # (robot, open pages of that robot) when it changes
        self.period_s = 1.0 / update_rate_hz
        self.sockets: set[web.WebSocketResponse] = set()
        self._open: dict[str, int] = dict.fromkeys(pages, 0)
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self.url = ""

    def open_pages(self, robot: str | None = None) -> int:
        return len(self.sockets) if robot is None else self._open.get(robot, 0)

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self.index)
        app.router.add_get("/ws", self.websocket)
        app.router.add_static("/static/", STATIC)
        return app

    async def index(self, _req: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html")

    def _opened(self, robot: str, ws: web.WebSocketResponse, delta: int) -> None:
        (self.sockets.add if delta > 0 else self.sockets.discard)(ws)
        self._open[robot] += delta
        self.on_pages(robot, self._open[robot])

    async def websocket(self, req: web.Request) -> web.WebSocketResponse:
        if not same_origin(req.headers.get("Origin"), req.host):
            self.log.warning("WebSocket from origin %s refused", req.headers.get("Origin"))
            raise web.HTTPForbidden(text="cross-origin WebSocket refused")
        robot = req.query.get("robot") or self.robots[0]
        if robot not in self.pages:
            raise web.HTTPNotFound(
                text=f"no robot {robot!r} here (robots: {', '.join(self.robots)})"
            )
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(req)
        self._opened(robot, ws, +1)
        sender = asyncio.ensure_future(self.send_updates(ws, robot))
        try:
            async for m in ws:
                if m.type != WSMsgType.TEXT:
                    continue
                await ws.send_json(self.command(robot, m.data))
        finally:
            sender.cancel()
            self._opened(robot, ws, -1)
        return ws

    def command(self, robot: str, text: str) -> dict[str, Any]:
        try:
            cmd = json.loads(text)
            if not isinstance(cmd, dict):
                raise MessageError("a command is a JSON object")
            done = self.pages[robot].steering.handle(cmd)
        except (ValueError, MessageError) as e:
            self.log.warning("command from %s's page refused: %s", robot, e)
            return {"ack": {"ok": False, "error": str(e)}}
        self.log.info("from %s's page: %s", robot, done)
        return {"ack": {"ok": True, "done": done}}

    def others(self, robot: str) -> dict[str, Any]:
        """The other robots' latest poses, as the page draws them."""
        out = {}
        for name, page in self.pages.items():
            pose = page.board.pose_now() if name != robot else None
            if pose is not None:
                out[name] = pose
        return out

    async def send_updates(self, ws: web.WebSocketResponse, robot: str) -> None:
        seen: dict[str, int] = {}
        board = self.pages[robot].board
        loop = asyncio.get_running_loop()
        tick = loop.time()
        await ws.send_json({"robot": robot, "robots": self.robots})
        shown: dict[str, Any] = {}
        while not ws.closed:
            update = board.changes(seen)
            others = self.others(robot)
            if others != shown:
                update["others"] = shown = others
            if update:
                await ws.send_json(update)
            # on a fixed beat: sleeping a whole period after each send made it 9.8 Hz, not 10;
            # a slow page is not sent a burst to catch up
            tick = max(tick + self.period_s, loop.time())
            await asyncio.sleep(tick - loop.time())

    def serve(self, host: str, port: int, started: threading.Event) -> None:
        """Run the server until `stop()` (call on a thread of its own)."""
        self.loop = asyncio.new_event_loop()
        self.loop.run_until_complete(self._serve(host, port, started))
        self.loop.close()

    async def _serve(self, host: str, port: int, started: threading.Event) -> None:
        self._stop = asyncio.Event()
        runner = web.AppRunner(self.app(), access_log=None, shutdown_timeout=1.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, host, port)
            await site.start()
            self.url = f"http://{host}:{port}/"
            started.set()
            await self._stop.wait()
            for ws in list(self.sockets):  # open pages would hold the shutdown up
                await ws.close()
        finally:
            started.set()  # also when binding failed: the caller looks at `url`
            await runner.cleanup()

    def stop(self) -> None:
        if self.loop is not None and self._stop is not None:
            self.loop.call_soon_threadsafe(self._stop.set)
