"""The depth capture service as a real process over a loopback router."""

import threading

import cv2
import numpy as np

from tests.support import DATA, PY, bus_args, open_bus, sync, wait_until

TUM = DATA / "tum_pair"


def _collect(bus, key, schema):
    got, lock = [], threading.Lock()

    def on(m, k):
        with lock:
            got.append(m)

    bus.subscribe(key, schema, on)
    return got


def send_sim_frame(bus, seq: int) -> None:
    """A 64x48 frame of a flat wall 1.5 m ahead, as the simulator would publish it."""
    frame = {
        "stamp_ns": 1,
        "seq": seq,
        "frame_id": "cam",
        "width": 64,
        "height": 48,
        "fx": 52.5,
        "fy": 52.5,
        "cx": 31.5,
        "cy": 23.5,
        "depth_mm": np.full((48, 64), 1500, np.uint16),
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.25, "forward_m": 0.0, "pitch_rad": 0.0},
    }
    bus.publish("kinbot/sim/r1/depth", "DepthFrame", frame)


def test_tum_driver_publishes_frames_in_metres_and_scans(router, bus, procs):
    frames = _collect(bus, "kinbot/r1/depth", "DepthFrame")
    scans = _collect(bus, "kinbot/r1/scan", "RangeScan")
    probe = open_bus(router)
    sync(probe, bus)
    probe.close()
    p = procs(
        PY,
        "-m",
        "services.depth_capture",
        *bus_args(router),
        "--set",
        "driver=tum",
        "--set",
        f"folder={TUM}",
        "--set",
        "fx=520.9",
        "--set",
        "fy=521.0",
        "--set",
        "cx=325.1",
        "--set",
        "cy=249.7",
    )
    assert wait_until(lambda: len(frames) >= 2 and len(scans) >= 2, 30), p.output()
    for i, f in enumerate(frames[:2], start=1):
        png = cv2.imread(str(TUM / f"{i}_depth.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_allclose(f["depth_mm"] / 1000.0, png / 5000.0, atol=0.001)
        assert f["fx"] == 520.9 and f["seq"] == i - 1
    assert np.isfinite(scans[0]["ranges_m"]).any()
    p.wait_for("source ended")


def test_sim_driver_republishes_and_counts_gaps(router, bus, procs):
    frames = _collect(bus, "kinbot/r1/depth", "DepthFrame")
    p = procs(PY, "-m", "services.depth_capture", *bus_args(router))
    p.wait_for("publishing sim frames")
    assert wait_until(lambda: bus.get("kinbot/r1/depth_capture/stats", "Stats", timeout_s=0.5))
    import time

    def routed() -> bool:  # frame 0 until one comes out: the service's subscription is routed
        if frames:
            return True
        send_sim_frame(bus, 0)
        return False

    assert wait_until(routed, 30, 0.1)
    for seq in [1, 2, 5, 6]:  # 3 and 4 never arrive
        send_sim_frame(bus, seq)
        time.sleep(0.05)
    assert wait_until(lambda: frames[-1]["seq"] == 6)
    seqs = [f["seq"] for f in frames]
    n0 = seqs.count(0)  # frame 0 may have come out more than once
    assert seqs == [0] * n0 + [1, 2, 5, 6]
    (stats,) = bus.get("kinbot/r1/depth_capture/stats", "Stats")
    assert stats.msg["extra"]["gaps"] == 2 and stats.msg["extra"]["frames"] == n0 + 4


def test_missing_folder_is_a_clear_error(router, procs, tmp_path):
    p = procs(
        PY,
        "-m",
        "services.depth_capture",
        *bus_args(router),
        "--set",
        "driver=tum",
        "--set",
        f"folder={tmp_path / 'nope'}",
    )
    assert p.p.wait(30) == 2
    assert "no such folder" in p.output()


def test_sim_driver_health_follows_the_frames(router, bus, procs):
    """Not ready before the first frame; withdrawn after `stale_after_s` without one; back with
    the next frame."""
    import time

    health = "kinbot/r1/health/depth_capture"
    p = procs(PY, "-m", "services.depth_capture", *bus_args(router), "--set", "stale_after_s=0.5")

    def stats():
        replies = bus.get("kinbot/r1/depth_capture/stats", "Stats", timeout_s=2.0)
        return next((r.msg for r in replies if r.msg is not None), None)

    first = "first depth frame from kinbot/sim/r1/depth"
    assert wait_until(lambda: (s := stats()) is not None and s["waiting_for"] == first, 60)
    assert not stats()["ready"]
    assert bus.alive(health) == []
    seq = [0]

    def frame() -> bool:
        seq[0] += 1
        send_sim_frame(bus, seq[0])
        return bus.alive(health, 0.2) == [health]

    assert wait_until(frame, 60, interval_s=0.05), p.output()  # frames flowing: ready
    assert wait_until(lambda: bus.alive(health, 0.2) == [], 60), p.output()  # frames stop
    st = stats()
    assert not st["ready"] and "no depth frame from kinbot/sim/r1/depth" in st["waiting_for"], st
    time.sleep(0.2)
    assert wait_until(frame, 60, interval_s=0.05), p.output()  # frames again: ready again
