"""SLAM over a recorded log: a CARMEN text log (raw ODOM lines + FLASER scans, plain or .gz)
or an MCAP recording of ours (kinbot/<robot>/scan + kinbot/<robot>/odom) through the mapper's
`Slam`; writes a map folder the map store serves (map.yaml + map.pgm, meta.json), trajectory.csv
(t,x,y,theta: s, m, m, rad; one row per scan) and map.png (map and trajectory)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap, save_map_server
from common.scanlog import LogFormatError, ScanEvent
from services.mapper.occupancy import occupancy_grid
from services.mapper.slam import Slam, SlamConfig, grid_rays, scan_points


@dataclass
class LogRead:
    events: list[ScanEvent]
    kind: str  # "carmen" or "mcap"
    summary: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass
class SlamRun:
    slam: Slam
    trajectory: np.ndarray  # t s, x m, y m, theta rad per scan
    odometry: np.ndarray  # the odometry pose of each scan (same rows)
    truth: np.ndarray | None  # the log's reference pose of each scan, if it has one
    runtime_s: float


def read_log(path: str | Path, max_range_m: float = 8.0, robot: str = "r1") -> LogRead:
    path = Path(path)
    if path.suffix == ".mcap":
        from common.codec import decode
        from common.scanlog import read_mcap

        events = list(read_mcap(path, decode, robot))
        return LogRead(events, "mcap", {"scans_used": len(events)})
    from common.carmen import read_carmen_log

    r = read_carmen_log(path, max_range_m=max_range_m, skip_bad=True)
    return LogRead(r.events, "carmen", r.report(), list(r.warnings))


def run_slam(
    events: list[ScanEvent], cfg: SlamConfig | None = None, max_range_m: float = 8.0
) -> SlamRun:
    if not events:
        raise LogFormatError("the log has no scan with odometry")
    slam = Slam(cfg)
    t0 = time.perf_counter()
    for ev in events:
        keyframes, rays = len(slam.keyframes), grid_rays(ev.scan, max_range_m)
        slam.update(ev.t_s, scan_points(ev.scan, max_range_m), ev.odom)
        if len(slam.keyframes) != keyframes:
            slam.keyframes[-1].grid = rays
    slam.finish()
    runtime = time.perf_counter() - t0
    odom = np.array([ev.odom for ev in events], dtype=np.float64)
    truth = None
    if all(ev.truth is not None for ev in events):
        truth = np.array([ev.truth for ev in events], dtype=np.float64)
    return SlamRun(slam, slam.trajectory(), odom, truth, runtime)


def build_map(run: SlamRun, resolution_m: float = 0.05) -> GridMap:
    poses = run.slam.keyframe_poses()
    return occupancy_grid(
        ((p, *kf.rays()) for p, kf in zip(poses, run.slam.keyframes, strict=True)),
        resolution_m,
    )


def write_outputs(
    out: str | Path, run: SlamRun, grid: GridMap, source: str | Path, log: LogRead
) -> dict[str, Any]:
    """Map folder + trajectory.csv + map.png into `out`; returns the summary also written to
    meta.json."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_map_server(grid, out, "map")
    np.savetxt(
        out / "trajectory.csv",
        run.trajectory,
        fmt="%.6f",
        delimiter=",",
        header="t,x,y,theta",
        comments="",
    )
    cv2.imwrite(str(out / "map.png"), map_image(grid, run.trajectory[:, 1:3]))
    summary = run_summary(run, log)
    meta = {
        "kind": "slam",
        "shape": list(grid.shape),
        "source": {"path": str(source), "kind": log.kind},
        "slam": summary,
        "params": _jsonable(asdict(run.slam.cfg)),
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    return summary


def run_summary(run: SlamRun, log: LogRead) -> dict[str, Any]:
    s = run.slam
    upd = np.asarray(s.stats.update_ms)
    opt = np.asarray(s.graph.optimise_ms)
    return {
        "log": log.summary,
        "scans": s.stats.scans,
        "keyframes": len(s.keyframes),
        "loop_tries": s.stats.loop_tries,
        "loop_edges": s.graph.loop_edges,
        "loop_edges_kept": s.graph.active_loops(),
        "optimisations": int(opt.size),
        "weak_matches": s.stats.weak_matches,
        "scans_unmatched": s.stats.scans_unmatched,
        "runtime_s": round(run.runtime_s, 2),
        "update_ms_mean": round(float(upd.mean()), 2) if upd.size else None,
        "update_ms_p95": round(float(np.percentile(upd, 95)), 2) if upd.size else None,
        "optimise_ms_mean": round(float(opt.mean()), 1) if opt.size else None,
        "optimise_ms_max": round(float(opt.max()), 1) if opt.size else None,
    }


def map_image(grid: GridMap, path_xy: np.ndarray, px_per_cell: int = 1) -> np.ndarray:
    """BGR image of the grid (north up) with the path drawn in red."""
    h, w = grid.occ.shape
    img = np.full((h, w, 3), 160, np.uint8)
    img[grid.occ == FREE] = 255
    img[grid.occ == OCCUPIED] = 0
    if px_per_cell > 1:
        img = np.repeat(np.repeat(img, px_per_cell, 0), px_per_cell, 1)
    scale = px_per_cell / grid.resolution_m
    pix = (np.asarray(path_xy) - np.array(grid.origin_xy_m)) * scale
    pts = np.round(pix).astype(np.int32).reshape(-1, 1, 2)
    img = np.ascontiguousarray(np.flipud(img))
    pts[:, 0, 1] = img.shape[0] - 1 - pts[:, 0, 1]
    cv2.polylines(img, [pts], False, (0, 0, 220), 1, cv2.LINE_AA)
    return img


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v
