"""Map pipeline and patch store benchmark.

Pipeline: a synthetic 3 M-point raw scan of an ~80 m^2 site (tilted, noisy, uneven density), and
the simulator's raw scans of its worlds when `services.sim.raw_scan` is present, are written as
binary PLY with their gravity and built by `python -m services.map_store build` in a child
process; per-step seconds come from meta.json, peak memory from the child's max RSS, quality
from the navigable-area IoU against ground truth.
Patch store: durable (fsync'd) apply latency p50 / p99 and the time to reopen.

Run: .venv/bin/python -m tests.bench.bench_map
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common.gridmap import GridMap
from common.paths import ROOT
from evaluation.synthetic.site_map import Box, Room, random_pose, sample_raw_scan, score_map, table
from services.map_store.mapfolder import load_map_folder
from services.map_store.store import MapStore, StoreConfig
from tests.bench.report import record, section

N_POINTS = 3_000_000


def site() -> Room:
    """About 80 m^2: a 10 x 8 m hall with furniture."""
    boxes = [
        Box(1.0, 1.0, 1.8, 1.6, 0.4),
        Box(7.5, 5.8, 8.4, 7.2, 1.2),
        Box(4.4, 0.0, 5.0, 0.5, 0.3),
        Box(0.0, 5.0, 0.6, 7.0, 0.9),
        Box(8.8, 1.0, 10.0, 1.6, 0.7),
    ]
    boxes += table(2.5, 4.0, 4.1, 5.0) + table(6.0, 2.0, 7.2, 3.2)
    return Room(width_m=10.0, depth_m=8.0, wall_height_m=2.6, boxes=boxes)


def write_ply(path: Path, pts: np.ndarray, gravity: np.ndarray) -> None:
    head = [
        "ply",
        "format binary_little_endian 1.0",
        "comment gravity {} {} {}".format(*gravity),
        f"element vertex {len(pts)}",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
    ]
    path.write_bytes(("\n".join(head) + "\n").encode() + pts.astype("<f4").tobytes())


_CHILD = (
    "import resource, sys\n"
    "from services.map_store.__main__ import main\n"
    "rc = main(sys.argv[1:])\n"
    "print('peak_kb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(rc)\n"
)


def build(scan: Path, out: Path) -> tuple[float, float, dict]:
    """Run the CLI in a child process: (wall seconds, the child's peak RSS in GB, meta.json)."""
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, "build", str(scan), "--out", str(out), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"build failed: {r.stderr}")
    peak_kb = int(r.stderr.split("peak_kb")[-1].split()[0])
    return wall, peak_kb * 1024 / 1e9, json.loads((out / "meta.json").read_text())


def bench_synthetic(tmp: Path) -> None:
    section(f"map pipeline: {N_POINTS / 1e6:.0f} M-point synthetic scan (10 x 8 m hall)")
    rng = np.random.default_rng(0)
    room = site()
    pose = random_pose(rng, tilt_deg=30.0)
    pts = sample_raw_scan(room, N_POINTS, rng, pose=pose)
    scan = tmp / "site.ply"
    write_ply(scan, pts, -(pose[:3, :3] @ [0.0, 0.0, 9.81]))
    del pts
    wall, peak_gb, meta = build(scan, tmp / "site")
    record("map.build.total_wall_s", wall, "s", "target <= 15 s (incl. start-up, read, write)")
    record("map.build.peak_rss_gb", peak_gb, "GB", "target <= 2.5 GB")
    timings = json.loads((tmp / "site" / "timings.json").read_text())
    record("map.build.read_s", timings["read_s"], "s", "part of the 15 s")
    for s in meta["steps"]:
        sec = timings["steps"][s["name"]]
        record(f"map.build.step.{s['name']}_s", sec, "s", f"{s['n_in']} -> {s['n_out']}")
    steps = {s["name"]: s for s in meta["steps"]}
    record(
        "map.build.voxel_out_points",
        steps["voxel"]["n_out"],
        "pts",
        "thesis 179503 from 3 M (its own site)",
    )
    record(
        "map.build.navigable_floor_points",
        steps["cluster"]["n_out"],
        "pts",
        "thesis 84218 (its own site; ours on a 1 cm grid)",
    )
    m = load_map_folder(tmp / "site")
    s = score_map(m.grid, room.truth_grid(), np.array(meta["transform"]) @ pose)
    record("map.build.navigable_iou", s.iou, "", "target >= 0.90 vs ground truth")
    record("map.build.obstacle_cells_navigable", s.obstacle_cells_navigable, "cells", "target 0")


def bench_simulator(tmp: Path) -> None:
    try:
        from services.sim.raw_scan import RawScanConfig, generate_raw_scan, write_raw_scan
        from services.sim.world import ground_truth_map, load_world, obstacle_map
    except ImportError as e:
        print(f"  (simulator raw scan not available: {e})")
        return
    runs = [
        ("default", N_POINTS, 320),
        ("default", 1_000_000, 160),
        ("office_loop", 1_000_000, 160),
        ("cluttered", 1_000_000, 160),
    ]
    for name, n, width in runs:
        tag = f"{name}.{n // 1_000_000}M"
        section(f"map pipeline on the simulator's raw scan: world {name}, {n / 1e6:.0f} M points")
        world = load_world(name)
        scan = write_raw_scan(
            generate_raw_scan(world, RawScanConfig(n_points=n, width=width)), tmp / f"{tag}.ply"
        )
        wall, peak_gb, meta = build(scan, tmp / f"{tag}_map")
        record(f"map.sim.{tag}.total_wall_s", wall, "s", "target <= 15 s for 3 M points")
        if n == N_POINTS:
            record(f"map.sim.{tag}.peak_rss_gb", peak_gb, "GB", "target <= 2.5 GB")
        m = load_map_folder(tmp / f"{tag}_map")
        w2s = np.array(json.loads(Path(str(scan) + ".json").read_text())["transform"])
        truth = ground_truth_map(world, 0.05, 0.27)
        s = score_map(
            m.grid,
            truth,
            np.array(meta["transform"]) @ w2s,
            0.27,
            truth_navigable=truth.occ == 0,
            truth_obstacles=obstacle_map(world, 0.05).occ == 100,
        )
        record(f"map.sim.{tag}.navigable_iou", s.iou, "", "target >= 0.90 vs world truth")
        record(
            f"map.sim.{tag}.obstacle_cells_navigable",
            s.obstacle_cells_navigable,
            "cells",
            "target 0",
        )


def bench_store(tmp: Path) -> None:
    section("patch store: durable apply (journal fsync) and reopen")
    occ = np.zeros((400, 400), np.int8)  # 20 x 20 m at 0.05 m
    base = GridMap(occ, 0.05, (0.0, 0.0))
    cfg = StoreConfig(snapshot_every=64)
    rng = np.random.default_rng(1)
    lat = []
    with MapStore.open(base, tmp / "state", cfg) as st:
        for _ in range(400):
            cx, cy = rng.uniform(1, 19, 2)
            poly = [
                [cx - 0.2, cy - 0.15],
                [cx + 0.2, cy - 0.15],
                [cx + 0.25, cy + 0.2],
                [cx - 0.2, cy + 0.15],
            ]
            t0 = time.perf_counter()
            st.apply({"robot": "r1", "reason": "bench", "polygon": poly})
            lat.append(time.perf_counter() - t0)
    ms = np.array(lat) * 1e3
    record(
        "map.store.apply_p50_ms",
        float(np.percentile(ms, 50)),
        "ms",
        "thesis obstacle response 500-1000 ms (table 4-3), whole budget",
    )
    record(
        "map.store.apply_p99_ms",
        float(np.percentile(ms, 99)),
        "ms",
        "includes a snapshot every 64 patches",
    )
    t0 = time.perf_counter()
    with MapStore.open(base, tmp / "state", cfg) as st:
        assert st.version == 400
    record(
        "map.store.reopen_ms",
        (time.perf_counter() - t0) * 1e3,
        "ms",
        "400 patches: snapshot + journal tail",
    )


def bench_patch_round_trip(tmp: Path, n: int = 200) -> None:
    """MapPatch query → PatchReply through a router and the map store service (durable)."""
    from tests.support import DATA, PY, Proc, free_port, open_bus

    section("map store service: patch round trip over the bus (reply after fsync)")
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = Proc([PY, "-m", "common.router", "--listen", ep], tmp / "router.log")
    store = None
    try:
        router.wait_for("router listening")
        store = Proc(
            [
                PY,
                "-m",
                "services.map_store",
                "serve",
                "--map",
                str(DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"),
                "--state",
                str(tmp / "rt-state"),
                "--connect",
                ep,
            ],
            tmp / "store.log",
        )
        store.wait_for("serving")
        bus = open_bus(ep)
        lat = []
        for i in range(n + 10):
            x, y = 20.0 + (i % 20) * 0.7, 20.0 + (i // 20) * 0.7
            patch = {
                "robot": "bench",
                "reason": "bench",
                "polygon": [[x, y], [x + 0.3, y], [x + 0.3, y + 0.3], [x, y + 0.3]],
            }
            t0 = time.perf_counter()
            (r,) = bus.get("kinbot/site/lab/map/patch", "PatchReply", patch, "MapPatch", 5.0)
            if i >= 10 and r.msg is not None and r.msg["ok"]:
                lat.append((time.perf_counter() - t0) * 1e3)
        bus.close()
    finally:
        if store is not None:
            store.stop()
        router.stop()
    record(
        "map_store.patch_round_trip_p50",
        float(np.percentile(lat, 50)),
        "ms",
        f"{len(lat)} patches; thesis re-plan after 3 s wait",
    )
    record(
        "map_store.patch_round_trip_p99",
        float(np.percentile(lat, 99)),
        "ms",
        "includes journal fsync",
    )


def main() -> None:
    with tempfile.TemporaryDirectory(
        prefix="bench_map_", dir=ROOT / ".bench" if (ROOT / ".bench").is_dir() else None
    ) as d:
        bench_synthetic(Path(d))
        bench_simulator(Path(d))
        bench_store(Path(d))
        bench_patch_round_trip(Path(d))


if __name__ == "__main__":
    main()
