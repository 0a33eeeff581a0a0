"""Recording size and cost of simulated 30 Hz QVGA depth: the old way (both depth streams, raw
arrays in zstd chunks) and the new way (the graph's default: no raw simulator frames, depth
stored with common.depthpack), side by side, plus the new way without chunk compression and
the raw frames dropped without packing (what the codec costs and saves on its own); the depth
codec's size and ms per frame."""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
import psutil
import zstandard

from common import codec, depthpack
from common.recording import summarise
from services.sim.kinect import Intrinsics, NoiseModel, VirtualKinect
from services.sim.world import load_world
from tests.bench.report import record, section
from tests.support import PY, Proc, free_port, open_bus

WORLD = "worlds/default_mission.yaml"
FRAMES = 90  # 3 s of driving
RATE_HZ = 30.0
TARGET_MB_S = 0.3  # issue 17: one robot at full depth rate


def sim_frames(n: int = FRAMES) -> list[dict]:
    """DepthFrames as the simulator renders them (QVGA, its noise), driving 0.4 m/s from the
    world's start while turning gently, actors moving."""
    world = load_world(WORLD)
    kinect = VirtualKinect(world, Intrinsics.kinect(320), seed=0)
    x0, y0, th0 = world.start_pose or (0.0, 0.0, 0.0)
    out = []
    for i in range(n):
        t = i / RATE_HZ
        x, y = x0 + 0.4 * t * math.cos(th0), y0 + 0.4 * t * math.sin(th0)
        out.append(kinect.render(x, y, th0 + 0.3 * math.sin(t), t))
    return out


def noise_floor_bits(sigma_steps: float) -> float:
    """Entropy (bits) of one noisy disparity rounded to whole steps, the true value known:
    what no lossless coder can go below per valid pixel."""
    k = np.arange(-20, 21)
    h = []
    for mu in np.linspace(0, 1, 50, endpoint=False):
        cdf = 0.5 * (1 + np.vectorize(math.erf)((k + 0.5 - mu) / (sigma_steps * math.sqrt(2))))
        p = np.diff(np.concatenate([[0.0], cdf]))
        p = p[p > 0]
        h.append(-(p * np.log2(p)).sum())
    return float(np.mean(h))


def codec_figures(frames: list[dict]) -> None:
    depths = [f["depth_mm"] for f in frames]
    z = zstandard.ZstdCompressor(level=3)
    t0 = time.process_time()
    raw = [len(z.compress(d.tobytes())) for d in depths]
    t_zstd = (time.process_time() - t0) / len(depths)
    t0 = time.process_time()
    bodies = [depthpack.encode(d) for d in depths]
    t_enc = (time.process_time() - t0) / len(depths)
    t0 = time.process_time()
    back = [depthpack.decode(b, d.shape) for b, d in zip(bodies, depths, strict=True)]
    t_dec = (time.process_time() - t0) / len(depths)
    exact = all(np.array_equal(a, b) for a, b in zip(back, depths, strict=True))
    kb = np.mean([len(b) for b in bodies]) / 1e3
    record("depth codec: lossless on sim frames", float(exact), "bool", "1 (bit-exact)")
    record("depth codec: size per QVGA frame", kb, "kB", f"zstd-3 raw {np.mean(raw) / 1e3:.1f} kB")
    record("depth codec: encode CPU per frame", t_enc * 1e3, "ms", f"zstd-3 raw {t_zstd * 1e3:.2f}")
    record("depth codec: decode CPU per frame", t_dec * 1e3, "ms", "-")
    sigma = NoiseModel().sigma_k_per_m * 580.0 * 0.075 / (1 / 8)  # disparity noise, steps
    valid = np.mean([(d > 0).sum() for d in depths])
    floor = noise_floor_bits(sigma) * valid / 8e3
    record(
        "depth codec: noise floor per frame",
        floor,
        "kB",
        f"{sigma:.2f}-step noise on {valid:.0f} valid px, holes not counted;"
        f" {floor * RATE_HZ / 1e3:.2f} MB/s at 30 Hz",
    )
    real = real_kinect_kb()
    record(
        "depth codec: size per real Kinect QVGA frame",
        real,
        "kB",
        f"tests/data/tum_pair at every other pixel; {real * RATE_HZ / 1e3:.2f} MB/s at 30 Hz,"
        f" against the {TARGET_MB_S} MB/s target for the whole recording",
    )


def real_kinect_kb() -> float:
    """depthpack's mean size (kB) of the two real Kinect v1 frames in tests/data/tum_pair at
    QVGA (the values are the sensor's own disparity levels, in 1/5000 m)."""
    import cv2

    from common.paths import ROOT

    sizes = []
    for name in ("1_depth.png", "2_depth.png"):
        frame = cv2.imread(str(ROOT / "tests" / "data" / "tum_pair" / name), cv2.IMREAD_UNCHANGED)
        qvga = np.ascontiguousarray(frame[::2, ::2])
        body = depthpack.encode(qvga)
        assert np.array_equal(depthpack.decode(body, qvga.shape), qvga)
        sizes.append(len(body) / 1e3)
    return float(np.mean(sizes))


def _paced(stop: threading.Event, rate_hz: float, send: Callable[[int], None]) -> threading.Thread:
    """A thread calling send(0), send(1), ... at `rate_hz` until `stop`."""

    def loop() -> None:
        nxt, i = time.monotonic(), 0
        while not stop.is_set():
            send(i)
            i += 1
            nxt += 1 / rate_hz
            time.sleep(max(0.0, nxt - time.monotonic()))

    t = threading.Thread(target=loop)
    t.start()
    return t


def record_run(
    endpoint: str, tmp: Path, name: str, sets: list[str], payloads: list[bytes], duration_s: float
) -> tuple[float, float, int]:
    """Record `duration_s` of both depth streams at 30 Hz (the simulator's and depth capture's,
    the same frames) plus 50 Hz odometry; MB/s of the file, recorder CPU (% of a core),
    depth frames recorded."""
    out = tmp / f"{name}.mcap"
    args = [PY, "-m", "services.recorder", "record", "--out", str(out), "--connect", endpoint]
    rec = Proc([*args, *(a for s in sets for a in ("--set", s))], tmp / f"{name}.log")
    rec.wait_for("recording")
    tx = open_bus(endpoint)
    stop = threading.Event()
    try:
        time.sleep(0.5)  # the recorder's subscription reaches the router (as bench_bus)
        ps = psutil.Process(rec.p.pid)
        cpu0, t0 = ps.cpu_times(), time.monotonic()

        def depth(i: int) -> None:
            tx.transport.put("kinbot/sim/r1/depth", payloads[i % len(payloads)])
            tx.transport.put("kinbot/r1/depth", payloads[i % len(payloads)])

        def odom(i: int) -> None:
            msg = {"stamp_ns": time.time_ns(), "seq": i, "x": 0.1 * i, "y": 0.0, "theta": 0.0}
            tx.transport.put("kinbot/r1/odom", codec.encode(msg))

        senders = [_paced(stop, RATE_HZ, depth), _paced(stop, 50.0, odom)]
        time.sleep(duration_s)
        stop.set()
        for t in senders:
            t.join()
        time.sleep(1.0)  # the queue is written
        cpu1 = ps.cpu_times()
        cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / (time.monotonic() - t0)
    finally:
        stop.set()
        rec.stop()
        tx.close()
    s = summarise(out)
    per_key = {c["key"]: c for c in s["channels"]}
    depth = per_key.get("kinbot/r1/depth", {}).get("messages", 0)
    return s["bytes_per_s"] / 1e6, 100 * cpu, depth


def main() -> None:
    duration_s = float(os.environ.get("KINBOT_BENCH_RECORDING_S", "20"))
    section("depth codec on simulated QVGA frames")
    frames = sim_frames()
    codec_figures(frames)
    payloads = [codec.encode(f) for f in frames]
    section(f"recording: 30 Hz QVGA depth + 50 Hz odometry, {duration_s:.0f} s each way")
    with TemporaryDirectory() as d:
        tmp = Path(d)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = Proc([PY, "-m", "common.router", "--listen", endpoint], tmp / "router.log")
        try:
            router.wait_for("router listening")
            old = ["exclude=[]", "pack_depth=false", "compression=zstd"]
            # as the launcher configures it: the router never sends it the raw frames
            new = [
                'exclude=["kinbot/sim/r1/depth"]',
                'subscribe=["kinbot/r1/**"]',
                "pack_depth=true",
            ]
            runs = {
                "old": record_run(endpoint, tmp, "old", old, payloads, duration_s),
                "new": record_run(endpoint, tmp, "new", new, payloads, duration_s),
                "raw simulator frames dropped, depth not packed": record_run(
                    endpoint, tmp, "drop", [*new[:2], "pack_depth=false"], payloads, duration_s
                ),
                "new, no chunk compression": record_run(
                    endpoint, tmp, "none", [*new, "compression=none"], payloads, duration_s
                ),
                "new, depth limited to 10 Hz (rate_limits)": record_run(
                    endpoint,
                    tmp,
                    "thinned",
                    [*new, 'rate_limits={"kinbot/*/depth": 10}'],
                    payloads,
                    duration_s,
                ),
            }
        finally:
            router.stop()
    o_mb, o_cpu, o_n = runs["old"]
    for name, (mb, cpu, n) in runs.items():
        if name == "old":
            continue
        record(f"recording MB/s ({name})", mb, "MB/s", f"old way {o_mb:.2f}; target {TARGET_MB_S}")
        record(f"recorder CPU ({name})", cpu, "% core", f"old way {o_cpu:.1f}")
        record(f"depth frames recorded ({name})", n, "msgs", f"old way {o_n}")


if __name__ == "__main__":
    main()
    sys.exit(0)
