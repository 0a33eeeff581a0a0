"""`python -m services.mapper <command>`: `serve` runs the mapper service on the bus (`main.py`);
the offline commands (`cli.py`, when present) register their own parsers beside it.

The dispatcher is plain argparse subcommands; each command module registers its own parser
with an `add_<name>_command(subparsers)` function and sets `func`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

from common import service

from .main import MapperConfig, run


def offline_commands() -> ModuleType | None:
    """`cli.py`, the offline commands (slam on a log, tsdf), when this tree has it; it
    provides `add_commands(subparsers)`."""
    try:
        return importlib.import_module(f"{__package__}.cli")
    except ModuleNotFoundError as e:
        if e.name != f"{__package__}.cli":
            raise  # cli.py is there but something it imports is not
        return None


def cmd_serve(args: argparse.Namespace) -> int:
    return service.run_service("mapper", MapperConfig, run, args)


def add_serve_command(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("serve", help="run the mapper on the bus (scan + odom -> pose + map)")
    service.add_service_args(p)
    p.set_defaults(func=cmd_serve)


def main(argv: list[str] | None = None) -> int:
    cli = offline_commands()
    adders = [cli.add_commands] if cli is not None else []
    return service.run_commands(
        "python -m services.mapper", "kinbot mapper", [*adders, add_serve_command], argv
    )


if __name__ == "__main__":
    sys.exit(main())
