"""Simulator figures: virtual Kinect frame time, virtual laser, raw 3D scan generation.

.venv/bin/python -m tests.bench.bench_sim [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from common.o3d import o3d
from services.depth_capture.laser import depth_to_scan
from services.sim.kinect import Intrinsics, VirtualKinect, camera_to_world
from services.sim.raw_scan import RawScanConfig, generate_raw_scan, read_raw_scan, write_raw_scan
from services.sim.world import ground_truth_map, load_world
from tests.bench.report import record, section


def corridor_poses(n: int) -> list[tuple[float, float, float]]:
    """A drive down the default corridor and a turn into room C, where the actors are."""
    poses = []
    for i in range(n):
        f = i / max(1, n - 1)
        if f < 0.8:
            poses.append((1.0 + 9.0 * f / 0.8, 0.8, 0.0))
        else:
            poses.append((10.0, 0.8, (f - 0.8) / 0.2 * math.pi / 2))
    return poses


def time_frames(k: VirtualKinect, poses: list[tuple[float, float, float]]) -> np.ndarray:
    k.render(*poses[0], t=0.0)  # warm-up
    out = []
    for i, p in enumerate(poses):
        t0 = time.perf_counter()
        k.render(*p, t=5.0 + i / 30.0)
        out.append(time.perf_counter() - t0)
    return np.array(out) * 1e3


def bench_kinect(n_frames: int) -> None:
    world = load_world("default_mission")
    poses = corridor_poses(n_frames)
    for width, target in ((640, 15.0), (320, 5.0)):
        k = VirtualKinect(world, Intrinsics.kinect(width), seed=0)
        ms = time_frames(k, poses)
        tag = f"{width}x{width * 3 // 4}"
        record(
            f"sim.kinect.render_{tag}_ms",
            float(np.median(ms)),
            "ms",
            f"target <= {target:g} ms (2 cores)",
        )
        record(
            f"sim.kinect.render_{tag}_p95_ms",
            float(np.percentile(ms, 95)),
            "ms",
            f"target <= {target:g} ms (2 cores)",
        )
        # the share of the frame spent in Embree (static scene + actors, no noise)
        cast = []
        for i, p in enumerate(poses[: max(5, n_frames // 3)]):
            t0 = time.perf_counter()
            k.true_depth(camera_to_world(*p, k.mount), 5.0 + i / 30.0)
            cast.append(time.perf_counter() - t0)
        exact = VirtualKinect(world, Intrinsics.kinect(width), seed=0, adaptive=False)
        record(
            f"sim.kinect.render_{tag}_one_ray_per_pixel_ms",
            float(np.median(time_frames(exact, poses[: max(5, n_frames // 3)]))),
            "ms",
            f"baseline for sim.kinect.render_{tag}_ms (adaptive casting)",
        )
        record(
            f"sim.kinect.raycast_{tag}_ms",
            float(np.median(cast)) * 1e3,
            "ms",
            f"part of sim.kinect.render_{tag}_ms",
        )
        frame = k.render(*poses[0], t=0.0)
        depth_to_scan(frame)
        t0 = time.perf_counter()
        for _ in range(50):
            depth_to_scan(frame)
        record(
            f"depth.depth_to_scan_{tag}_ms",
            (time.perf_counter() - t0) / 50 * 1e3,
            "ms",
            "frame budget 33 ms at 30 Hz",
        )


def bench_ground_truth() -> None:
    world = load_world("default")
    t0 = time.perf_counter()
    g = ground_truth_map(world, 0.05)
    dt = time.perf_counter() - t0
    record("sim.ground_truth_map_0.05m_ms", dt * 1e3, "ms", "evaluator-only; no target")
    record(
        "sim.ground_truth_reachable_m2",
        float((g.occ == 0).sum()) * 0.05**2,
        "m2",
        f"floor outline {world.floor_area_m2():.1f} m2 (thesis site ~80 m2)",
    )


def bench_raw_scan(n_points: int) -> None:
    world = load_world("default")
    out_dir = Path(tempfile.mkdtemp(prefix="kinbot_bench_raw_scan_"))
    out = out_dir / "default.ply"
    t0 = time.perf_counter()
    scan = generate_raw_scan(world, RawScanConfig(n_points=n_points, seed=0))
    t_gen = time.perf_counter() - t0
    write_raw_scan(scan, out)
    t_all = time.perf_counter() - t0
    pts, _ = read_raw_scan(out)
    record(
        f"sim.raw_scan_{n_points // 1000}k_generate_s", t_gen, "s", "target: a few tens of seconds"
    )
    record(
        f"sim.raw_scan_{n_points // 1000}k_total_with_ply_s",
        t_all,
        "s",
        "target: a few tens of seconds",
    )
    record("sim.raw_scan_points", float(len(pts)), "points", f"requested {n_points}")
    record(
        "sim.raw_scan_views",
        float(scan.stats["views"]),
        "views",
        "thesis: several manual scans of the site",
    )
    # what the thesis' first two filters see: voxel 0.035 m, then < 9 neighbours in 0.07 m
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    vox = pcd.voxel_down_sample(0.035)
    record(
        "sim.raw_scan_after_voxel_0.035m", float(len(vox.points)), "points", "thesis 3 M -> 179,503"
    )
    _, kept = vox.remove_radius_outlier(nb_points=9, radius=0.07)
    removed = len(vox.points) - len(kept)
    record(
        "sim.raw_scan_radius_outliers_removed_pct",
        100.0 * removed / len(vox.points),
        "%",
        "thesis 2,777 of 179,503 = 1.5 %",
    )
    print(f"  (raw scan written to {out})")


def bench_publish_rate(duration_s: float) -> None:
    """Simulator + depth capture as real processes: frames reaching a subscriber of
    kinbot/<robot>/depth, 320x240 at 30 Hz, over `duration_s`."""
    import tempfile
    import threading
    import time

    from tests.support import PY, Proc, free_port, open_bus

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        ep = f"tcp/127.0.0.1:{free_port()}"
        procs = [Proc([PY, "-m", "common.router", "--listen", ep], tmp / "router.log")]
        try:
            procs[0].wait_for("router listening")
            procs.append(
                Proc(
                    [
                        PY,
                        "-m",
                        "services.sim",
                        "run",
                        "--connect",
                        ep,
                        "--set",
                        "camera_width=320",
                        "--set",
                        f"link_path={tmp / 'uart'}",
                    ],
                    tmp / "sim.log",
                )
            )
            procs.append(
                Proc([PY, "-m", "services.depth_capture", "--connect", ep], tmp / "dc.log")
            )
            procs[1].wait_for("firmware UART")
            procs[2].wait_for("publishing sim frames")
            bus = open_bus(ep)
            stamps: list[float] = []
            seqs: list[int] = []
            lock = threading.Lock()

            def on(m: dict, _k: str) -> None:
                with lock:
                    stamps.append(time.monotonic())
                    seqs.append(m["seq"])

            bus.subscribe("kinbot/r1/depth", "DepthFrame", on)
            time.sleep(2.0)
            with lock:
                stamps.clear()
                seqs.clear()
            time.sleep(duration_s)
            with lock:
                n, span = len(stamps), stamps[-1] - stamps[0] if stamps else 0.0
                gaps = int(sum(max(0, b - a - 1) for a, b in itertools.pairwise(seqs)))
            (st,) = bus.get("kinbot/r1/depth_capture/stats", "Stats")
            bus.close()
        finally:
            for pr in reversed(procs):
                pr.stop()
    rate = (n - 1) / span if span > 0 else 0.0
    record(
        "sim.publish_rate_320x240_hz", rate, "Hz", f"target 30 Hz sustained for {duration_s:.0f} s"
    )
    record("sim.publish_frames_lost", gaps, "frames", f"of {n} received; 0 expected (seq gaps)")
    record(
        "sim.depth_capture_dropped",
        st.msg["extra"]["dropped"] if st.msg else -1,
        "frames",
        "0 expected",
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer frames, 300k-point raw scan")
    args = ap.parse_args(argv)
    section("virtual Kinect (default_mission world, actors on)")
    # frame times on a shared 2-core machine roughly double when others are running
    record(
        "sim.bench_load_avg_1min",
        os.getloadavg()[0],
        "procs",
        "2 cores; above ~0.5 other work competes with these timings",
    )
    bench_kinect(30 if args.quick else 90)
    section("ground truth")
    bench_ground_truth()
    section("raw 3D scan (default world)")
    bench_raw_scan(300_000 if args.quick else 3_000_000)
    section("sustained depth publishing (sim + depth_capture processes)")
    bench_publish_rate(10.0 if args.quick else 60.0)


if __name__ == "__main__":
    main()
