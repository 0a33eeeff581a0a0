"""Bus benchmarks: typed pub→sub latency through a loopback router; recorder under load."""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
import psutil

from common import codec
from common.recording import iter_recording, summarise
from tests.bench.report import record, section
from tests.support import PY, Proc, free_port, open_bus, sync


def _router(tmp: Path) -> tuple[Proc, str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    r = Proc([PY, "-m", "common.router", "--listen", endpoint], tmp / "router.log")
    r.wait_for("router listening")
    return r, endpoint


def depth_frame(seq: int, w: int = 640, h: int = 480) -> dict:
    yy, xx = np.mgrid[0:h, 0:w]
    depth = (1500 + 3 * xx + yy + (seq % 7)).astype(np.uint16)
    return {
        "stamp_ns": time.time_ns(),
        "seq": seq,
        "frame_id": "camera",
        "width": w,
        "height": h,
        "fx": 525.0,
        "fy": 525.0,
        "cx": w / 2 - 0.5,
        "cy": h / 2 - 0.5,
        "depth_mm": depth,
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.25, "forward_m": 0.0, "pitch_rad": 0.0},
    }


def latency(endpoint: str, key: str, schema: str, make, n: int, period_s: float) -> np.ndarray:
    return latency_between(open_bus(endpoint), open_bus(endpoint), key, schema, make, n, period_s)


def latency_between(
    tx, rx, key: str, schema: str, make, n: int, period_s: float, routed=sync
) -> np.ndarray:
    """One-way latency (ms) of `n` messages from `make(i)` put by tx every `period_s`, seen by a
    subscriber of rx (same machine, same clock), once `routed(tx, rx)` returned; closes both."""
    lat: list[float] = []
    done = threading.Event()

    def on(msg: dict, _k: str) -> None:
        lat.append((time.time_ns() - msg["stamp_ns"]) / 1e6)
        if len(lat) >= n:
            done.set()

    rx.subscribe(key, schema, on)
    routed(tx, rx)
    pub = tx.publisher(key, schema)
    for i in range(n + 20):
        msg = make(i)
        msg["stamp_ns"] = time.time_ns()
        pub.put(msg)
        time.sleep(period_s)
        if done.is_set():
            break
    done.wait(5)
    tx.close()
    rx.close()
    return np.array(lat[10:])  # the first few include route set-up


def recorder_load(endpoint: str, tmp: Path, duration_s: float) -> None:
    out = tmp / "load.mcap"
    rec = Proc(
        [PY, "-m", "services.recorder", "record", "--out", str(out), "--connect", endpoint],
        tmp / "recorder.log",
    )
    rec.wait_for("recording")
    tx = open_bus(endpoint)
    time.sleep(0.5)
    ps = psutil.Process(rec.p.pid)
    cpu0 = ps.cpu_times()
    t_start = time.monotonic()
    sent = {"depth": 0, "odom": 0}
    stop = threading.Event()
    frame = codec.encode(depth_frame(0))

    def depth_loop() -> None:
        nxt = time.monotonic()
        while not stop.is_set():
            tx.transport.put("kinbot/r1/depth", frame)
            sent["depth"] += 1
            nxt += 1 / 30
            time.sleep(max(0.0, nxt - time.monotonic()))

    def odom_loop() -> None:
        nxt = time.monotonic()
        i = 0
        while not stop.is_set():
            tx.transport.put(
                "kinbot/r1/odom",
                codec.encode(
                    {
                        "stamp_ns": time.time_ns(),
                        "seq": i,
                        "x": 0.0,
                        "y": 0.0,
                        "theta": 0.0,
                        "left_m": 0.0,
                        "right_m": 0.0,
                        "moving": True,
                    }
                ),
            )
            sent["odom"] += 1
            i += 1
            nxt += 1 / 1000
            time.sleep(max(0.0, nxt - time.monotonic()))

    threads = [threading.Thread(target=depth_loop), threading.Thread(target=odom_loop)]
    for t in threads:
        t.start()
    time.sleep(duration_s)
    stop.set()
    for t in threads:
        t.join()
    time.sleep(1.0)
    cpu1 = ps.cpu_times()
    wall = time.monotonic() - t_start
    rec.stop()
    tx.close()
    s = summarise(out)
    total = sent["depth"] + sent["odom"]
    counts = {c["key"]: c["messages"] for c in s["channels"]}
    cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / wall
    record(
        "recorder: messages lost", total - s["messages"], "msgs", f"0 of {total} sent (target 0)"
    )
    record(
        "recorder: depth frames recorded",
        counts.get("kinbot/r1/depth", 0),
        "msgs",
        f"{sent['depth']} sent",
    )
    record(
        "recorder: bytes written",
        s["bytes"],
        "B",
        f"{sent['depth'] * len(frame) / 1e6:.0f} MB of depth payload",
    )
    record(
        "recorder: CPU share",
        100 * cpu,
        "% core",
        f"{duration_s:.0f} s of 30 Hz 640x480 + 1 kHz odom",
    )


def replay_spacing(endpoint: str, tmp: Path, n: int = 300) -> None:
    """Goals 5-40 ms apart recorded, replayed by the real `replay` command: how far each replayed
    gap is from the recorded one (the recording holds receive times)."""
    out = tmp / "spacing.mcap"
    rec = Proc(
        [
            PY,
            "-m",
            "services.recorder",
            "record",
            "--out",
            str(out),
            "--keys",
            "kinbot/r1/goal",
            "--connect",
            endpoint,
        ],
        tmp / "rec-spacing.log",
    )
    rec.wait_for('msg="ready"')
    tx = open_bus(endpoint)
    time.sleep(0.5)  # the recorder's subscription reaches the router
    rng = np.random.default_rng(3)
    for i in range(n):
        tx.publish("kinbot/r1/goal", "Goal", {"stamp_ns": time.time_ns(), "x": float(i), "y": 0.0})
        time.sleep(float(rng.uniform(0.005, 0.04)))
    time.sleep(1.5)  # one flush interval
    rec.stop()
    recorded = np.array([r.log_time_ns / 1e9 for r in iter_recording(out)])
    got: list[float] = []
    rx = open_bus(endpoint)
    rx.subscribe_raw("kinbot/r9/goal", lambda _k, _p: got.append(time.perf_counter()))
    sync(tx, rx)
    rp = Proc(
        [
            PY,
            "-m",
            "services.recorder",
            "replay",
            str(out),
            "--remap",
            "kinbot/r1=kinbot/r9",
            "--connect",
            endpoint,
        ],
        tmp / "replay.log",
    )
    rp.p.wait(120)
    time.sleep(0.5)
    tx.close()
    rx.close()
    if len(got) != len(recorded):
        record("replay: messages lost", len(recorded) - len(got), "msgs", f"of {len(recorded)}")
        return
    err_ms = 1e3 * np.abs(np.diff(got) - np.diff(recorded))
    record("replay spacing error p50", float(np.percentile(err_ms, 50)), "ms", "target ≤ 2 ms")
    record("replay spacing error p90", float(np.percentile(err_ms, 90)), "ms", "target ≤ 10 ms")


def validation() -> None:
    from common import schemas

    sch = schemas.get("DepthFrame")
    data = codec.encode(depth_frame(0))
    for _ in range(50):
        sch.validate(codec.decode(data))
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        codec.decode(data)
    t_dec = (time.perf_counter() - t0) / n
    msg = codec.decode(data)
    t0 = time.perf_counter()
    for _ in range(n):
        sch.validate(msg)
    t_val = (time.perf_counter() - t0) / n
    record("DepthFrame 640x480 decode", t_dec * 1e3, "ms", "well under 1 ms")
    record("DepthFrame 640x480 validate (array aside)", t_val * 1e3, "ms", "well under 1 ms")


def main() -> None:
    section("codec + schema")
    validation()
    duration_s = float(os.environ.get("KINBOT_BENCH_RECORDER_S", "60"))
    with TemporaryDirectory() as d:
        tmp = Path(d)
        router, endpoint = _router(tmp)
        try:
            section(
                "bus: pub→sub latency through the router (typed: validate+encode, decode+validate)"
            )
            small = lambda i: {"stamp_ns": 0, "id": i, "kind": "forward", "magnitude": 10}  # noqa: E731
            lat = latency(endpoint, "kinbot/r1/motor/cmd", "MotionCommand", small, 2000, 0.001)
            record("bus latency 64 B p50", float(np.percentile(lat, 50)), "ms", "-")
            record("bus latency 64 B p99", float(np.percentile(lat, 99)), "ms", "-")
            frames = [depth_frame(i) for i in range(4)]
            lat = latency(
                endpoint,
                "kinbot/r1/depth",
                "DepthFrame",
                lambda i: dict(frames[i % 4]),
                300,
                1 / 30,
            )
            record("bus latency DepthFrame 640x480 p50", float(np.percentile(lat, 50)), "ms", "-")
            record(
                "bus latency DepthFrame 640x480 p99",
                float(np.percentile(lat, 99)),
                "ms",
                "target ≤ 2 ms",
            )
            section("replay: the recorded spacing of 300 goals")
            replay_spacing(endpoint, tmp)
            section(f"recorder: 30 Hz DepthFrames + 1 kHz odometry for {duration_s:.0f} s")
            recorder_load(endpoint, tmp, duration_s)
        finally:
            router.stop()


if __name__ == "__main__":
    main()
    sys.exit(0)
