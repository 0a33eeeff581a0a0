"""`python -m evaluation.localiser <command>`: the localiser measured offline and in the simulator.

Commands: `evaluate` (offline replay of a log against ground truth, see `evaluate.py`) and
`simeval` (the full simulator with every service, see `simeval.py`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from common import config
from common.carmen import read_carmen_log
from common.codec import decode
from common.gridmap import MapFormatError, load_map_server
from common.scanlog import LogFormatError, ScanEvent, read_mcap
from evaluation.localiser.evaluate import evaluate, evaluate_seeds, format_seeds, format_text
from services.localiser.main import LocaliserServiceConfig

CARMEN_MAX_RANGE_M = 8.0  # the classic datasets' lasers, cut where their maps stay reliable


def _events(
    args: argparse.Namespace, max_range_m: float
) -> tuple[Iterator[ScanEvent] | list[ScanEvent], dict[str, object]]:
    """The log's scan events and, for CARMEN, how they were paired (said on stderr too)."""
    path = Path(args.log)
    if path.suffix == ".mcap":
        if args.seeds > 1:
            return list(read_mcap(path, decode, args.robot)), {"odometry": "mcap"}
        return read_mcap(path, decode, args.robot), {"odometry": "mcap"}
    r = read_carmen_log(
        path, max_range_m=max_range_m, fov=math.radians(args.fov_deg), odometry=args.odometry
    )
    for w in r.warnings:
        print(f"warning: {w}", file=sys.stderr)
    rep = r.report()
    print(
        f"{path.name}: motion from {'ODOM lines' if r.odometry == 'raw' else 'FLASER odom fields'}; "
        f"{rep['scans_used']} of {rep['scans_in']} scans paired, {rep['scans_dropped']} dropped; "
        f"{rep['odom_lines']} ODOM lines, {rep['odom_reordered']} reordered, "
        f"{rep['odom_frames']} odometry frames",
        file=sys.stderr,
    )
    return r.events, rep


def cmd_evaluate(args: argparse.Namespace) -> int:
    grid = load_map_server(args.map)
    over = config.parse_overrides(args.set)
    if args.max_range is not None:
        over["max_range_m"] = args.max_range
    elif Path(args.log).suffix != ".mcap":
        over.setdefault("max_range_m", CARMEN_MAX_RANGE_M)
    path = Path(args.params) if args.params else None
    cfg = config.load(LocaliserServiceConfig, "localiser", path, {"filter": over}).filter
    hint = None
    if args.hint is not None:
        x, y, th = args.hint
        hint = (x, y, math.radians(th), args.hint_std_m, math.radians(args.hint_std_deg))
    if args.seeds < 1:
        raise ValueError("--seeds must be >= 1")
    events, rep = _events(args, cfg.max_range_m)
    per_scan = bool(rep.get("coarse_stamps", False))
    if args.seeds > 1:
        seeds = range(args.seed, args.seed + args.seeds)
        res = evaluate_seeds(grid, list(events), cfg, seeds, hint=hint, per_scan=per_scan)
        print(json.dumps({"log": rep, **res}) if args.json else format_seeds(res))
        return 0
    result = evaluate(
        grid, events, cfg, seed=args.seed, hint=hint, sample_every_s=args.every, per_scan=per_scan
    )
    if args.json:
        print(json.dumps({"log": rep, **result.to_json()}))
    else:
        print(format_text(result))
    return 0


def add_evaluate(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("evaluate", help="replay a log (CARMEN or MCAP) and score the filter")
    p.add_argument("--map", required=True, help="map_server YAML")
    p.add_argument("--log", required=True, help="CARMEN log, or an MCAP recording (.mcap)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--params",
        metavar="FILE",
        help="the filter as the service runs it: the localiser block's `filter` of this "
        "params file (default deploy/params.yaml)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one filter parameter, e.g. sigma_hit_m=0.05 (repeatable)",
    )
    p.add_argument(
        "--max-range",
        type=float,
        default=None,
        help=f"sensor max range, m (default: the filter's for MCAP, {CARMEN_MAX_RANGE_M:g} "
        "for a CARMEN laser)",
    )
    p.add_argument("--fov-deg", type=float, default=180.0, help="CARMEN FLASER field of view")
    p.add_argument("--robot", default="r1", help="robot name in MCAP keys kinbot/<robot>/...")
    p.add_argument(
        "--odometry",
        choices=("raw", "flaser"),
        default="raw",
        help="CARMEN motion: raw ODOM lines (default) or the FLASER odom fields "
        "(perfect odometry in corrected logs)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="run this many filter seeds from --seed on; print each and the aggregate",
    )
    p.add_argument(
        "--every",
        type=float,
        default=1.0,
        help="error sample period, s (scans when the stamps are coarse)",
    )
    p.add_argument(
        "--hint",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA_DEG"),
        help="start from a pose hint instead of global localisation",
    )
    p.add_argument("--hint-std-m", type=float, default=0.3)
    p.add_argument("--hint-std-deg", type=float, default=10.0)
    p.set_defaults(func=cmd_evaluate)


def cmd_simeval(args: argparse.Namespace) -> int:
    from evaluation.localiser.simeval import SimEvalSpec, format_text, run_simeval

    if args.starts < 0 or args.kidnaps < 0 or args.raw_scan_points < 10_000:
        raise ValueError("--starts and --kidnaps must be >= 0, --raw-scan-points >= 10000")
    spec = SimEvalSpec(
        world=args.world,
        starts=args.starts,
        seed=args.seed,
        kidnaps=args.kidnaps,
        tracking=not args.no_tracking,
        robot=args.robot,
        site=args.site,
        raw_scan_points=args.raw_scan_points,
        sim_args=[a for kv in args.sim_set for a in ("--set", kv)],
        log=None if args.quiet else sys.stderr,
    )
    try:
        res = run_simeval(spec)
    except RuntimeError as e:  # a service did not come up, a motion never finished, ...
        print(f"simeval: error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(res.to_json()) if args.json else format_text(res))
    return 0


def add_simeval(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "simeval", help="global localisation, kidnap and tracking in the full simulator"
    )
    p.add_argument(
        "--world", default="default", help="world name in worlds/ (default, office_loop)"
    )
    p.add_argument("--starts", type=int, default=20, help="seeded random start poses")
    p.add_argument("--seed", type=int, default=0, help="start poses, simulator noise, filter seeds")
    p.add_argument("--kidnaps", type=int, default=3, help="kidnaps after successful starts")
    p.add_argument("--no-tracking", action="store_true", help="skip the tracking drive")
    p.add_argument("--robot", default="r1")
    p.add_argument("--site", default="lab")
    p.add_argument(
        "--raw-scan-points",
        type=int,
        default=3_000_000,
        help="raw scan size of the map (maps/simeval/<world>-<N/1000>k)",
    )
    p.add_argument(
        "--sim-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="simulator parameter, e.g. slip_std=0.004 (repeatable)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_simeval)


COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_evaluate,
    add_simeval,
]  # type: ignore[type-arg]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m evaluation.localiser")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (MapFormatError, LogFormatError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
