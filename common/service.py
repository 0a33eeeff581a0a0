"""The service runner: config, bus session, liveliness, stats, logging and clean shutdown.

    def run(cfg: PlannerConfig, ctx: Context) -> None:   # returns once ctx.stop is set
        ...

    if __name__ == "__main__":
        sys.exit(service.main("planner", PlannerConfig, run))

Readiness: the health liveliness token `kinbot/<robot>/health/<name>` is declared only when the
service calls `ctx.ready()` (it can do its job: code compiled, map loaded, port open, first frame
out) and withdrawn by `ctx.not_ready(reason)`; until then `ctx.waiting_for(what)` names what it
waits for, and the stats reply (`ready`, `waiting_for`) says so to the launcher and to people.

SIGINT/SIGTERM set `ctx.stop`; `run` is expected to return promptly, after which the liveliness
token is withdrawn and the session closed. If that takes longer than `shutdown_timeout_s` the
process exits hard (status 3) so that no supervisor waits on a stuck service.
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from common import config
from common.bus import Bus, add_bus_args, bus_from_args
from common.errors import KinbotError

T = TypeVar("T")
START_GATE_ENV = "KINBOT_START_GATE"  # the launcher sets it (services/launch/supervisor.py)
_exited = threading.Event()  # set once run_service has closed everything


# inside quotes: backslash, quote and the usual control characters get short escapes
_QUOTED_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r", "\t": "\\t"}


def logfmt_value(value: object, quote: bool = False) -> str:
    """`value` as one logfmt value: bare if it is a plain token (and not `quote`), else
    double-quoted with backslash, quote and control characters escaped (any other unprintable
    character as \\uXXXX)."""
    s = str(value)
    if not quote and s and s.isprintable() and not any(c in s for c in ' ="\\'):
        return s
    out = []
    for c in s:
        if c in _QUOTED_ESCAPES:
            out.append(_QUOTED_ESCAPES[c])
        elif not c.isprintable():
            out.append(f"\\u{ord(c):04x}" if ord(c) <= 0xFFFF else f"\\U{ord(c):08x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def logfmt_key(key: object) -> str:
    """A key that cannot break the line: anything but letters, digits, `_`, `.`, `-` becomes `_`."""
    k = "".join(c if c.isalnum() or c in "_.-" else "_" for c in str(key))
    return k or "_"


class LogfmtFormatter(logging.Formatter):
    """`ts=... level=INFO service=planner msg="..." key=value` — one event per line.

    Every line parses back to the same keys and values with a logfmt parser; msg is always
    quoted (so `msg="ready"` can be searched for), other values only when they need it."""

    def __init__(self, service: str) -> None:
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        msg = logfmt_value(record.getMessage(), quote=True)
        line = (
            f"ts={ts}.{int(record.msecs):03d}Z level={record.levelname}"
            f" service={logfmt_value(self.service)} msg={msg}"
        )
        for k, v in getattr(record, "fields", {}).items():
            line += f" {logfmt_key(k)}={logfmt_value(v)}"
        if record.exc_info:
            line += " exc=" + logfmt_value(self.formatException(record.exc_info))
        return line


def setup_logging(service: str, level: str = "INFO") -> logging.Logger:
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(LogfmtFormatter(service))
    root = logging.getLogger()
    root.handlers[:] = [h]
    root.setLevel(level.upper())
    return logging.getLogger(f"kinbot.{service}")


@dataclass
class Context:
    name: str
    bus: Bus
    log: logging.Logger
    stop: threading.Event = field(default_factory=threading.Event)
    started_s: float = field(default_factory=time.monotonic)
    # extra figures for the stats reply, e.g. {"frames_gaps": 3}
    extra_stats: Callable[[], dict[str, Any]] = lambda: {}
    waiting: str = "start-up"  # what the service still waits for ("" once ready)
    _token: Any = None
    _ready_lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def health_key(self) -> str:
        return f"kinbot/{self.robot}/health/{self.name}"

    def is_ready(self) -> bool:
        # under the lock: the token is visible to others before `bus.token` returns
        with self._ready_lock:
            return self._token is not None

    def waiting_for(self, what: str) -> None:
        """Name what the service waits for before it can be ready (shown in stats and logs)."""
        if what != self.waiting:
            self.log.info("waiting for %s", what)
        self.waiting = what

    def ready(self) -> None:
        """Declare the health token: the service can do its job. Idempotent."""
        with self._ready_lock:
            if self._token is not None or self.stop.is_set():
                return
            self._token = self.bus.token(self.health_key)
            self.waiting = ""
        self.log.info("ready")

    def not_ready(self, reason: str) -> None:
        """Withdraw the health token until `ready()` is called again."""
        with self._ready_lock:
            token, self._token = self._token, None
            self.waiting = reason
        if token is not None:
            # a service stopping on request is no cause for a warning
            level = logging.INFO if self.stop.is_set() else logging.WARNING
            self.log.log(level, "not ready: %s", reason)
            token.undeclare()

    @property
    def robot(self) -> str:
        return self.bus.robot

    def running(self) -> bool:
        return not self.stop.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Sleep until stop (True) or the timeout (False)."""
        return self.stop.wait(timeout_s)

    def stats(self) -> dict[str, Any]:
        return {
            "stamp_ns": time.time_ns(),
            "service": self.name,
            "robot": self.robot,
            "uptime_s": time.monotonic() - self.started_s,
            "ready": self.is_ready(),
            "waiting_for": self.waiting,
            **self.bus.counters.snapshot(),
            "extra": self.extra_stats(),
        }


def add_service_args(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    g = parser.add_argument_group("service")
    g.add_argument("--params", type=Path, help=f"parameter file (default {config.PARAMS})")
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one parameter of this service",
    )
    g.add_argument("--log-level", default=os.environ.get("KINBOT_LOG_LEVEL", "INFO"))


def install_stop(stop: threading.Event, log: logging.Logger, timeout_s: float) -> None:
    """SIGINT/SIGTERM → stop.set(); a second signal or a stuck shutdown exits hard."""

    def hard_exit() -> None:
        if not _exited.wait(timeout_s):
            log.error("shutdown took longer than %.1f s, exiting hard", timeout_s)
            faulthandler.dump_traceback(all_threads=True)  # where it was stuck, on stderr
            logging.shutdown()
            os._exit(3)

    def on_signal(signum: int, _frame: Any) -> None:
        if stop.is_set():
            os._exit(130)
        log.info("stopping on %s", signal.Signals(signum).name)
        stop.set()
        threading.Thread(target=hard_exit, daemon=True).start()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def wait_for_start() -> bool:
    """Under the launcher, a node's process is loaded (its imports done) before the nodes it
    needs are ready, and waits here, before its bus session, until the launcher writes "go" on
    the start gate (the pipe named by KINBOT_START_GATE). False if the launcher closed it
    instead (stopping). Without a gate: True at once."""
    fd = os.environ.pop(START_GATE_ENV, None)
    if fd is None:
        return True
    with os.fdopen(int(fd), "rb") as gate:
        return gate.read(2) == b"go"


def run_service(
    name: str,
    cfg_cls: type[T],
    run: Callable[[T, Context], None],
    args: argparse.Namespace,
    shutdown_timeout_s: float = 1.8,
    preload: Callable[[], None] | None = None,
) -> int:
    """Load the config, open the bus, announce liveliness and stats, call `run`, close.

    `preload` (loading compiled code, say) runs before the start gate, while the launcher still
    waits for the nodes this one needs; `run` may do the same work again, then at no cost."""
    log = setup_logging(name, args.log_level)
    try:
        cfg = config.load(cfg_cls, name, args.params, config.parse_overrides(args.set))
        if preload is not None:
            preload()
        if not wait_for_start():
            log.info("stopped before its start")
            return 0
        bus = bus_from_args(args)
    except KinbotError as e:
        log.error("%s", e)
        return 2
    ctx = Context(name, bus, log)
    install_stop(ctx.stop, log, shutdown_timeout_s)
    bus.queryable(f"kinbot/{bus.robot}/{name}/stats", "Stats", lambda _r, _k, _p: ctx.stats())
    log.info("started (robot %s)", bus.robot)
    code = 0
    try:
        run(cfg, ctx)
    except KinbotError as e:
        log.error("%s", e)
        code = 2
    except Exception:
        log.exception("crashed")
        code = 1
    finally:
        ctx.stop.set()
        try:
            ctx.not_ready("stopping")
        finally:
            bus.close()
        log.info("stopped")
        _exited.set()
    return code


def main(
    name: str,
    cfg_cls: type[T],
    run: Callable[[T, Context], None],
    argv: list[str] | None = None,
    shutdown_timeout_s: float = 1.8,
    preload: Callable[[], None] | None = None,
) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}")
    add_service_args(parser)
    args = parser.parse_args(argv)
    return run_service(name, cfg_cls, run, args, shutdown_timeout_s, preload)


def run_commands(
    prog: str,
    description: str,
    adders: list[Callable[[Any], None]],
    argv: list[str] | None = None,
) -> int:
    """A service's `python -m` dispatcher: each of `adders` registers its subcommand's parser
    on the subparsers and sets `func`; the chosen one runs and its code is returned."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in adders:
        add(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))
