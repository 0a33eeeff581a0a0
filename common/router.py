"""A zenoh router in a Python process: `python -m common.router [--listen tcp/127.0.0.1:7447]`.

Reads `deploy/zenoh/router.json5` (multicast scouting off) and applies the same bus flags as every
service. Prints `router listening on ...` once ready, runs until SIGINT/SIGTERM. zenoh's own log
goes to stderr at the level of `RUST_LOG` (errors only when unset); e.g.
`RUST_LOG=zenoh::net::routing::interceptor::access_control=trace,error` logs every message the
ACL refuses, with the session's login name.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading

import zenoh

from common.bus import DEPLOY_ZENOH, zenoh_config
from common.errors import BusError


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
    zenoh.init_log_from_env_or("error")
    try:
        conf = zenoh_config(
            args.config, args.connect or (), args.listen or (), args.cfg, mode="router"
        )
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
