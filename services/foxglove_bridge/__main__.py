"""python -m services.foxglove_bridge {serve,export} ..."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common import service
from common.errors import KinbotError
from common.gridmap import load_map_server
from common.recording import RecordingError

from .export import export
from .serve import BridgeConfig, run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.foxglove_bridge", description="kinbot in the Foxglove app"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="a live Foxglove WebSocket server fed from the bus")
    service.add_service_args(s)
    e = sub.add_parser("export", help="a recording rewritten with Foxglove schemas")
    e.add_argument("src", type=Path, metavar="IN.mcap")
    e.add_argument("out", type=Path, metavar="OUT.mcap")
    e.add_argument("--keep-msgpack", action="store_true", help="copy the original channels too")
    e.add_argument(
        "--depth-rate", type=float, default=0.0, metavar="HZ", help="depth at most this often"
    )
    e.add_argument(
        "--map", type=Path, metavar="MAP.yaml", help="the site map (ROS map_server) to include"
    )
    e.add_argument("--site", default="lab", help="the site the map is of")
    e.add_argument("--robot", default="r1", help="the robot whose keys are converted")
    args = p.parse_args(argv)
    if args.cmd == "serve":
        return service.run_service("foxglove_bridge", BridgeConfig, run, args)
    try:
        site_map = load_map_server(args.map) if args.map else None
        counts = export(
            args.src, args.out, args.keep_msgpack, args.depth_rate, site_map, args.site, args.robot
        )
    except (RecordingError, KinbotError, OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for topic, n in sorted(counts.items()):
        print(f"{topic:<40} {n:>9}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
