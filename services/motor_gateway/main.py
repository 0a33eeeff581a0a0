"""The motor gateway service: MotionCommands over the serial line to the wheel firmware.

    python -m services.motor_gateway [bus flags] [--set port=/dev/ttyUSB0]

Input: MotionCommand on `kinbot/<robot>/motor/cmd`. Outputs: MotorState on
`kinbot/<robot>/motor/state` (on change and every `state_period_s`; also a queryable answering
the latest) and encoder Odometry on `kinbot/<robot>/odom` (each status poll, ≥ 10 Hz).
With `port: auto` the simulator's pty is found through `kinbot/sim/<robot>/serial`; without a
simulator answering, `/dev/ttyUSB0` is used.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

from common import service
from common.service import Context
from services.motor_gateway.link import CommandError, LinkConfig, MotorLink


@dataclass(frozen=True)
class GatewayConfig:
    port: str = "auto"  # a device path, or auto (the simulator's pty, else /dev/ttyUSB0)
    auto_wait_s: float = 5.0  # how long `auto` asks the simulator before falling back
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


def find_port(cfg: GatewayConfig, ctx: Context) -> str:
    if cfg.port != "auto":
        return cfg.port
    deadline = time.monotonic() + cfg.auto_wait_s
    while not ctx.stop.is_set() and time.monotonic() < deadline:
        for r in ctx.bus.get(f"kinbot/sim/{ctx.robot}/serial", "SerialPort", timeout_s=0.5):
            if r.msg is not None:
                return str(r.msg["path"])
        ctx.wait(0.2)
    ctx.log.info("no simulator answered on kinbot/sim/%s/serial: using /dev/ttyUSB0", ctx.robot)
    return "/dev/ttyUSB0"


def run(cfg: GatewayConfig, ctx: Context) -> None:
    port = find_port(cfg, ctx)
    lcfg = LinkConfig(port=port, baudrate=cfg.baudrate, reply_timeout_s=cfg.reply_timeout_s,
                      max_retries=cfg.max_retries, poll_moving_s=cfg.poll_moving_s,
                      poll_idle_s=cfg.poll_idle_s, heartbeat_s=cfg.heartbeat_s,
                      reconnect_s=cfg.reconnect_s, wheel_circumference_m=cfg.wheel_circumference_m,
                      counts_per_rev=cfg.counts_per_rev, track_m=cfg.track_m)  # fmt: skip
    bus = ctx.bus
    state_pub = bus.publisher(bus.key("motor/state"), "MotorState")
    odom_pub = bus.publisher(bus.key("odom"), "Odometry")
    link = MotorLink(lcfg, on_state=state_pub.put, on_odom=odom_pub.put)

    def on_cmd(msg: dict[str, Any], _key: str) -> None:
        try:
            link.command(msg["kind"], msg["magnitude"], msg["id"])
        except CommandError as e:
            ctx.log.warning("refused command %s: %s", msg, e)

    bus.subscribe(bus.key("motor/cmd"), "MotionCommand", on_cmd)
    bus.queryable(bus.key("motor/state"), "MotorState", lambda *_: link.state())
    ctx.extra_stats = lambda: {"port": port, **vars(link.stats)}
    ctx.log.info("serial link on %s at %d baud", port, cfg.baudrate)
    link.start()
    try:
        while not ctx.wait(cfg.state_period_s):
            state_pub.put(link.state())
    finally:
        link.stop()  # sends a last stop frame


def main(argv: list[str] | None = None) -> int:
    return service.main("motor_gateway", GatewayConfig, run, argv)


if __name__ == "__main__":
    sys.exit(main())
