"""Exploration benchmark: `make explore` on worlds/small_room.yaml (the explore profile in the
simulator from no map), with the mapper's CPU while it explores (psutil, its CPU seconds over
the run's wall time, sampled until it stops), the time to explore, the distance driven, the
map's scores and the 3-D scan's integration time per keyframe.

Run: .venv/bin/python -m tests.bench.bench_explore   (about 3 minutes)
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from common.paths import ROOT
from evaluation.explore.run import ExploreResult, ExploreSpec, run_explore
from tests.bench.report import record, section
from tests.footprint import cpu_s, find_nodes

WORLD = ROOT / "worlds" / "small_room.yaml"


def watch_mapper(done: threading.Event, out: dict[str, float]) -> None:
    """The mapper's CPU seconds and the wall time, from its first sight to its last sample."""
    proc: Any = None
    while not done.is_set():
        if proc is None:
            proc = find_nodes(ROOT, parent=os.getpid()).get("mapper")
            if proc is not None:
                out["t0"], out["cpu0"] = time.monotonic(), cpu_s(proc)
        elif proc.is_running():
            cpu = cpu_s(proc)
            if cpu > 0:
                out["t1"], out["cpu1"] = time.monotonic(), cpu
        time.sleep(0.5)


def main() -> None:
    section("explore: worlds/small_room.yaml from no map (the explore profile in the simulator)")
    done, cpu = threading.Event(), {}
    t = threading.Thread(target=watch_mapper, args=(done, cpu), daemon=True)
    t.start()
    with tempfile.TemporaryDirectory(prefix="bench-explore-") as tmp:
        try:
            r: ExploreResult = run_explore(
                ExploreSpec(world=str(WORLD), out_dir=Path(tmp), quiet=True)
            )
        finally:
            done.set()
            t.join()
    if "t1" in cpu:
        pct = 100 * (cpu["cpu1"] - cpu["cpu0"]) / max(cpu["t1"] - cpu["t0"], 1e-9)
        record("explore.mapper_cpu_pct", pct, "%", "of one core, whole run (no target)")
    record("explore.state_done", float(r.state == "done"), "bool", "1: ended with no frontier")
    record("explore.time_s", r.explore_s, "s", "simulator time, first goal to done")
    record("explore.distance_m", r.distance_m, "m", "driven (truth)")
    record("explore.navigable_iou", r.iou, "", ">= 0.90 (issue 19)")
    record("explore.obstacle_cells_navigable", r.obstacle_cells_navigable, "cells", "0")
    record("explore.pose_error_aligned_m", r.ate_aligned_m, "m", "the mapper's pose vs truth")
    s = r.scan
    if "navigable_iou" in s:
        alone = s["volume_alone"]["navigable_iou"]
        record("explore.scan_3d.navigable_iou", s["navigable_iou"], "", f"volume alone {alone:.3f}")
        record("explore.scan_3d.obstacle_cells_navigable", s["obstacle_cells_navigable"], "", "0")
        record("explore.scan_3d.integrate_ms_mean", s["integrate_ms_mean"], "ms", "33 ms a frame")


if __name__ == "__main__":
    main()
