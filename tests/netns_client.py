"""A bus session for the namespace tests, run inside a namespace (`ip netns exec NS python -m ...`).

    python -m tests.netns_client goal --config SECRETS/clients/operator.json5 --x 7.9 --y 2.8
    python -m tests.netns_client listen --config ... --connect tls/127.0.0.1:7447 -k kinbot/r1/depth
    python -m tests.netns_client put --config ... --connect tls/10.77.0.1:7448 [--cfg K:V ...] -k KEY

One line per thing that happened, flushed, so a test reads them from the log:
`goal`: "nav: STATE REASON" on every change, exit 0 on "arrived", 1 on "failed";
`listen`: "listening", then "heard KEY" per sample or query (`-q KEY`: a queryable); `put`:
"connected" (or "refused: WHY", exit 3), then "put KEY" per put and "asked KEY" per query (`-q`),
every `--period-s` until stopped. SIGINT/SIGTERM end each cleanly.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Any

from common.bus import Bus, open_bus
from common.errors import BusError

FINAL = ("arrived", "failed")


def _session(args: argparse.Namespace) -> Bus | None:
    try:
        bus = open_bus(args.connect or (), args.robot, args.config, overrides=args.cfg)
    except BusError as e:
        print(f"refused: {e}", flush=True)
        return None
    print("connected", flush=True)
    return bus


def goal(bus: Bus, args: argparse.Namespace, stop: threading.Event) -> int:
    """Send a goal once the navigator is heard; follow its state until the goal ends."""
    last: dict[str, Any] = {}
    heard = threading.Event()
    done = threading.Event()

    def on_nav(m: dict[str, Any], _k: str) -> None:
        heard.set()
        if m.get("goal_id") != args.id and last:
            return
        if (m["state"], m.get("reason", "")) != (last.get("state"), last.get("reason")):
            print(f"nav: {m['state']} {m.get('reason', '')}".rstrip(), flush=True)
        last.update(m)
        if m.get("goal_id") == args.id and m["state"] in FINAL:
            done.set()

    bus.subscribe(bus.key("nav/state"), "NavState", on_nav)
    while not heard.wait(0.1):
        if stop.is_set():
            return 130
    msg = {"stamp_ns": time.time_ns(), "x": args.x, "y": args.y, "id": args.id}
    bus.publish(bus.key("goal"), "Goal", msg)
    print(f"goal ({args.x:.2f}, {args.y:.2f}) sent", flush=True)
    while not done.wait(0.1):
        if stop.is_set():
            return 130
    return 0 if last.get("state") == "arrived" else 1


def listen(bus: Bus, args: argparse.Namespace, stop: threading.Event) -> int:
    for key in args.key:
        bus.subscribe_raw(key, lambda k, _p: print(f"heard {k}", flush=True))

    def asked(k: str, _p: bytes | None, _params: dict[str, str]) -> list[tuple[str, bytes]]:
        print(f"heard {k}", flush=True)
        return []

    for key in args.query:
        bus.transport.queryable(key, asked)
    print("listening", flush=True)
    stop.wait()
    return 0


def put(bus: Bus, args: argparse.Namespace, stop: threading.Event) -> int:
    payload = args.payload.encode()
    while not stop.is_set():
        for key in args.key:
            bus.transport.put(key, payload)
            print(f"put {key}", flush=True)
        for key in args.query:
            bus.transport.get(key, payload, args.period_s)
            print(f"asked {key}", flush=True)
        stop.wait(args.period_s)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.netns_client", description=__doc__)
    ap.add_argument("what", choices=["goal", "listen", "put"])
    ap.add_argument("--connect", action="append")
    ap.add_argument("--config")
    ap.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE")
    ap.add_argument("--robot", default="r1")
    ap.add_argument("-k", "--key", action="append", default=[])
    ap.add_argument("-q", "--query", action="append", default=[], help="listen: answer; put: ask")
    ap.add_argument("--x", type=float, default=0.0, help="goal in the map frame (m)")
    ap.add_argument("--y", type=float, default=0.0)
    ap.add_argument("--id", default="netns")
    ap.add_argument("--payload", default="forged", help="put: the bytes put on every key")
    ap.add_argument("--period-s", type=float, default=0.2)
    args = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    bus = _session(args)
    if bus is None:
        return 3
    try:
        return {"goal": goal, "listen": listen, "put": put}[args.what](bus, args, stop)
    finally:
        bus.close()


if __name__ == "__main__":
    sys.exit(main())
