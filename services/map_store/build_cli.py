"""The `build` command: raw scan file -> map folder."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

if TYPE_CHECKING:  # Open3D is imported only when a build runs, not by other commands
    from common.gridmap import GridMap

    from .pipeline import BuildConfig, BuildResult


def add_build(sub: Any) -> None:
    p = sub.add_parser("build", help="build a navigable map from a raw 3D scan (PLY / PCD)")
    p.add_argument("scan", type=Path, help="raw scan: .ply or .pcd (ascii, binary, compressed)")
    p.add_argument("--out", type=Path, required=True, help="map folder to create, e.g. maps/lab")
    p.add_argument(
        "--up",
        type=parse_up,
        default=None,
        help="up direction in the scan frame, X,Y,Z; write --up=-0.1,0,1 when it starts with a minus (default: the scan's stored "
        "gravity, else inferred)",
    )
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        help="YAML mapping of BuildConfig fields overriding the defaults (the thesis' values)",
    )
    p.add_argument(
        "--occupancy",
        type=Path,
        default=None,
        help="map.yaml (or its folder) of an occupancy grid in the scan's frame ray-cast from "
        "the same sensor, e.g. the mapper's map of the run: it clears obstacles it saw through "
        "and adds its hits and free floor",
    )
    p.add_argument("--force", action="store_true", help="replace an existing map folder")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_build)


def parse_up(text: str) -> np.ndarray:
    try:
        v = np.array([float(s) for s in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"--up must be X,Y,Z numbers, got '{text}'") from None
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) < 1e-9:
        raise argparse.ArgumentTypeError(f"--up must be 3 finite numbers, not all 0: '{text}'")
    return v / np.linalg.norm(v)


def load_params(path: Path | None) -> BuildConfig:
    from .pipeline import BuildConfig

    if path is None:
        return BuildConfig()
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ValueError(f"{path}: cannot read parameters: {e}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: expected a mapping of parameter names to values")
    return BuildConfig.from_dict(d, str(path))


def load_occupancy(path: Path | None) -> GridMap | None:
    """The --occupancy grid: a map folder or a map_server YAML."""
    if path is None:
        return None
    from .mapfolder import MapFolderError, load_map_folder

    try:
        return load_map_folder(path).grid
    except MapFolderError as e:
        raise ValueError(f"--occupancy: {e}") from None


def run_build(args: argparse.Namespace) -> int:
    from .cloud_io import CloudReadError, read_cloud
    from .floor import FloorNotFound
    from .mapfolder import write_map_folder
    from .pipeline import BuildError, build_map

    signal.signal(signal.SIGTERM, _interrupt)  # unwinds, so the temporary folder is removed
    try:
        if args.out.exists() and not args.force:
            raise FileExistsError(f"{args.out}: already exists (use --force to replace it)")
        cfg = load_params(args.params)
        rays = load_occupancy(args.occupancy)
        t0 = time.perf_counter()
        cloud = read_cloud(args.scan)
        read_s = time.perf_counter() - t0
        if args.up is not None:
            up, src = args.up, "given (--up)"
        elif cloud.gravity is not None:
            up, src = -cloud.gravity, f"gravity ({cloud.gravity_source})"
        else:
            up, src = None, "inferred"
        viewpoint = cloud.viewpoint if cloud.organised else None
        # an organised frame is in the camera's frame, image y down (PCL / OpenNI)
        camera_up = np.array([0.0, -1.0, 0.0]) if cloud.organised else None
        result = build_map(
            cloud.points,
            cfg,
            up=up,
            up_source=src,
            viewpoint=viewpoint,
            camera_up=camera_up,
            rays=rays,
            progress=not args.quiet,
        )
        extra = {
            "read": {
                "points_in_file": cloud.n_raw,
                "nonfinite_dropped": cloud.n_nonfinite,
                "organised": list(cloud.organised) if cloud.organised else None,
            }
        }
        write_map_folder(
            result,
            args.out,
            source=args.scan,
            force=args.force,
            extra_meta=extra,
            extra_timings={"read_s": read_s},
        )
    except (CloudReadError, FloorNotFound, BuildError, ValueError, FileExistsError, OSError) as e:
        print(f"map_store build: error: {e}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"map_store build: error: {args.scan}: not enough memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"map_store build: interrupted; {args.out} not written", file=sys.stderr)
        return 130
    print(step_table(result, read_s, cloud.n_raw, len(cloud.points)))
    print(
        f"wrote {args.out}/ (map.yaml, map.pgm, floor.ply, obstacles.ply, meta.json, "
        f"timings.json, preview.png); up: {src}"
    )
    return 0


def _interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def step_table(
    result: BuildResult, read_s: float = math.nan, n_raw: int = 0, n_finite: int = 0
) -> str:
    """Steps with points in and out and seconds, as the thesis reports them."""
    rows = [("read", n_raw, n_finite, read_s, "NaN / inf dropped" if n_finite < n_raw else "")]
    rows += [(s.name, s.n_in, s.n_out, s.seconds, s.note) for s in result.steps]
    lines = [f"{'step':<10} {'in':>10} {'out':>10} {'s':>7}  note"]
    for name, n_in, n_out, sec, note in rows:
        lines.append(f"{name:<10} {n_in:>10} {n_out:>10} {sec:>7.2f}  {note}")
    total = sum(r[3] for r in rows if math.isfinite(r[3]))
    lines.append(f"{'total':<10} {'':>10} {'':>10} {total:>7.2f}")
    return "\n".join(lines)
