"""Obstacle watch benchmarks: time per depth frame (640x480 and 320x240) on rendered frames of
the default world, against the targets, with the plain float pipeline as the same-run
baseline; and the service's response time over a loopback router (obstacle frame published →
pause command received), beside the thesis' 0.5–1.0 s (table 4-3, which also includes the
motors stopping)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from common import codec, schemas
from common.waiting import Deadline
from evaluation.synthetic.depth_scene import box_frame
from services.obstacle_watch import corridor as cor
from services.obstacle_watch.points import CameraGeometry
from services.obstacle_watch.watch import ObstacleWatch, WatchParams
from services.sim.kinect import Intrinsics, VirtualKinect
from services.sim.world import load_world
from tests.bench.report import record, section
from tests.support import PY, Proc, bus_args, free_port, open_bus

TARGET_MS = {640: 8.0, 320: 3.0}
# along the default world's corridor, left through the first doorway, into the room (map frame)
PATH = [[1.0, 0.8], [2.0, 0.8], [2.0, 3.0], [4.0, 3.0]]


def rendered_frames(
    width: int, n: int
) -> tuple[list[dict[str, Any]], list[tuple[float, float, float]]]:
    kinect = VirtualKinect(load_world("default"), intrinsics=Intrinsics.kinect(width), seed=1)
    poses = [(1.0 + 0.9 * i / max(n - 1, 1), 0.8, 0.05 * math.sin(i)) for i in range(n)]
    return [kinect.render(*p, t=0.1 * i) for i, p in enumerate(poses)], poses


def naive_points(frame: dict[str, Any], z_min: float, z_max: float) -> np.ndarray:
    """The straightforward pipeline: every pixel to float xyz, then the band mask."""
    g = CameraGeometry.of_frame(frame)
    u, v = np.meshgrid(np.arange(g.width, dtype=np.float32), np.arange(g.height, dtype=np.float32))
    z = frame["depth_mm"].astype(np.float32) * np.float32(0.001)
    a, b = (u - g.cx) / g.fx, (v - g.cy) / g.fy
    cp, sp = math.cos(g.pitch_rad), math.sin(g.pitch_rad)
    x = g.forward_m + z * (cp - b * sp)
    y = -a * z
    h = g.height_m + z * (-sp - b * cp)
    ok = (z >= g.min_range_m) & (z <= g.max_range_m) & (h >= z_min) & (h <= z_max)
    return np.stack([x[ok], y[ok], h[ok]], axis=1)


def time_frames(width: int, repeats: int = 12) -> None:
    frames, poses = rendered_frames(width, 16)
    w = ObstacleWatch(WatchParams())
    w.on_path({"status": "OK", "goal_id": "b", "waypoints": PATH})
    w.on_motor({"state": "moving"})
    for f, p in zip(frames, poses, strict=True):  # warm the ray cache
        w.on_pose({"x": p[0], "y": p[1], "theta": p[2]})
        w.on_frame(f, 0.0)
    times, npts, blocked = [], [], 0
    for r in range(repeats):
        for i, (f, p) in enumerate(zip(frames, poses, strict=True)):
            w.on_pose({"x": p[0], "y": p[1], "theta": p[2]})
            t0 = time.perf_counter()
            step = w.on_frame(f, 0.01 * (r * len(frames) + i))
            times.append((time.perf_counter() - t0) * 1e3)
            npts.append(0 if step.points is None else len(step.points))
            blocked += bool(step.event["blocked"])
    t = np.array(times)
    h = frames[0]["height"]
    tag = f"obstacle {width}x{h}"
    record(
        f"{tag} per frame median", float(np.median(t)), "ms", f"target <= {TARGET_MS[width]:g} ms"
    )
    record(
        f"{tag} per frame p95",
        float(np.percentile(t, 95)),
        "ms",
        f"target <= {TARGET_MS[width]:g} ms; {np.mean(npts):.0f} band points/frame, "
        f"{blocked}/{len(t)} frames blocked",
    )
    # same-run baseline: the plain float pipeline for the points alone
    params = WatchParams()
    zmax = params.robot_height_m + params.height_margin_m
    tb = []
    for f in frames:
        t0 = time.perf_counter()
        naive_points(f, params.floor_margin_m, zmax)
        tb.append((time.perf_counter() - t0) * 1e3)
    record(
        f"{tag} naive float points only",
        float(np.median(tb)),
        "ms",
        f"baseline for the {np.median(t):.2f} ms whole-frame median above",
    )
    # worst case: a wall filling the band 0.6 m ahead (every band pixel is a blocking point)
    wall = box_frame([((0.6, -3, 0), (0.7, 3, 2))], width=width)
    c = cor.along_path(np.array(PATH), (1.0, 0.8, 0.0), 0, 5.5, params.half_width_m)
    w2 = ObstacleWatch(params)
    w2.on_path({"status": "OK", "goal_id": "b", "waypoints": PATH})
    w2.on_pose({"x": 1.0, "y": 0.8, "theta": 0.0})
    tw = []
    for i in range(30):
        t0 = time.perf_counter()
        w2.on_frame(wall, 0.01 * i)
        tw.append((time.perf_counter() - t0) * 1e3)
    assert c.length_m > 0
    record(
        f"{tag} wall 0.6 m ahead median",
        float(np.median(tw)),
        "ms",
        f"target <= {TARGET_MS[width]:g} ms (worst case)",
    )


def driving_30hz(n: int = 90) -> None:
    """3 s of 320x240 frames at 30 Hz along the corridor at 0.5 m/s: the mean per frame with
    the floor refitted every `floor_refit_period_s`, beside the same frames refitted on every
    frame (the watch's old schedule), in the same run."""
    kinect = VirtualKinect(load_world("default"), intrinsics=Intrinsics.kinect(320), seed=2)
    poses = [(1.0 + 0.5 * i / 30, 0.8, 0.02 * math.sin(i / 5)) for i in range(n)]
    frames = []
    for i, p in enumerate(poses):
        f = kinect.render(*p, t=i / 30)
        f["stamp_ns"] = 1 + i * 33_333_333
        frames.append(f)
    figures = {}
    for period_s in (WatchParams().floor_refit_period_s, 0.0):
        w = ObstacleWatch(WatchParams(floor_refit_period_s=period_s))
        w.on_path({"status": "OK", "goal_id": "b", "waypoints": PATH})
        w.on_motor({"state": "moving"})
        times = []
        for i, (f, p) in enumerate(zip(frames, poses, strict=True)):
            w.on_pose({"x": p[0], "y": p[1], "theta": p[2]})
            t0 = time.perf_counter()
            w.on_frame(f, i / 30)
            times.append((time.perf_counter() - t0) * 1e3)
        figures[period_s] = (float(np.mean(times[3:])), w.floor_fits, w.floor_refits)
    (ms, fits, bands), (ms0, fits0, bands0) = figures.values()
    record(
        "obstacle 320x240 driving 30 Hz mean per frame",
        ms,
        "ms",
        f"{ms0:.2f} ms refitting every frame ({fits0} fits, {bands0} band changes; "
        f"here {fits} fits, {bands} band changes in {n} frames); "
        f"{ms * 3:.1f} % of a core at 30 Hz",
    )


def event_payload() -> None:
    """What the corridor polygon and the blocking points add to each event (the watch sends
    one per depth frame, 30 Hz): bytes on the bus and time per frame, for a wall filling the
    band 0.6 m ahead (every band pixel blocks) on the turning default-world path."""
    wall = box_frame([((0.6, -3, 0), (0.7, 3, 2))])
    w = ObstacleWatch(WatchParams())
    w.on_path({"status": "OK", "goal_id": "b", "waypoints": PATH})
    w.on_pose({"x": 1.0, "y": 0.8, "theta": 0.0})
    step = w.on_frame(wall, 0.0)
    assert step.hit is not None and step.points is not None
    ev = step.event
    bare = {k: v for k, v in ev.items() if k not in ("corridor", "blocking_points")}
    record(
        "obstacle event bytes, wall ahead",
        len(codec.encode(ev)),
        "B",
        f"{len(codec.encode(bare))} B without corridor and points; "
        f"{len(ev['corridor'])} vertices, {len(ev['blocking_points'])} points "
        f"of {step.hit.points} blocking",
    )
    # every receiver decodes and validates each event: the nested lists cost the most there
    worst = {**ev, "corridor": [[12.345, -3.456]] * 64, "blocking_points": [[1.5, -3.4]] * 64}
    cpu = {name: receive_cpu_us(m) for name, m in (("ev", ev), ("bare", bare), ("worst", worst))}
    record(
        "obstacle event decode + validate CPU, wall ahead",
        cpu["ev"],
        "us",
        f"{cpu['bare']:.0f} us without corridor and points; {cpu['worst']:.0f} us at the "
        f"schema's caps (64 + 64, {len(codec.encode(worst))} B)",
    )
    corridor, xy = w.corridor(), step.points[:, :2]
    t, tf = [], []
    for i in range(30):
        t0 = time.perf_counter()
        w._shown(corridor, xy, step.hit)
        t.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        w.on_frame(wall, 0.01 * i)
        tf.append((time.perf_counter() - t0) * 1e3)
    record(
        "obstacle corridor + points per frame, wall",
        float(np.median(t)),
        "ms",
        f"the whole frame including them: {np.median(tf):.2f} ms median",
    )


def receive_cpu_us(msg: dict[str, Any], n: int = 2000) -> float:
    """CPU time (not wall: the machine is shared) to decode and validate `msg`, us."""
    data, sch = codec.encode(msg), schemas.get("ObstacleEvent")
    t0 = time.process_time()
    for _ in range(n):
        sch.validate(codec.decode(data))
    return (time.process_time() - t0) / n * 1e6


def turning_points() -> None:
    """Thesis table 4-3 grows its response with the turning points in view; here the corridor
    check is one pass whatever the path, so the cost should hardly move."""
    frame = box_frame([((2.0, -0.2, 0.0), (2.3, 0.2, 0.5)), ((1.0, 0.6, 0.0), (4.0, 0.8, 1.0))])
    for turns in (3, 6, 8):
        # a zig-zag of `turns` corners within 5 m of path, in the camera's view
        step = 5.0 / (turns + 1)
        wp = [[0.0, 0.0]] + [[step * (k + 1), 0.3 * ((k % 2) * 2 - 1)] for k in range(turns)]
        wp.append([5.0, 0.0])
        w = ObstacleWatch(WatchParams(range_m=5.0))
        w.on_path({"status": "OK", "goal_id": "t", "waypoints": wp})
        w.on_pose({"x": 0.0, "y": 0.0, "theta": 0.0})
        w.on_frame(frame, 0.0)
        t = []
        for i in range(60):
            t0 = time.perf_counter()
            w.on_frame(frame, 0.01 * i)
            t.append((time.perf_counter() - t0) * 1e3)
        ref = {
            3: "thesis 3 turns, 3 m: 500 ms",
            6: "thesis 6 turns, 3 m: 800 ms",
            8: "thesis 8 turns, 5 m: 1000 ms",
        }[turns]
        record(
            f"obstacle 640x480 {turns} turning points median",
            float(np.median(t)),
            "ms",
            f"{ref} response (table 4-3)",
        )


def service_response(n: int = 12) -> None:
    with TemporaryDirectory() as tmp:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = Proc([PY, "-m", "common.router", "--listen", endpoint], Path(tmp) / "router.log")
        watch = None
        try:
            router.wait_for("router listening")
            watch = Proc(
                [PY, "-m", "services.obstacle_watch", *bus_args(endpoint)], Path(tmp) / "watch.log"
            )
            watch.wait_for("watching kinbot/r1/depth", 30)
            bus = open_bus(endpoint)
            got = threading.Event()
            bus.subscribe(
                "kinbot/r1/motor/cmd",
                "MotionCommand",
                lambda m, _k: got.set() if m["kind"] == "pause" else None,
            )
            clear = box_frame([])
            near = box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))])

            def context() -> None:
                bus.publish(
                    "kinbot/r1/odom",
                    "Odometry",
                    {
                        "stamp_ns": time.time_ns(),
                        "seq": 0,
                        "x": 0.0,
                        "y": 0.0,
                        "theta": 0.0,
                        "left_m": 0.0,
                        "right_m": 0.0,
                        "moving": True,
                    },
                )

            lat: list[float] = []
            deadline = Deadline(60)
            while len(lat) < n + 2 and not deadline.expired():
                for _ in range(12):  # 0.4 s of clear frames at 30 Hz: the watch clears
                    context()
                    bus.publish(
                        "kinbot/r1/depth", "DepthFrame", {**clear, "stamp_ns": time.time_ns()}
                    )
                    time.sleep(1 / 30)
                got.clear()
                t0 = time.perf_counter()
                for _ in range(30):
                    bus.publish(
                        "kinbot/r1/depth", "DepthFrame", {**near, "stamp_ns": time.time_ns()}
                    )
                    if got.wait(1 / 30):
                        lat.append((time.perf_counter() - t0) * 1e3)
                        break
            bus.close()
        finally:
            if watch is not None:
                watch.stop()
            router.stop()
    a = np.array(lat[2:])  # the first ones include route set-up
    record(
        "obstacle service frame→pause median",
        float(np.median(a)),
        "ms",
        "thesis 500-1000 ms obstacle→motors stopped (table 4-3)",
    )
    record(
        "obstacle service frame→pause max",
        float(np.max(a)),
        "ms",
        f"{len(a)} trials, 640x480 frames over a loopback router",
    )


def main() -> None:
    section("obstacle watch: time per frame (default world, rendered Kinect frames)")
    for width in (640, 320):
        time_frames(width)
    driving_30hz()
    section("obstacle watch: what the corridor and the points add to an event")
    event_payload()
    section("obstacle watch: turning points in the corridor (thesis table 4-3)")
    turning_points()
    section("obstacle watch service: response over a loopback router")
    service_response()


if __name__ == "__main__":
    main()
