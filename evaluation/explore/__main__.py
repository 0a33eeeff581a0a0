"""`python -m evaluation.explore [--world W] [--out DIR] [--map-out DIR]` (`make explore`): the
robot maps the world by itself; exit 0 when the explorer ended with no reachable frontier
left, 1 otherwise."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from evaluation.explore.run import ExploreSpec, run_explore


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evaluation.explore", description=__doc__)
    ap.add_argument("--world", default=ExploreSpec.world)
    ap.add_argument("--out", type=Path, default=ExploreSpec.out_dir, help="runs folder")
    ap.add_argument("--map-out", type=Path, help="the map folder (default: <out>/map)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-sim-s", type=float, default=ExploreSpec.max_sim_s)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--no-scan-3d", action="store_true", help="skip the TSDF map (<map folder>-3d)")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _stop)  # the stack is torn down in run_explore's finally
    spec = ExploreSpec(
        world=args.world,
        out_dir=args.out,
        map_out=args.map_out,
        seed=args.seed,
        max_sim_s=args.max_sim_s,
        quiet=args.quiet,
        scan_3d=not args.no_scan_3d,
    )
    r = run_explore(spec)
    print(
        f"explore: {r.state} ({r.reason}); {r.explore_s:.0f} s, {r.distance_m:.1f} m driven, "
        f"{r.goals} goals, {r.collisions} collisions ({r.walked_into} walked into by a person); navigable IoU {r.iou:.3f}, {r.obstacle_cells_navigable} obstacle "
        f"cells navigable; pose error {r.ate_m:.3f} m ({r.ate_aligned_m:.3f} m aligned); "
        f"map {r.map_dir}; recording {r.recording}"
    )
    if "navigable_iou" in r.scan:
        s = r.scan
        print(
            f"explore: 3-D scan: navigable IoU {s['navigable_iou']:.3f}, "
            f"{s['obstacle_cells_navigable']} obstacle cells navigable (the volume alone "
            f"{s['volume_alone']['navigable_iou']:.3f}, "
            f"{s['volume_alone']['obstacle_cells_navigable']}), {s['keyframes']} keyframes, {s['integrate_ms_mean']} ms per keyframe; map {s['map_dir']}"
        )
    return 0 if r.state == "done" else 1


def _stop(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
