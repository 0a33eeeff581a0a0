"""python -m evaluation.slam --log LOG [--out DIR] [--max-range-m 8] [--json]

Runs the mapper's SLAM on a log with reference poses (a CARMEN log: FLASER poses; an MCAP
recording of the simulator: kinbot/sim/<robot>/truth) and reports ATE and RPE over 1 m / 10 m
of the SLAM trajectory and of the raw odometry, with the run's timings. With --out the map
folder, trajectory and PNG are written as `python -m services.mapper slam` writes them."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from evaluation.localiser.logs import LogFormatError
from evaluation.slam.metrics import trajectory_errors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evaluation.slam")
    ap.add_argument("--log", required=True)
    ap.add_argument("--out", help="also write the map folder, trajectory and PNG here")
    ap.add_argument("--max-range-m", type=float, default=8.0)
    ap.add_argument("--robot", default="r1")
    ap.add_argument(
        "--ref-map", help="map_server YAML of the building from the reference poses: overlay"
    )
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    from services.mapper.offline import build_map, read_log, run_slam, run_summary, write_outputs

    try:
        log = read_log(args.log, args.max_range_m, args.robot)
        run = run_slam(log.events, max_range_m=args.max_range_m)
    except LogFormatError as e:
        print(f"evaluation.slam: {e}", file=sys.stderr)
        return 2
    if run.truth is None:
        print(f"evaluation.slam: {args.log} has no reference poses", file=sys.stderr)
        return 2
    summary = run_summary(run, log)
    grid = build_map(run)
    if args.out:
        summary = write_outputs(args.out, run, grid, args.log, log)
    report: dict[str, Any] = {
        "slam": trajectory_errors(run.trajectory[:, 1:], run.truth),
        "odometry": trajectory_errors(run.odometry, run.truth),
        "run": summary,
    }
    if args.ref_map:
        report["overlay"] = _overlay(run, grid, args.ref_map, args.out)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    for name in ("slam", "odometry"):
        err: dict[str, Any] = report[name]
        r1, r10 = err["rpe_1m"], err["rpe_10m"]
        print(
            f"{name:<9} ATE {err['ate_rms_m']:.3f} m   RPE 1 m {r1['trans_mean_m']:.3f} m "
            f"{r1['rot_mean_deg']:.2f} deg   RPE 10 m {r10['trans_mean_m']:.3f} m "
            f"{r10['rot_mean_deg']:.2f} deg"
        )
    print(
        f"run       {summary['scans']} scans in {summary['runtime_s']} s, update "
        f"{summary['update_ms_mean']} ms/scan (p95 {summary['update_ms_p95']}), "
        f"{summary['optimisations']} optimisations {summary['optimise_ms_mean']} ms mean "
        f"(max {summary['optimise_ms_max']}), loop edges {summary['loop_edges_kept']}/"
        f"{summary['loop_edges']} kept"
    )
    if args.ref_map:
        o = report["overlay"]
        print(
            f"overlay   {o['within_0.1m']:.1%} of the map's walls within 0.1 m of the reference "
            f"map's, {o['within_0.2m']:.1%} within 0.2 m (median {o['median_m']:.3f} m)"
        )
    return 0


def _overlay(run: Any, grid: Any, ref_yaml: str, out: str | None) -> dict[str, float]:
    import cv2

    from common.gridmap import load_map_server
    from evaluation.slam.metrics import align_se2
    from evaluation.slam.overlay import overlay_distances, overlay_image

    ref = load_map_server(ref_yaml)
    rot, t = align_se2(run.trajectory[:, 1:], run.truth)
    d = overlay_distances(grid, rot, t, ref)
    if out:
        cv2.imwrite(f"{out}/overlay.png", overlay_image(grid, rot, t, ref))
    return {
        "walls": float(d.size),
        "median_m": float(np.median(d)),
        "within_0.1m": float(np.mean(d <= 0.1)),
        "within_0.2m": float(np.mean(d <= 0.2)),
    }


if __name__ == "__main__":
    sys.exit(main())
