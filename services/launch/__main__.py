"""`make up`: the nodes of a launch profile of the process graph (deploy/graph.yaml), in one command.

    python -m services.launch [--profile all-in-one] [--world worlds/default.yaml] [--map maps/default] [--record-all]
    python -m services.launch --graph            # the nodes, their keys and needs, and exit

Each node starts once the nodes it needs are ready (a health token, the router's port); the
launcher says which node is not ready yet and what it waits for. Logs are prefixed by node name;
a node that crashes is restarted (and the restart logged); Ctrl-C stops everything in reverse
order, each node within its stop budget.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

from common.errors import ConfigError
from common.fleet import parse_robots
from common.paths import ROOT
from services.launch.bringup import Stack
from services.launch.graph import Graph, load_profile
from services.launch.naming import (
    fresh_recording,
    parse_links,
    require_fleet,
    robot_login,
    secrets_dir,
)


def describe(profile: str) -> str:
    g = load_profile(profile)
    lines = [f"profile {profile}:"]
    for n in g.start_order():
        needs = ", ".join(g.local_needs(n)) or "-"
        per = "  (once per robot)" if n.per == "robot" else ""
        lines.append(f"  {n.name:<15} needs {needs}{per}")
        for kind in ("publishes", "events", "subscribes", "queries", "answers"):
            for key, schema in n.keys(kind).items():
                lines.append(f"      {kind:<10} {key}  ({schema})")
    return "\n".join(lines)


def record_all_args(graph: Graph) -> dict[str, list[str]]:
    """`--record-all`: the arguments that make each recorder keep what the graph drops and
    every sample of what it thins (a later --set wins over the profile's)."""
    out: dict[str, list[str]] = {}
    for n in graph.nodes.values():
        if n.drops:
            out.setdefault(n.name, []).extend(["--set", "exclude=[]", "--set", "subscribe=[]"])
        if n.thins:
            out.setdefault(n.name, []).extend(["--set", "rate_limits={}"])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m services.launch",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--profile", default="all-in-one")
    ap.add_argument(
        "--router",
        help="this machine's router endpoint (default: the profile's, or tcp/127.0.0.1:7447)",
    )
    ap.add_argument(
        "--link",
        metavar="ENDPOINT",
        help="split profiles: the robot router's link listener (split-robot) or where the offboard"
        " router reaches it (split-offboard); default: the profile's",
    )
    ap.add_argument(
        "--secrets",
        help="split profiles: the secrets folder (default $KINBOT_SECRETS or deploy/secrets)",
    )
    ap.add_argument("--robot", default="r1")
    ap.add_argument(
        "--robots",
        help="a fleet: r1,r2,r3, or a count (3: r1..r3); the per-robot nodes run once per robot",
    )
    ap.add_argument("--site", default="lab")
    ap.add_argument("--world", default=str(ROOT / "worlds" / "default.yaml"))
    ap.add_argument("--map", default=str(ROOT / "maps" / "default"))
    ap.add_argument("--runs", default=str(ROOT / "runs"))
    ap.add_argument(
        "--console-port", type=int, help="the console's port (default: console.port of params)"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.KEY=VALUE",
        help="a parameter of one node (repeat), e.g. sim.depth_rate_hz=10",
    )
    ap.add_argument("--only", nargs="*", help="start only these nodes (and the router)")
    ap.add_argument("--graph", action="store_true", help="print the profile's graph and exit")
    ap.add_argument(
        "--record-all",
        action="store_true",
        help="record the keys the graph's recorder drops too (the simulator's raw depth), "
        "and every sample of those it thins (depth at its full rate)",
    )
    args = ap.parse_args(argv)
    try:
        graph = load_profile(args.profile)
    except ConfigError as e:
        print(f"launch: {e}", file=sys.stderr)
        return 2
    if args.graph:
        print(describe(args.profile))
        return 0
    try:
        robots = parse_robots(args.robots) if args.robots else [args.robot]
    except ConfigError as e:
        print(f"launch: {e}", file=sys.stderr)
        return 2
    Path(args.runs).mkdir(parents=True, exist_ok=True)
    if "map_store" in graph.nodes and not (Path(args.map) / "map.yaml").exists():
        if Path(args.map) != ROOT / "maps" / "default":
            print(
                f"launch: no map at {args.map} (build one with python -m services.map_store build)",
                file=sys.stderr,
            )
            return 2
        # the map store's own command builds it (the launcher only starts processes)
        build = [sys.executable, "-m", "services.map_store.default_map", "--map", args.map]
        if subprocess.run(build, cwd=ROOT).returncode != 0:
            print("launch: building the default map failed", file=sys.stderr)
            return 1
    secrets = secrets_dir(args.secrets)
    values = {
        "router": args.router or graph.defaults.get("router", "tcp/127.0.0.1:7447"),
        "link": args.link or graph.defaults.get("link", ""),
        "secrets": str(secrets),
        "login": "",
        "robot": robots[0],
        "robots": ",".join(robots),
        "site": args.site,
        "world": args.world,
        "map": args.map,
        "state": f"{args.runs}/state",
        "runs": args.runs,
        "recording": str(fresh_recording(Path(args.runs))),
    }
    try:
        extra = node_settings(args.set, graph)
        if graph.client_config and len(robots) == 1:
            # a split fleet's robot laptop: its users' certificates are its robot's
            values["login"] = robot_login(secrets, robots[0])
        if graph.client_config:
            require_fleet(secrets, robots)
        if "router" in graph.nodes and "{links}" in graph.nodes["router"].cmd:
            # the offboard router of a split fleet: one link endpoint per robot
            try:
                links = parse_links(values["link"], robots)
            except ConfigError as e:
                raise ConfigError(f"--link of {', '.join(robots)}: {e}") from None
            values["links"] = ",".join(f"{r}={e}" for r, e in links.items())
    except ConfigError as e:
        print(f"launch: {e}", file=sys.stderr)
        return 2
    if "sim" in graph.nodes:
        state = Path(values["state"])
        for folder in [state] if len(robots) == 1 else [state / r for r in robots]:
            for sub in forget_robot_state(folder):
                print(
                    f"launch: the simulator starts afresh: the {sub}'s state of the last run"
                    f" ({folder}) is dropped"
                )
    if args.only:
        keep = {*args.only, "router"}
        for name in [n for n in graph.nodes if n not in keep]:
            del graph.nodes[name]
    # the launcher's own session (readiness: health tokens, stats) is people's, `operator`
    client = None
    if graph.client_config:
        client = graph.client_config.replace("{name}", "operator").format(**values)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.console_port:
        extra.setdefault("console", []).extend(["--set", f"port={args.console_port}"])
    if args.record_all:
        for name, more in record_all_args(graph).items():
            extra.setdefault(name, []).extend(more)
    stack = Stack(graph, values, client_config=client, extra=extra)
    stack.sup.say(
        "launch",
        f"profile {args.profile}: {', '.join(graph.nodes)}"
        + (f" (robots {', '.join(robots)})" if len(robots) > 1 else "")
        + "; Ctrl-C stops all",
    )
    stack.start()
    try:
        stop.wait()
    finally:
        stack.close()
    return 0


def node_settings(settings: list[str], graph: Graph) -> dict[str, list[str]]:
    """`sim.depth_rate_hz=10` -> {"sim": ["--set", "depth_rate_hz=10"]} (every instance)."""
    out: dict[str, list[str]] = {}
    for s in settings:
        node, dot, setting = s.partition(".")
        if not dot or "=" not in setting:
            raise ConfigError(f"--set {s!r}: NODE.KEY=VALUE, e.g. sim.depth_rate_hz=10")
        if node not in graph.nodes:
            raise ConfigError(f"--set {s!r}: no node {node} in profile {graph.name}")
        out.setdefault(node, []).extend(["--set", setting])
    return out


def forget_robot_state(state: Path) -> list[str]:
    """A fresh simulator puts the robot back at its world's start: the localiser's saved pose
    and the navigator's goal of the last run would be wrong, so they go (map patches stay).
    Returns the services whose state was dropped."""
    dropped = []
    for sub in ("localiser", "navigator"):
        folder = state / sub
        if folder.is_dir() and any(folder.iterdir()):
            shutil.rmtree(folder)
            dropped.append(sub)
    return dropped


if __name__ == "__main__":
    sys.exit(main())
