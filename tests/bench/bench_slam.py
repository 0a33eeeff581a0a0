"""Mapper SLAM benchmark: update time per scan and loop-closure optimisation time on a
ray-cast drive round office_loop, and the trajectory error on the Freiburg 079 CARMEN log
(raw ODOM odometry, FLASER poses as reference) when ../shared/data/carmen_fr079 is present.

Run: .venv/bin/python -m tests.bench.bench_slam   (about 20 s, plus about 2 minutes for
Freiburg 079)
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from common.paths import ROOT
from evaluation.slam.metrics import trajectory_errors
from evaluation.slam.simlog import OFFICE_LOOP_ROUTE, simulated_log, world_grid
from services.mapper.offline import SlamRun, read_log, run_slam
from tests.bench.report import record, section

FR079_LOG = ROOT.parent / "shared" / "data" / "carmen_fr079" / "freiburg-079-corrected.log.gz"
# GPL: read in place, never copied


def _timings(run: SlamRun, name: str, ref: str) -> None:
    upd = np.asarray(run.slam.stats.update_ms)
    opt = np.asarray(run.slam.graph.optimise_ms)
    record(f"slam.{name}.update_ms_mean", float(upd.mean()), "ms", ref)
    record(f"slam.{name}.update_ms_p95", float(np.percentile(upd, 95)), "ms", ref)
    if opt.size:
        record(f"slam.{name}.optimise_ms_mean", float(opt.mean()), "ms", "per loop closure")
        record(f"slam.{name}.optimise_ms_max", float(opt.max()), "ms", "per loop closure")
    record(f"slam.{name}.loop_edges_kept", run.slam.graph.active_loops(), "edges", "> 0")


def _errors(run: SlamRun, name: str, ate_ref: str) -> None:
    assert run.truth is not None
    e = trajectory_errors(run.trajectory[:, 1:], run.truth)
    o = trajectory_errors(run.odometry, run.truth)
    record(f"slam.{name}.ate_rms_m", float(e["ate_rms_m"]), "m", ate_ref)  # type: ignore[arg-type]
    record(f"slam.{name}.odometry_ate_rms_m", float(o["ate_rms_m"]), "m", "raw odometry")  # type: ignore[arg-type]
    for w in ("1m", "10m"):
        r = e[f"rpe_{w}"]
        assert isinstance(r, dict)
        record(f"slam.{name}.rpe_{w}_trans_mean_m", r["trans_mean_m"], "m", "Kümmerle et al. 2009")
        record(
            f"slam.{name}.rpe_{w}_rot_mean_deg", r["rot_mean_deg"], "deg", "Kümmerle et al. 2009"
        )


def _ate(est: np.ndarray, truth: np.ndarray | None) -> float:
    assert truth is not None
    return float(trajectory_errors(est, truth)["ate_rms_m"])  # type: ignore[arg-type]


def narrow_laser() -> None:
    """The online mapper's tracking on the virtual Kinect's 57° laser (tests/tsdf_drive.py: 9 m
    of the default world's corridor and room A, three full turns, drifting odometry), with the
    correction kept where the scan pins it down and, side by side, all of it."""
    from services.mapper.main import MapperConfig
    from tests.tsdf_drive import ROBOT, drive
    from tests.tsdf_drive import record as record_drive

    section("slam: the virtual Kinect's 57° laser along a corridor, drifting odometry")
    with tempfile.TemporaryDirectory() as tmp:
        log = read_log(record_drive(Path(tmp) / "d.mcap", drive(), scans=True), robot=ROBOT)
    cfg = MapperConfig(match_scans=True).slam()
    free = dataclasses.replace(cfg.track_window, min_curvature_ratio=0.0)
    pinned = run_slam(log.events, cfg)
    whole = run_slam(log.events, dataclasses.replace(cfg, track_window=free))
    ref = f"all of each match {_ate(whole.trajectory[:, 1:], whole.truth):.3f}, "
    ref += f"odometry {_ate(whole.odometry, whole.truth):.3f}"
    record("slam.narrow.ate_rms_m", _ate(pinned.trajectory[:, 1:], pinned.truth), "m", ref)


def main() -> None:
    narrow_laser()
    section("slam: office_loop ring corridor, ray-cast 180° laser, drifting odometry")
    events = simulated_log(world_grid("office_loop"), OFFICE_LOOP_ROUTE, seed=0)
    run = run_slam(events)
    _timings(run, "office_loop", "one scan, 2 cores shared")
    _errors(run, "office_loop", "well below odometry")
    section("slam: Freiburg 079 CARMEN log, raw ODOM odometry")
    if not FR079_LOG.exists():
        print(f"  skipped: {FR079_LOG} not present (GPL data, never copied into the repo)")
        return
    log = read_log(FR079_LOG)
    run = run_slam(log.events)
    record("slam.fr079.runtime_s", run.runtime_s, "s", f"{len(log.events)} scans, log 1061 s")
    _timings(run, "fr079", "one scan, 2 cores shared")
    _errors(run, "fr079", "target <= 0.15 m")


if __name__ == "__main__":
    main()
