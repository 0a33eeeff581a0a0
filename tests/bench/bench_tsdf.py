"""Mapper TSDF benchmark: integration time per keyframe and extraction time of the 3-D scan on
the virtual Kinect's drive through the default world's room A (`tests/tsdf_drive.py`), at the
Kinect's 640 x 480 and at 320 x 240, with the map pipeline's time on the extracted cloud and
the map's navigable IoU over the part the camera saw.

Run: .venv/bin/python -m tests.bench.bench_tsdf   (about a minute)
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from common.o3d import o3d
from services.mapper.tsdf_run import build_map_folder, integrate_recording
from tests.bench.report import record, section
from tests.tsdf_drive import ROBOT, drive, score
from tests.tsdf_drive import record as record_drive

FRAME_MS = 1000 / 30  # one Kinect frame at 30 Hz


def main() -> None:
    o3d.utility.random.seed(0)
    poses = drive()
    for width in (640, 320):
        section(f"tsdf: {len(poses)} frames of a drive round room A, {width} px wide depth")
        with tempfile.TemporaryDirectory(prefix="bench-tsdf-") as tmp:
            rec = record_drive(Path(tmp) / "drive.mcap", poses, ROBOT, width)
            run = integrate_recording(rec, "truth", ROBOT)
            ms = np.asarray(run.tsdf.stats.integrate_ms)
            name = f"tsdf.w{width}"
            ref = f"{FRAME_MS:.1f} ms a frame at 30 Hz; 2 cores shared"
            record(f"{name}.keyframes", ms.size, "frames", f"of {len(poses)} (0.1 m / 5 deg)")
            record(f"{name}.integrate_ms_mean", float(ms.mean()), "ms", ref)
            record(f"{name}.integrate_ms_p95", float(np.percentile(ms, 95)), "ms", ref)
            cpu = float(np.mean(run.tsdf.stats.integrate_cpu_ms))
            record(f"{name}.integrate_cpu_ms_mean", cpu, "ms", "CPU time, all threads")
            record(f"{name}.extract_ms", run.tsdf.stats.extract_ms, "ms", "once, at the end")
            record(
                f"{name}.points",
                len(run.points),
                "points",
                "thesis: 179,503 after its 3.5 cm voxels, whole site",
            )
            record(f"{name}.blocks", run.tsdf.blocks(), "blocks", "8^3 voxels of 3 cm, 4 KB")
            t0 = time.perf_counter()
            code = build_map_folder(run, Path(tmp) / "map", rec)
            assert code == 0, f"map build failed ({code})"
            record(f"{name}.map_build_s", time.perf_counter() - t0, "s", "pipeline + writes")
            s = score(Path(tmp) / "map", poses)
            record(f"{name}.navigable_iou_seen", s.iou, "", "raw-scan map of the site: >= 0.90")
            record(f"{name}.obstacle_cells_navigable", s.obstacle_cells_navigable, "cells", "0")


if __name__ == "__main__":
    main()
