"""The motor gateway service: MotionCommands over the serial line to the wheel firmware.

    python -m services.motor_gateway [bus flags] [--set port=/dev/ttyUSB0]

Inputs: MotionCommand on `kinbot/<robot>/motor/cmd`; a person's OperatorStop on
`kinbot/<robot>/stop` (hold: pause and let nothing move the wheels until released). Outputs: MotorState on
`kinbot/<robot>/motor/state` (on a change of anything but the travelled distance, and every
`state_period_s` with it; also a queryable answering the latest) and encoder Odometry on
`kinbot/<robot>/odom` (each status poll, ≥ 10 Hz).
With `port: auto` the simulator's pty is asked for on `kinbot/sim/<robot>/serial` until a
simulator answers, for as long as the gateway runs (there is no fall-back device: a real one is
named, `--set port=/dev/ttyUSB0`); a link lost with `auto` asks again, so a simulator restarted
on another pty is found. Ready (health token) while the port is open and the firmware answers.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from common import service
from common.bus import Publisher, Reply
from common.errors import BusError, ValidationError
from common.messages import (
    MotionCommand,
    MotorState,
    Odometry,
    OperatorStop,
    SerialPort,
)
from common.service import Context
from services.motor_gateway.link import CommandError, LinkConfig, MotorLink


@dataclass(frozen=True)
class GatewayConfig:
    port: str = "auto"  # a device path (/dev/ttyUSB0), or auto: the simulator's pty, only
    lookup_period_s: float = 1.0  # auto: pause between questions to a simulator not answering
    baudrate: int = 9600
    reply_timeout_s: float = 0.06
    max_retries: int = 5
    poll_moving_s: float = 0.05
    poll_idle_s: float = 0.1
    heartbeat_s: float = 0.2
    reconnect_s: float = 0.25
    state_period_s: float = 0.2
    wheel_circumference_m: float = 0.471230
    counts_per_rev: int = 40
    track_m: float = 0.36
    # a navigator once heard and silent this long (its NavState comes at >= 4 Hz) while a motion
    # moves: stop it. The robot's own limit, not the bus's: a cut link may keep the navigator's
    # health token alive here until the link's lease runs out, or longer
    navigator_silence_s: float = 1.0


def serial_key(ctx: Context) -> str:
    return f"kinbot/sim/{ctx.robot}/serial"


def ask_simulator(ctx: Context) -> str | None:
    """The simulator's pty path, or None when no simulator answers."""
    try:
        replies: list[Reply[SerialPort]] = ctx.bus.get(serial_key(ctx), "SerialPort", timeout_s=0.5)
    except BusError:
        return None
    for r in replies:
        if r.msg is not None:
            return str(r.msg["path"])
    return None


def find_port(cfg: GatewayConfig, ctx: Context) -> str | None:
    """`port` as given; with `auto` the simulator's pty, asked for until one answers (None
    once stopped). Never a device path nobody named."""
    if cfg.port != "auto":
        return cfg.port
    ctx.waiting_for(f"simulator pty on {serial_key(ctx)}")
    while not ctx.stop.is_set():
        path = ask_simulator(ctx)
        if path is not None:
            ctx.log.info("simulator pty %s (from %s)", path, serial_key(ctx))
            return path
        ctx.wait(cfg.lookup_period_s)
    return None


def check_link(
    cfg: GatewayConfig, ctx: Context, link: MotorLink, state: MotorState, lookup: bool
) -> None:
    """Health follows the link; with `auto` a lost link asks the simulator for its pty again
    (when `lookup`: once per `lookup_period_s`)."""
    if state["link_ok"]:
        if not ctx.is_ready():
            ctx.ready()
        return
    if ctx.is_ready():
        ctx.not_ready(f"serial link lost on {link.port}: {state['reason'] or 'no reply'}")
    if not lookup:
        return
    if cfg.port != "auto":
        ctx.waiting_for(f"firmware answering on {link.port}")
        return
    path = ask_simulator(ctx)
    if path is None:
        # a killed simulator leaves its pty name behind, and the next pty may reuse the
        # number: open nothing until a simulator names its pty again
        link.set_port("")
        ctx.waiting_for(f"simulator pty on {serial_key(ctx)}")
        return
    if path != link.port:
        ctx.log.info("simulator pty %s (from %s)", path, serial_key(ctx))
        link.set_port(path)
    ctx.waiting_for(f"firmware answering on {path}")


class Heartbeat:
    """When the navigator was last heard; silent() once it was heard and then not for
    `limit_s` (never before the first beat: a gateway driven without a navigator)."""

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self._last: float | None = None
        self._lock = threading.Lock()

    def beat(self) -> None:
        with self._lock:
            self._last = time.monotonic()

    def reset(self) -> None:
        with self._lock:
            self._last = None

    def silence_s(self) -> float:
        with self._lock:
            return 0.0 if self._last is None else time.monotonic() - self._last

    def silent(self) -> bool:
        return self.silence_s() > self.limit_s


def run(cfg: GatewayConfig, ctx: Context) -> None:
    port = find_port(cfg, ctx)
    if port is None:
        return
    ctx.waiting_for(f"firmware answering on {port}")
    lcfg = LinkConfig(
        port=port,
        baudrate=cfg.baudrate,
        reply_timeout_s=cfg.reply_timeout_s,
        max_retries=cfg.max_retries,
        poll_moving_s=cfg.poll_moving_s,
        poll_idle_s=cfg.poll_idle_s,
        heartbeat_s=cfg.heartbeat_s,
        reconnect_s=cfg.reconnect_s,
        wheel_circumference_m=cfg.wheel_circumference_m,
        counts_per_rev=cfg.counts_per_rev,
        track_m=cfg.track_m,
    )
    bus = ctx.bus
    state_pub: Publisher[MotorState] = bus.publisher(bus.key("motor/state"), "MotorState")
    odom_pub: Publisher[Odometry] = bus.publisher(bus.key("odom"), "Odometry")
    link = MotorLink(lcfg, on_state=changes(state_pub.put), on_odom=odom_pub.put)

    def on_cmd(msg: MotionCommand, key: str) -> None:
        try:
            link.command(msg["kind"], msg["magnitude"], msg["id"])
        except CommandError as e:  # counted by reason, logged once
            ctx.bus.counters.reject(key, ValidationError(str(e), "command"))

    def on_stop(msg: OperatorStop, key: str) -> None:
        by = msg.get("by", "") or "operator"
        if msg["hold"]:
            ctx.log.warning("stop held by %s: the wheels stay still until released", by)
            link.hold(by)
        else:
            ctx.log.info("stop released by %s", by)
            link.release()

    def on_navigator(key: str, alive: bool) -> None:
        # the navigator died or stopped: no motion it started may go on without it
        if not alive and link.state()["state"] in ("moving", "paused"):
            ctx.log.warning("%s gone: stopping the motion under way", key)
            link.command("stop")

    heard = Heartbeat(cfg.navigator_silence_s)
    bus.subscribe(bus.key("nav/state"), "NavState", lambda _m, _k: heard.beat())
    bus.subscribe(bus.key("motor/cmd"), "MotionCommand", on_cmd)
    bus.subscribe(bus.key("stop"), "OperatorStop", on_stop)
    bus.watch_alive(bus.key("health/navigator"), on_navigator)
    bus.queryable(bus.key("motor/state"), "MotorState", lambda *_: link.state())
    ctx.extra_stats = lambda: {"port": link.port, **vars(link.stats)}
    ctx.log.info("serial link on %s at %d baud", port, cfg.baudrate)
    link.start()
    next_check_s = 0.0
    try:
        while not ctx.wait(cfg.state_period_s):
            state = link.state()
            state_pub.put(state)
            lookup = time.monotonic() >= next_check_s
            if lookup and not state["link_ok"]:
                next_check_s = time.monotonic() + cfg.lookup_period_s
            check_link(cfg, ctx, link, state, lookup)
            if state["state"] in ("moving", "paused") and heard.silent():
                ctx.log.warning(
                    "no NavState for %.1f s: stopping the motion under way", heard.silence_s()
                )
                heard.reset()  # once per silence; the next motion needs a navigator again
                link.command("stop")
    finally:
        link.stop()  # sends a last stop frame


def changes(put: Callable[[MotorState], None]) -> Callable[[MotorState], None]:
    """The link's state changes to publish: the travelled distance alone changes at every poll
    of a motion, and goes out with the periodic state (four consumers take each MotorState)."""
    last: dict[str, Any] = {}
    lock = threading.Lock()  # the link's I/O thread and a person's stop both report

    def on_state(msg: MotorState) -> None:
        with lock:
            news = any(
                v != last.get(k) for k, v in msg.items() if k not in ("travelled", "stamp_ns")
            )
            last.clear()
            last.update(msg)
        if news:
            put(msg)

    return on_state


def main(argv: list[str] | None = None) -> int:
    return service.main("motor_gateway", GatewayConfig, run, argv)


if __name__ == "__main__":
    sys.exit(main())
