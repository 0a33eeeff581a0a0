"""The live bridge: the robot's topics and the site map on a Foxglove WebSocket server.

Inputs: kinbot/<robot>/pose (PoseEstimate), odom (Odometry), path (Path), depth (DepthFrame),
obstacle (ObstacleEvent), nav/state (NavState); the map from kinbot/site/<site>/map, asked for
at start and again on each kinbot/site/<site>/map/version. Output: the Foxglove topics of
`convert.Converter` on ws://<host>:<port>. Bus callbacks share one converter under a lock.
The server keeps no history, so the latest map, path and track are sent again to a new
subscriber (the map may not change for hours, the track while the robot stands).
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove import channels
from foxglove.websocket import ChannelView, Client, ServerListener

from common.mapclient import MapFollower
from common.service import Context

from .convert import INPUTS, Converter, map_message


@dataclass(frozen=True)
class BridgeConfig:
    """The `foxglove_bridge:` block of deploy/params.yaml."""

    site: str = "lab"
    host: str = "127.0.0.1"  # loopback by default: the server has no login
    port: int = 8765
    depth_rate_hz: float = 2.0  # depth image and cloud at most this often (0 = every frame)
    depth_stride: int = 2  # every n-th depth pixel in the image (the cloud takes every 4th)
    track_step_m: float = 0.05  # the track keeps a pose this far from the last kept one
    map_timeout_s: float = 2.0


LATCHED = ("/map", "/path", "/track")  # a new subscriber gets their latest message at once


class Bridge(ServerListener):  # on_subscribe: the latched topics
    def __init__(self, cfg: BridgeConfig, ctx: Context, fctx: foxglove.Context) -> None:
        self.cfg, self.ctx, self.fctx = cfg, ctx, fctx
        period = int(1e9 / cfg.depth_rate_hz) if cfg.depth_rate_hz > 0 else 0
        self.conv = Converter(
            depth_period_ns=period,
            depth_stride=max(1, cfg.depth_stride),
            track_step_m=cfg.track_step_m,
        )
        self.lock = threading.Lock()
        self.channels: dict[str, Any] = {}
        self.latest: dict[str, Any] = {}  # LATCHED topic -> its latest Foxglove message
        self.resend: queue.Queue[str] = queue.Queue()
        self.received = 0
        self.sent = 0
        self.map_version = -1

    def log(self, schema: str, msg: Any) -> None:
        with self.lock:
            self.received += 1
            for topic, fmsg in self.conv.convert(schema, msg):
                ch = self.channels.get(topic)
                if ch is None:
                    # the SDK's typed channel for this message type, e.g. GridChannel
                    cls = getattr(channels, type(fmsg).__name__ + "Channel")
                    ch = self.channels[topic] = cls(topic, context=self.fctx)
                ch.log(fmsg)
                self.sent += 1
                if topic in LATCHED:
                    self.latest[topic] = fmsg

    def on_subscribe(self, _client: Client, channel: ChannelView) -> None:
        # called on the server's thread: the resend happens on ours
        if channel.topic in LATCHED:
            self.resend.put(channel.topic)

    def resend_latched(self) -> None:
        while self.ctx.running():
            try:
                topic = self.resend.get(timeout=0.2)
            except queue.Empty:
                continue
            with self.lock:
                if topic in self.latest:
                    self.channels[topic].log(self.latest[topic])
                    self.sent += 1

    def inbound(self, schema: str) -> Any:
        def cb(msg: Any, _key: str) -> None:
            self.log(schema, msg)

        return cb

    def follow_map(self) -> None:
        follower = MapFollower(
            self.ctx.bus, self.cfg.site, self.ctx.stop, self.ctx.log, self.cfg.map_timeout_s
        )
        while (grid := follower.next_map()) is not None:
            self.log("Map", map_message(grid, self.cfg.site))
            self.map_version = grid.version
            self.ctx.log.info("map version %d sent", grid.version)

    def stats(self) -> dict[str, Any]:
        return {"received": self.received, "sent": self.sent, "map_version": self.map_version}


def run(cfg: BridgeConfig, ctx: Context) -> None:
    fctx = foxglove.Context()
    bridge = Bridge(cfg, ctx, fctx)
    server = foxglove.start_server(
        name="kinbot", host=cfg.host, port=cfg.port, context=fctx, server_listener=bridge
    )
    try:
        ctx.extra_stats = bridge.stats
        for suffix, schema in INPUTS.items():
            ctx.bus.subscribe(ctx.bus.key(suffix), schema, bridge.inbound(schema))
        threads = [
            threading.Thread(target=bridge.follow_map, name="map", daemon=True),
            threading.Thread(target=bridge.resend_latched, name="resend", daemon=True),
        ]
        for t in threads:
            t.start()
        ctx.log.info("foxglove server on ws://%s:%d", cfg.host, server.port)
        ctx.ready()
        ctx.stop.wait()
        for t in threads:
            t.join(timeout=0.5)  # the map thread may be in a query: it is a daemon
    finally:
        server.stop()
