"""The mapper's offline commands.

python -m services.mapper slam --log LOG --out DIR [--max-range-m 8] [--robot r1] [--resolution-m 0.05]
python -m services.mapper tsdf --recording REC.mcap --out DIR [--poses truth|slam|pose] [--robot r1]
                               [--voxel-m 0.03] [--every-m 0.1] [--every-deg 5] [--force]

`slam` maps a CARMEN log (raw ODOM + FLASER lines) or an MCAP recording (scan + odom) with the
2-D SLAM and writes the map folder, trajectory.csv and map.png (`offline.py`). `tsdf` integrates
a recording's depth frames into a TSDF volume at the chosen poses and turns the extracted cloud
into a map folder with the map store's pipeline (`tsdf_run.py`). Exit 2 on a log or recording
that cannot be read, or an output folder that exists without --force.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from common.gridmap import GridMap
from common.scanlog import LogFormatError


def add_log_args(p: argparse.ArgumentParser) -> None:
    """The flags of a SLAM run over a log (shared with `python -m evaluation.slam`)."""
    p.add_argument("--log", required=True, help="CARMEN .log / .log.gz, or .mcap")
    p.add_argument("--max-range-m", type=float, default=8.0, help="returns beyond: dropped")
    p.add_argument("--robot", default="r1", help="robot name in an MCAP recording's keys")
    p.add_argument("--resolution-m", type=float, default=0.05, help="map cell size")


def slam_of_args(args: argparse.Namespace) -> tuple[Any, GridMap, Any]:
    """(SlamRun, grid, LogRead) of the log named by `add_log_args`' flags; the read's warnings
    and counts go to stderr. Raises LogFormatError on a log it cannot read."""
    from services.mapper.offline import build_map, read_log, run_slam

    log = read_log(args.log, args.max_range_m, args.robot)
    for w in log.warnings:
        print(f"slam: warning: {w}", file=sys.stderr)
    bad = log.summary.get("bad_lines", 0)
    print(f"slam: {len(log.events)} scans read, {bad} malformed lines skipped", file=sys.stderr)
    run = run_slam(log.events, max_range_m=args.max_range_m)
    return run, build_map(run, args.resolution_m), log


def _slam(args: argparse.Namespace) -> int:
    from services.mapper.offline import write_outputs

    try:
        run, grid, log = slam_of_args(args)
    except LogFormatError as err:
        print(f"slam: {err}", file=sys.stderr)
        return 2
    print(json.dumps(write_outputs(args.out, run, grid, args.log, log), indent=2))
    return 0


def _tsdf(args: argparse.Namespace) -> int:
    from common.recording import RecordingError
    from services.mapper.tsdf import TsdfConfig
    from services.mapper.tsdf_run import build_map_folder, integrate_recording

    if args.out.exists() and not args.force:
        print(f"tsdf: {args.out}: already exists (use --force to replace it)", file=sys.stderr)
        return 2
    try:
        cfg = TsdfConfig(
            voxel_m=args.voxel_m,
            keyframe_dist_m=args.every_m,
            keyframe_rot_rad=math.radians(args.every_deg),
        )
        run = integrate_recording(args.recording, args.poses, args.robot, cfg)
    except (LogFormatError, RecordingError, ValueError, OSError) as err:
        print(f"tsdf: {err}", file=sys.stderr)
        return 2
    for w in run.warnings:
        print(f"tsdf: warning: {w}", file=sys.stderr)
    summary = run.summary()
    print(f"tsdf: {json.dumps(summary)}", file=sys.stderr)
    code = build_map_folder(run, args.out, args.recording, args.force, occupancy=args.occupancy)
    if code == 0:
        print(json.dumps(summary, indent=2))
    return code


def add_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """The offline commands' parsers (`slam`, `tsdf`) on `python -m services.mapper`."""
    s = sub.add_parser("slam", help="2-D SLAM over a CARMEN log or an MCAP recording")
    add_log_args(s)
    s.add_argument("--out", required=True, help="folder for the map, trajectory and PNG")
    s.set_defaults(func=_slam)
    t = sub.add_parser("tsdf", help="3-D scan of a recording's depth frames -> map folder")
    t.add_argument("--recording", type=Path, required=True, help="MCAP recording (.mcap)")
    t.add_argument("--out", type=Path, required=True, help="map folder to create")
    t.add_argument("--poses", choices=("truth", "slam", "pose"), default="truth")
    t.add_argument("--robot", default="r1", help="robot name in the recording's keys")
    t.add_argument("--voxel-m", type=float, default=0.03, help="TSDF voxel size (m)")
    t.add_argument("--every-m", type=float, default=0.1, help="a keyframe every this far (m)")
    t.add_argument("--every-deg", type=float, default=5.0, help="... or this much turn (deg)")
    t.add_argument(
        "--occupancy",
        type=Path,
        default=None,
        help="map.yaml (or its folder) in the poses' frame ray-cast from the same depth, e.g. "
        "the mapper's map of the run: carves what walked through and fuses with the volume's map",
    )
    t.add_argument("--force", action="store_true", help="replace an existing map folder")
    t.set_defaults(func=_tsdf)
