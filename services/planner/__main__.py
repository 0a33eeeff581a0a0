"""`python -m services.planner <command>`: `plan` plans one path on a map file.

The dispatcher is plain argparse subcommands; each command module registers its own parser
with an `add_<name>_command(subparsers)` function and sets `func`.
"""

from __future__ import annotations

import argparse
import sys

from . import cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m services.planner", description="kinbot path planner"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cli.add_plan_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
