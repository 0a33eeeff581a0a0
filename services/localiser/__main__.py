"""`python -m services.localiser serve`: the localiser on the bus (odom + scan + map -> pose).

The offline and simulator evaluations moved to `python -m evaluation.localiser evaluate|simeval`.
"""

from __future__ import annotations

import argparse
import sys

from common import service
from services.localiser.main import LocaliserServiceConfig, run

MOVED = {"evaluate", "simeval"}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] and argv[0] in MOVED:
        print(
            f"the {argv[0]} command moved: python -m evaluation.localiser {argv[0]} ...",
            file=sys.stderr,
        )
        return 2
    parser = argparse.ArgumentParser(prog="python -m services.localiser")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("serve", help="run the localiser on the bus (odom + scan + map -> pose)")
    service.add_service_args(p)
    args = parser.parse_args(argv)
    return service.run_service("localiser", LocaliserServiceConfig, run, args)


if __name__ == "__main__":
    sys.exit(main())
