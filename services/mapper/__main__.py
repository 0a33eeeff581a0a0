"""`python -m services.mapper <command>`: `serve` runs the mapper service on the bus (`main.py`);
`slam` and `tsdf` are the offline commands (`cli.py`).

The dispatcher is plain argparse subcommands; each command module registers its own parser
with an `add_<name>_command(subparsers)` function and sets `func`.
"""

from __future__ import annotations

import argparse
import sys

from common import service

from . import cli
from .main import MapperConfig, run


def cmd_serve(args: argparse.Namespace) -> int:
    return service.run_service("mapper", MapperConfig, run, args)


def add_serve_command(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("serve", help="run the mapper on the bus (scan + odom -> pose + map)")
    service.add_service_args(p)
    p.set_defaults(func=cmd_serve)


def main(argv: list[str] | None = None) -> int:
    return service.run_commands(
        "python -m services.mapper", "kinbot mapper", [cli.add_commands, add_serve_command], argv
    )


if __name__ == "__main__":
    sys.exit(main())
