"""`python -m services.planner <command>`: `plan` plans one path on a map file, `serve` runs
the planner service on the bus (`main.py`).

The dispatcher is plain argparse subcommands; each command module registers its own parser
with an `add_<name>_command(subparsers)` function and sets `func`.
"""

from __future__ import annotations

import argparse
import sys

from common import service

from . import cli
from .main import PlannerConfig, run
from .planner import warm_up


def cmd_serve(args: argparse.Namespace) -> int:
    return service.run_service("planner", PlannerConfig, run, args, preload=warm_up)


def add_serve_command(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("serve", help="run the planner on the bus (goal + pose + map -> path)")
    service.add_service_args(p)
    p.set_defaults(func=cmd_serve)


def main(argv: list[str] | None = None) -> int:
    return service.run_commands(
        "python -m services.planner",
        "kinbot path planner",
        [cli.add_plan_command, add_serve_command],
        argv,
    )


if __name__ == "__main__":
    sys.exit(main())
