"""`python -m services.planner plan`: plan one path on a map file and print or draw it."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from common.gridmap import GridMap, MapFormatError, load_map_server

from . import errors
from .planner import PlanOptions, PlanResult, plan

EXIT_OK = 0
EXIT_BAD_INPUT = 2
# one exit code per plan failure, so scripts can tell them apart
EXIT_CODES = {
    errors.START_OCCUPIED: 3,
    errors.GOAL_OCCUPIED: 4,
    errors.OUT_OF_MAP: 5,
    errors.NO_PATH: 6,
    errors.SMOOTHING_VIOLATION: 7,
}


def point(text: str) -> tuple[float, float]:
    """argparse type for 'X,Y' in metres."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, got {text!r}")
    return x, y


def positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def weights(text: str) -> tuple[float, float]:
    """argparse type for 'A,B', both in [0, 1]."""
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A,B, got {text!r}") from None
    if not (0 <= a <= 1 and 0 <= b <= 1):
        raise argparse.ArgumentTypeError(f"A and B must be within 0..1, got {text!r}")
    return a, b


def add_plan_command(sub: Any) -> None:
    """Register the `plan` subcommand on an argparse subparsers object."""
    defaults = PlanOptions()
    p = sub.add_parser(
        "plan",
        help="plan a path on a map file",
        description="Plan a path on a map_server map. Negative coordinates: --from=-1.5,2",
    )
    p.add_argument(
        "--map", required=True, type=Path, help="map_server YAML, or a folder holding map.yaml"
    )
    p.add_argument(
        "--from",
        dest="start",
        required=True,
        type=point,
        metavar="X,Y",
        help="start in metres, map frame",
    )
    p.add_argument(
        "--to",
        dest="goal",
        required=True,
        type=point,
        metavar="X,Y",
        help="goal in metres, map frame",
    )
    p.add_argument("--png", type=Path, help="draw map, raw A* path and smoothed path here")
    p.add_argument(
        "--resolution",
        type=positive,
        metavar="M",
        help="resample the map to this cell size (m) before planning",
    )
    p.add_argument(
        "--radius",
        type=positive,
        default=defaults.robot_radius_m,
        metavar="M",
        help=f"robot radius (m), default {defaults.robot_radius_m}",
    )
    p.add_argument(
        "--turn-radius",
        type=float,
        default=defaults.turn_radius_m,
        metavar="M",
        help="keep this much room where the path turns in place (the footprint's farthest "
        f"corner, 0.361 m for kinbot), default {defaults.turn_radius_m}",
    )
    p.add_argument(
        "--clearance-weight",
        type=positive,
        default=defaults.clearance_weight,
        metavar="W",
        help=f"cost of running near walls, 0 = shortest path, default {defaults.clearance_weight}",
    )
    p.add_argument("--heuristic", choices=("octile", "euclidean"), default=defaults.heuristic)
    p.add_argument(
        "--smoother",
        choices=("los", "gradient", "none"),
        default=defaults.smoother,
        help="line of sight (straight segments, default), gradient descent, none",
    )
    p.add_argument(
        "--gradient-weights",
        type=weights,
        metavar="A,B",
        default=(defaults.gradient_data_weight, defaults.gradient_smooth_weight),
        help="gradient smoother: pull to the original points (A) and to the "
        f"neighbours (B), default {defaults.gradient_data_weight},"
        f"{defaults.gradient_smooth_weight}",
    )
    p.add_argument(
        "--snap-tolerance",
        type=positive,
        default=defaults.snap_tolerance_m,
        metavar="M",
        help="move a blocked start/goal to a navigable cell this close",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_plan)


def load_map(path: Path) -> GridMap:
    """A map_server YAML, or a folder with map.yaml in it."""
    if path.is_dir():
        path = path / "map.yaml"
    return load_map_server(path)


def run_plan(args: argparse.Namespace) -> int:
    try:
        grid = load_map(args.map)
        if args.resolution:
            if args.resolution < grid.resolution_m:
                raise MapFormatError(
                    f"--resolution {args.resolution} m is finer than the map's "
                    f"{grid.resolution_m} m cells: only coarser resampling is meaningful"
                )
            grid = grid.resampled(args.resolution)
        opts = PlanOptions(
            robot_radius_m=args.radius,
            turn_radius_m=args.turn_radius,
            clearance_weight=args.clearance_weight,
            heuristic=args.heuristic,
            smoother=args.smoother,
            snap_tolerance_m=args.snap_tolerance,
            gradient_data_weight=args.gradient_weights[0],
            gradient_smooth_weight=args.gradient_weights[1],
        )
    except (MapFormatError, ValueError) as e:
        return _fail(args, "BAD_INPUT", str(e), EXIT_BAD_INPUT)
    try:
        result = plan(grid, args.start, args.goal, opts)
    except errors.SmoothingViolation as e:
        if args.png:
            _draw(grid, opts, args.png, e.raw, rejected=e)
        return _fail(args, e.code, e.message, EXIT_CODES[e.code])
    except errors.PlanError as e:
        if args.png:
            _draw(grid, opts, args.png, None)
        return _fail(args, e.code, e.message, EXIT_CODES[e.code])
    if args.png:
        _draw(grid, opts, args.png, result)
    if args.json:
        out: dict[str, Any] = dict(result.to_dict())  # and more fields than a Path
        out.update(
            expansions=result.expansions,
            start_snapped=result.start_snapped,
            goal_snapped=result.goal_snapped,
        )
        print(json.dumps(out))
    else:
        _print_text(result)
    return EXIT_OK


def _print_text(r: PlanResult) -> None:
    print(
        f"OK: {r.length_m:.2f} m in {len(r.waypoints) - 1} segments "
        f"(search path {r.raw_length_m:.2f} m, {len(r.raw_cells)} cells), "
        f"{r.time_ms:.1f} ms, {r.expansions} cells expanded"
    )
    if r.start_snapped:
        print(
            f"note: start moved to the nearest navigable cell ({r.start_xy[0]:.2f}, "
            f"{r.start_xy[1]:.2f})"
        )
    if r.goal_snapped:
        print(
            f"note: goal moved to the nearest navigable cell ({r.goal_xy[0]:.2f}, "
            f"{r.goal_xy[1]:.2f})"
        )
    for x, y in r.waypoints:
        print(f"{x:.3f},{y:.3f}")


def _fail(args: argparse.Namespace, status: str, message: str, code: int) -> int:
    if args.json:
        print(
            json.dumps(
                {
                    "status": status,
                    "message": message,
                    "length_m": 0.0,
                    "time_ms": 0.0,
                    "waypoints": [],
                }
            )
        )
    else:
        print(f"{status}: {message}", file=sys.stderr)
    return code


def _draw(
    grid: GridMap,
    opts: PlanOptions,
    png: Path,
    result: PlanResult | None,
    rejected: errors.SmoothingViolation | None = None,
) -> None:
    from .render import draw_plan

    nav = grid.navigable(opts.robot_radius_m)
    draw_plan(
        grid,
        png,
        nav=nav,
        raw_xy=result.raw_waypoints if result else (),
        smooth_xy=result.waypoints if result and rejected is None else (),
        rejected_xy=rejected.rejected_xy if rejected else (),
        bad_cells=rejected.bad_cells if rejected else (),
    )
