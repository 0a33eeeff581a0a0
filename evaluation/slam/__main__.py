"""SLAM on recorded logs.

python -m evaluation.slam slam --log LOG --out DIR [--max-range-m 8] [--robot r1] [--resolution-m 0.05]
python -m evaluation.slam evaluate --log LOG [--out DIR] [--ref-map MAP.yaml] [--json]

`slam` maps a CARMEN log or an MCAP recording into DIR, as `python -m services.mapper slam`
does (`services/mapper/offline.py`). `evaluate` also
scores the trajectory against the log's reference poses (a CARMEN log: FLASER poses; an MCAP
recording of the simulator: kinbot/sim/<robot>/truth): ATE and RPE over 1 m / 10 m of the SLAM
trajectory and of the raw odometry, with the run's timings; `--ref-map` scores how the map
overlays a map built from the reference poses and writes overlay.png into DIR.
Exit 2 on a log that cannot be read at all (or, for `evaluate`, one without reference poses).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from common.scanlog import LogFormatError
from evaluation.slam.metrics import trajectory_errors
from services.mapper.cli import add_log_args, slam_of_args


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evaluation.slam")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("slam", help="map a CARMEN log or an MCAP recording")
    e = sub.add_parser("evaluate", help="map a log and score it against its reference poses")
    for p in (s, e):
        add_log_args(p)
    s.add_argument("--out", required=True, help="folder for the map, trajectory and PNG")
    e.add_argument("--out", help="also write the map, trajectory and PNG (and overlay) here")
    e.add_argument("--ref-map", help="map_server YAML built from the reference poses")
    e.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    from services.mapper.offline import run_summary, write_outputs

    try:
        run, grid, log = slam_of_args(args)
    except LogFormatError as err:
        print(f"slam: {err}", file=sys.stderr)
        return 2
    summary = run_summary(run, log)
    if args.out:
        summary = write_outputs(args.out, run, grid, args.log, log)
    if args.cmd == "slam":
        print(json.dumps(summary, indent=2))
        return 0
    if run.truth is None:
        print(f"slam: {args.log} has no reference poses", file=sys.stderr)
        return 2
    report: dict[str, Any] = {
        "slam": trajectory_errors(run.trajectory[:, 1:], run.truth),
        "odometry": trajectory_errors(run.odometry, run.truth),
        "run": summary,
    }
    if args.ref_map:
        report["overlay"] = _overlay(run, grid, args.ref_map, args.out)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    return 0


def _print(report: dict[str, Any]) -> None:
    for name in ("slam", "odometry"):
        err = report[name]
        print(
            f"{name:<9} ATE {err['ate_rms_m']:.3f} m   RPE 1 m {_rpe(err['rpe_1m'])}   "
            f"RPE 10 m {_rpe(err['rpe_10m'])}"
        )
    run = report["run"]
    print(
        f"run       {run['scans']} scans in {run['runtime_s']} s, update "
        f"{run['update_ms_mean']} ms/scan (p95 {run['update_ms_p95']}), "
        f"{run['optimisations']} optimisations {run['optimise_ms_mean']} ms mean "
        f"(max {run['optimise_ms_max']}), loop edges {run['loop_edges_kept']}/"
        f"{run['loop_edges']} kept"
    )
    if "overlay" in report:
        o = report["overlay"]
        print(
            f"overlay   {o['within_0.1m']:.1%} of the map's walls within 0.1 m of the reference "
            f"map's, {o['within_0.2m']:.1%} within 0.2 m (median {o['median_m']:.3f} m)"
        )


def _rpe(r: dict[str, float]) -> str:
    """One window's relative error; a drive shorter than the window has no relation."""
    if not r.get("relations"):
        return "n/a (drive too short)"
    return f"{r['trans_mean_m']:.3f} m {r['rot_mean_deg']:.2f} deg"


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
