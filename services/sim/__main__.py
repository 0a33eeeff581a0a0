"""Simulator command line: `python -m services.sim <command> ...`.

    raw-scan WORLD --points N --out FILE.ply [--seed S] raw 3D scan (map pipeline input)
    render WORLD --pose X Y THETA_DEG [--t T] --out F.png   one virtual Kinect frame as PNG
    run [--world W] [bus flags]                          the simulator service (the default)

Each command is a `add_<name>(subparsers)` function registering its parser and handler, so a
new command is one more function in `COMMANDS`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

from services.sim.world import WorldError, load_world


def _cmd_raw_scan(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from services.sim.raw_scan import RawScanConfig, generate_raw_scan, write_raw_scan

    world = load_world(args.world)
    cfg = RawScanConfig(n_points=args.points, seed=args.seed, width=args.width)
    t0 = time.perf_counter()
    # disable=None: no bar when stderr is not a terminal (a log file, the launcher)
    with tqdm(
        desc=f"scanning {world.name}", unit="view", disable=True if args.quiet else None
    ) as bar:

        def progress(i: int, total: int) -> None:
            bar.total = max(total, i)
            bar.update(i - bar.n)

        scan = generate_raw_scan(world, cfg, progress)
    write_raw_scan(scan, args.out)
    g = scan.gravity
    print(
        f"{args.out}: {len(scan.points)} points from {scan.stats['views']} views "
        f"({scan.stats['stops']} stops), gravity [{g[0]:.4f} {g[1]:.4f} {g[2]:.4f}], "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return 0


def add_raw_scan(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("raw-scan", help="generate a raw 3D scan (PLY) of a world")
    p.add_argument("world", help="world file, or a name in worlds/ (e.g. default)")
    p.add_argument("--points", type=int, default=3_000_000, help="exact point count")
    p.add_argument("--out", type=Path, required=True, help="output .ply (sidecar .ply.json)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--width", type=int, default=320, choices=(160, 320, 640), help="render width of each view"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_raw_scan)


def _cmd_render(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from services.sim.kinect import Intrinsics, Mount, VirtualKinect

    world = load_world(args.world)
    x, y, th = (
        args.pose
        if args.pose is not None
        else (
            (world.start_pose[0], world.start_pose[1], math.degrees(world.start_pose[2]))
            if world.start_pose
            else (0.0, 0.0, 0.0)
        )
    )
    kinect = VirtualKinect(
        world,
        Intrinsics.kinect(args.width),
        Mount(args.height, args.forward, math.radians(args.pitch_deg)),
        seed=args.seed,
    )
    frame = kinect.render(x, y, math.radians(th), t=args.t)
    d = frame["depth_mm"]
    img = cv2.applyColorMap(
        np.clip(d.astype(np.float32) * (255.0 / 1000.0 / frame["max_range_m"]), 0, 255).astype(
            np.uint8
        ),
        cv2.COLORMAP_TURBO,
    )
    img[d == 0] = 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), img):
        print(f"error: cannot write {args.out}", file=sys.stderr)
        return 1
    valid = d[d > 0]
    print(
        f"{args.out}: {d.shape[1]}x{d.shape[0]} at ({x:.2f}, {y:.2f}, {th:.1f} deg) t={args.t}"
        f" s, {100 * valid.size / d.size:.0f} % returns"
        + (f", {valid.min()}..{valid.max()} mm" if valid.size else "")
    )
    return 0


def add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render one virtual Kinect frame to a PNG")
    p.add_argument("world")
    p.add_argument(
        "--pose",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA_DEG"),
        help="robot pose (default: the world's start_pose)",
    )
    p.add_argument("--t", type=float, default=0.0, help="simulation time (s) for the actors")
    p.add_argument("--width", type=int, default=640, choices=(160, 320, 640))
    p.add_argument("--height", type=float, default=0.25, help="camera height (m)")
    p.add_argument("--forward", type=float, default=0.0, help="camera ahead of centre (m)")
    p.add_argument("--pitch-deg", type=float, default=0.0, help="downward pitch (deg)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=_cmd_render)


def add_run(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from services.sim.main import add_run as add

    add(sub)


COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [add_raw_scan, add_render, add_run]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.sim",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    argv = sys.argv[1:] if argv is None else argv
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
        argv = ["run", *argv]  # `python -m services.sim [bus flags]` runs the simulator
    args = parser.parse_args(argv)
    try:
        rc: int = args.func(args)
        return rc
    except (WorldError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
