"""A zenoh router in a Python process: `python -m common.router [--listen tcp/127.0.0.1:7447]`.

Reads `deploy/zenoh/router.json5` (multicast scouting off) and applies the same bus flags as every
service. Prints `router listening on ...` once ready, runs until SIGINT/SIGTERM. A router with
access control also logs zenoh's warnings and one line per refused message
(`access control refused Put (ingress) on <key> from <user>`, see common/acl_log.py); set
$RUST_LOG to log with zenoh's own filter instead.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import threading

import zenoh

from common.acl_log import TRACE_FILTER, RefusalLog
from common.errors import BusError
from common.zenohconf import DEPLOY_ZENOH, zenoh_config


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now, for a router of one's own (tests, the demo)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m common.router", description=__doc__)
    p.add_argument("--config", default=DEPLOY_ZENOH / "router.json5")
    p.add_argument("--listen", action="append", metavar="ENDPOINT")
    p.add_argument("--connect", action="append", metavar="ENDPOINT")
    p.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE")
    args = p.parse_args(argv)
    refusals = None
    try:
        conf = zenoh_config(
            args.config, args.connect or (), args.listen or (), args.cfg, mode="router"
        )
        if json.loads(conf.get_json("access_control/enabled")):
            if "RUST_LOG" not in os.environ:
                refusals = RefusalLog()
                refusals.start()
            zenoh.init_log_from_env_or(TRACE_FILTER)
        session = zenoh.open(conf)
    except (BusError, zenoh.ZError) as e:
        print(f"router: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    endpoints = json.loads(conf.get_json("listen/endpoints"))
    print(f"router listening on {', '.join(endpoints)}", flush=True)
    stop.wait()
    session.close()
    print("router stopped", flush=True)
    if refusals is not None:
        refusals.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
