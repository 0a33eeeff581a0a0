"""`python -m services.map_store <command>`: an argparse dispatcher.

Commands:
    build SCAN --out maps/NAME [--up X,Y,Z] [--params FILE] [--force] [--quiet]
    serve --map maps/NAME [--state DIR] [bus flags]       (the bus service, `main.py`)

Each command module offers `add_<name>(subparsers)`, which registers its parser and sets `func`;
a new command is one more line in `make_parser`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import build_cli
from . import main as service_main


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m services.map_store", description="kinbot global map: build, load, serve"
    )
    sub = p.add_subparsers(dest="command", required=True)
    build_cli.add_build(sub)
    service_main.add_serve(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
