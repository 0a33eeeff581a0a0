"""`make up`: the router, the simulator and every service of a launch profile, in one command.

    python -m services.launch [--profile all-in-one] [--world worlds/default.yaml] [--map maps/default]

Logs are prefixed by process name; a process that crashes is restarted (and the restart logged);
Ctrl-C stops everything cleanly.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from services.launch.supervisor import Child, Supervisor

ROOT = Path(__file__).resolve().parents[2]


def build_children(profile: Path, values: dict[str, str]) -> list[Child]:
    spec = yaml.safe_load(profile.read_text())
    children = []
    if spec.get("router"):
        children.append(
            Child("router", [sys.executable, "-m", "common.router", "--listen", values["router"]])
        )
    for p in spec["processes"]:
        argv = [sys.executable, *[str(a).format(**values) for a in p["cmd"]]]
        children.append(Child(p["name"], argv, restart=p.get("restart", True)))
    return children


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.launch", description=__doc__)
    ap.add_argument("--profile", default="all-in-one")
    ap.add_argument("--router", default="tcp/127.0.0.1:7447")
    ap.add_argument("--robot", default="r1")
    ap.add_argument("--site", default="lab")
    ap.add_argument("--world", default=str(ROOT / "worlds" / "default.yaml"))
    ap.add_argument("--map", default=str(ROOT / "maps" / "default"))
    ap.add_argument("--runs", default=str(ROOT / "runs"))
    ap.add_argument("--only", nargs="*", help="start only these processes (and the router)")
    args = ap.parse_args(argv)
    profile = ROOT / "deploy" / "launch" / f"{args.profile}.yaml"
    if not profile.exists():
        print(f"no launch profile {profile}", file=sys.stderr)
        return 2
    Path(args.runs).mkdir(parents=True, exist_ok=True)
    if not (Path(args.map) / "map.yaml").exists() and Path(args.map) == ROOT / "maps" / "default":
        from services.demo.mission import MissionSpec, ensure_map

        ensure_map(
            MissionSpec(map_dir=Path(args.map)), lambda text: print(f"{'launch':>14} | {text}")
        )
    values = {"router": args.router, "robot": args.robot, "site": args.site, "world": args.world,
              "map": args.map, "runs": args.runs, "time": time.strftime("%Y%m%d-%H%M%S")}  # fmt: skip
    children = build_children(profile, values)
    if args.only:
        children = [c for c in children if c.name in args.only or c.name == "router"]
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    sup = Supervisor(children)
    sup.say(
        "launch", f"profile {args.profile}: {', '.join(c.name for c in children)}; Ctrl-C stops all"
    )
    sup.run(stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
