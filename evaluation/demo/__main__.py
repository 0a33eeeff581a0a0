"""`make demo`: one complete mission in the simulator, headless.

    python -m evaluation.demo [--goal X,Y] [--world worlds/mission.yaml] [--out runs/demo]
                              [--map DIR]

Builds the map from a raw scan of the default world (once; reused while the world is
unchanged), runs global localisation, a plan across the site, a person crossing the path and a
box placed on it, then prints a summary, writes the MCAP recording and a PNG report, and exits
0 only if the robot reached the goal without a collision (a person walking into a robot that
was not moving into them is counted apart, as "walked into"). `--map DIR` runs it on a map folder
made elsewhere instead (`make explore`'s runs/explore/map, the mapper's 3-D scan of a drive).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from common.paths import ROOT
from evaluation.demo.mission import MissionError, MissionSpec, run_mission


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m evaluation.demo",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--goal", default="10.5,3.6", help="X,Y in the world frame (m), put into the map's"
    )
    ap.add_argument("--world", default="worlds/mission.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "demo")
    ap.add_argument("--timeout", type=float, default=300.0, help="s")
    ap.add_argument("--camera-width", type=int, default=320, choices=[320, 640])
    ap.add_argument(
        "--map",
        type=Path,
        help="a map folder made elsewhere (e.g. runs/explore/map), used as it is",
    )
    args = ap.parse_args(argv)
    gx, gy = (float(v) for v in args.goal.split(","))
    spec = MissionSpec(
        world=args.world,
        goal=(gx, gy),
        out_dir=args.out,
        timeout_s=args.timeout,
        camera_width=args.camera_width,
        **({"map_dir": args.map.resolve(), "prebuilt_map": True} if args.map else {}),
    )
    # SIGTERM unwinds like Ctrl-C, so every node is stopped and the recording finalised
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        res = run_mission(spec)
    except MissionError as e:
        print(f"\nmission: not started: {e}", file=sys.stderr)
        return 1
    s = res.score
    print()
    print(f"mission: {s.outcome}{' (' + s.reason + ')' if s.reason else ''}")
    print(f"  time to goal        {s.time_s:8.1f} s")
    print(f"  planned / driven    {s.path_length_m:8.2f} m / {s.distance_m:.2f} m")
    print(f"  final goal error    {s.final_error_m * 100:8.1f} cm")
    print(f"  stops               {s.stops:8d}")
    print(f"  re-plans            {s.replans:8d}   (map version {s.map_versions})")
    print(
        f"  localisation RMS    {s.loc_rms_m * 100:8.1f} cm / {s.loc_rms_deg:.2f} deg ({s.loc_samples} poses)"
    )
    print(f"  collisions          {s.collisions:8d}")
    if s.walked_into:
        print(
            f"  walked into         {s.walked_into:8d}   (by a person; the robot was not moving into them)"
        )
    print(f"  every node ready    {res.ready_s:8.1f} s after the start")
    print(f"  recording           {res.recording}")
    print(f"  report              {res.report}")
    print(f"  log                 {res.log}")
    return 0 if s.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
