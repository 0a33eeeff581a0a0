"""python -m services.mapper slam --log LOG --out DIR [--max-range-m 8] [--robot r1]"""

from __future__ import annotations

import argparse
import json
import sys

from evaluation.localiser.logs import LogFormatError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.mapper")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("slam", help="SLAM over a CARMEN log or an MCAP recording")
    s.add_argument("--log", required=True, help="CARMEN .log / .log.gz, or .mcap")
    s.add_argument("--out", required=True, help="output folder (map folder + trajectory + PNG)")
    s.add_argument("--max-range-m", type=float, default=8.0, help="returns beyond are dropped")
    s.add_argument("--robot", default="r1", help="robot name in an MCAP recording's keys")
    s.add_argument("--resolution-m", type=float, default=0.05, help="map cell size")
    args = ap.parse_args(argv)
    from services.mapper.offline import build_map, read_log, run_slam, write_outputs

    try:
        log = read_log(args.log, args.max_range_m, args.robot)
    except LogFormatError as e:
        print(f"mapper: {e}", file=sys.stderr)
        return 2
    for w in log.warnings:
        print(f"mapper: warning: {w}", file=sys.stderr)
    bad = log.summary.get("bad_lines", 0)
    print(f"mapper: {len(log.events)} scans read, {bad} malformed lines skipped", file=sys.stderr)
    try:
        run = run_slam(log.events, max_range_m=args.max_range_m)
    except LogFormatError as e:
        print(f"mapper: {e}", file=sys.stderr)
        return 2
    grid = build_map(run, args.resolution_m)
    summary = write_outputs(args.out, run, grid, args.log, log)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
