"""Record → replay → recover with real processes over a loopback router."""

import json
import signal
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from common import codec
from common.recording import RecordingError, iter_recording, summarise
from tests.support import PY, bus_args, open_bus, sync, wait_until


def _publish_pattern(bus, n=60):
    """Messages on three keys with uneven gaps (5–40 ms); returns [(key, payload, t)]."""
    rng = np.random.default_rng(7)
    sent = []
    for i in range(n):
        if i % 10 == 0:
            key, msg = (
                "kinbot/r1/depth",
                {
                    "stamp_ns": time.time_ns(),
                    "seq": i,
                    "frame_id": "cam",
                    "width": 64,
                    "height": 48,
                    "fx": 52.5,
                    "fy": 52.5,
                    "cx": 32.0,
                    "cy": 24.0,
                    "depth_mm": rng.integers(0, 5000, (48, 64)).astype(np.uint16),
                    "min_range_m": 0.5,
                    "max_range_m": 5.5,
                    "mount": {"height_m": 0.25, "forward_m": 0.0, "pitch_rad": 0.0},
                },
            )
        elif i % 3 == 0:
            key = "kinbot/r1/goal"
            msg = {"stamp_ns": time.time_ns(), "x": float(i), "y": 1.0}
        else:
            key = "kinbot/r1/odom"
            msg = {
                "stamp_ns": time.time_ns(),
                "seq": i,
                "x": i * 0.01,
                "y": 0.0,
                "theta": 0.0,
                "left_m": 0.0,
                "right_m": 0.0,
                "moving": True,
            }
        payload = codec.encode(msg)
        bus.transport.put(key, payload)
        sent.append((key, payload, time.perf_counter()))
        time.sleep(float(rng.uniform(0.005, 0.04)))
    return sent


PROBE = "kinbot/test/probe"  # published until the recorder writes one: its subscription is routed


def _written(bus) -> int:
    replies = bus.get("kinbot/r1/recorder/stats", "Stats", timeout_s=5.0)
    return max((r.msg["extra"]["written"] for r in replies if r.msg), default=0)


def _replay(procs, router, out, keys: str, robot_keys: str) -> None:
    """Replay `keys` of `out` onto `robot_keys` (kinbot/r1 remapped) and wait for its end."""
    args = [str(out), "--remap", f"kinbot/r1={robot_keys}", "--keys", keys, *bus_args(router)]
    rp = procs(PY, "-m", "services.recorder", "replay", *args)
    assert rp.p.wait(60) == 0, rp.output()


def _start_recorder(procs, router, out, bus):
    rec = procs(PY, "-m", "services.recorder", "record", "--out", str(out), *bus_args(router))
    rec.wait_for("recording", 60)
    assert wait_until(lambda: bus.alive("kinbot/r1/health/recorder"), 60)

    def probed() -> bool:
        bus.transport.put(PROBE, codec.encode({"stamp_ns": time.time_ns()}))
        return _written(bus) > 0

    assert wait_until(probed, 60, 0.1)
    return rec


def test_record_then_replay_reproduces_payloads_order_and_spacing(router, bus, procs, tmp_path):
    out = tmp_path / "run.mcap"
    rec = _start_recorder(procs, router, out, bus)
    probes = _written(bus)
    sent = _publish_pattern(bus)
    assert wait_until(lambda: _written(bus) >= probes + len(sent), 60, 0.1)
    assert rec.stop() == 0
    everything = list(iter_recording(out))
    recorded = [r for r in everything if r.key != PROBE]
    assert [(r.key, r.payload) for r in recorded] == [(k, p) for k, p, _ in sent]
    # records carry the receive time; the message's own stamp stays in the payload
    assert all(r.publish_time_ns == r.log_time_ns for r in everything)
    assert [r.stamp_ns for r in recorded] == [codec.decode(p)["stamp_ns"] for _, p, _ in sent]

    info = summarise(out)
    assert info["messages"] == len(everything) and info["notes"] == []
    assert {c["key"]: c["schema"] for c in info["channels"]} == {
        PROBE: "",
        "kinbot/r1/depth": "DepthFrame",
        "kinbot/r1/goal": "Goal",
        "kinbot/r1/odom": "Odometry",
    }
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {ch.message_encoding for ch in summary.channels.values()} == {"msgpack"}
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}  # the probe has none

    # replay onto another robot's keys and compare with what was sent
    rx = open_bus(router)
    got = []
    lock = threading.Lock()

    def on(k, p):
        with lock:
            got.append((k, p, time.perf_counter()))

    rx.subscribe_raw("kinbot/r9/**", on)
    sync(bus, rx)
    _replay(procs, router, out, "kinbot/r1/**", "kinbot/r9")
    assert wait_until(lambda: len(got) == len(sent))
    rx.close()
    assert [(k.replace("r9", "r1"), p) for k, p, _ in got] == [(k, p) for k, p, _ in sent]
    # the original spacing is the one the recording holds (receive times): each message goes
    # out at its recorded offset from the start, give or take the delivery (the 10th-90th
    # percentile of the offsets within 50 ms: a slow first few deliveries while routes are
    # set up on a loaded machine are allowed), and the whole pattern takes as long as it did
    rec_s = np.array([r.log_time_ns / 1e9 for r in recorded])
    out_s = np.array([t for *_, t in got])
    offset_s = out_s - rec_s
    spread_s = np.percentile(offset_s, 90) - np.percentile(offset_s, 10)
    assert spread_s < 0.05, offset_s - offset_s[0]
    # ... over the same messages: the first few may have come late, shortening first to last
    i, j = len(got) // 10, len(got) * 9 // 10
    assert (out_s[j] - out_s[i]) > (rec_s[j] - rec_s[i]) - 0.05
    assert rec_s[j] - rec_s[i] > 0.8


def _goals_in_file(path) -> list[float]:
    """The goals readable in a recording being written (up to its last complete chunk)."""
    try:
        recs = list(iter_recording(path, "kinbot/r1/goal", on_note=lambda _note: None))
    except RecordingError:  # nothing flushed yet
        return []
    return [codec.decode(r.payload)["x"] for r in recs]


def test_sigkill_then_recover_keeps_every_flushed_message(router, bus, procs, tmp_path):
    out = tmp_path / "killed.mcap"
    rec = _start_recorder(procs, router, out, bus)

    def goal(i: int) -> None:
        bus.publish("kinbot/r1/goal", "Goal", {"stamp_ns": time.time_ns(), "x": float(i), "y": 0.0})
        time.sleep(0.01)

    for i in range(200):
        goal(i)
    # flushed at least once a second while recording: all 200 reach the file
    assert wait_until(lambda: len(_goals_in_file(out)) == 200, 60, 0.2), _goals_in_file(out)
    for i in range(200, 300):  # the kill may cost these: they may not be flushed yet
        goal(i)
    rec.signal(signal.SIGKILL)
    rec.p.wait(5)
    fixed = tmp_path / "fixed.mcap"
    r = procs(PY, "-m", "services.recorder", "recover", str(out), str(fixed))
    assert r.p.wait(30) == 0, r.output()
    with open(fixed, "rb") as f:
        msgs = [
            codec.decode(m.data)["x"]
            for _s, _c, m in make_reader(f).iter_messages(["kinbot/r1/goal"])
        ]
    assert msgs == [float(k) for k in range(len(msgs))]  # a prefix, in order, nothing torn
    assert len(msgs) >= 200, len(msgs)
    info = procs(PY, "-m", "services.recorder", "info", "--json", str(fixed))
    assert info.p.wait(30) == 0
    s = json.loads(info.output().strip().splitlines()[-1])
    assert {c["key"]: c["messages"] for c in s["channels"]}["kinbot/r1/goal"] == len(msgs)


def test_corrupt_and_missing_files_are_refused(procs, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    p = procs(PY, "-m", "services.recorder", "info", str(bad))
    assert p.p.wait(30) == 2 and "error:" in p.output()
    p = procs(
        PY,
        "-m",
        "services.recorder",
        "replay",
        str(tmp_path / "none.mcap"),
        "--connect",
        "tcp/127.0.0.1:1",
    )
    assert p.p.wait(30) != 0
    assert bad.read_bytes() == b"not an mcap file at all"


@pytest.mark.parametrize("subscribe", [False, True], ids=["filtered", "never-sent"])
def test_excluded_keys_are_not_recorded_and_depth_is_stored_compressed_bit_exact(
    router, bus, procs, tmp_path, subscribe
):
    """Excluded keys are dropped in the recorder, or (`subscribe`, as the launcher configures
    it from the graph) never reach it at all."""
    from services.sim.kinect import Intrinsics, VirtualKinect
    from services.sim.world import load_world

    world = load_world("worlds/default_mission.yaml")
    kinect = VirtualKinect(world, Intrinsics.kinect(320), seed=4)
    x, y, th = world.start_pose or (0.0, 0.0, 0.0)
    frames = [kinect.render(x, y, th + 0.1 * i, i / 30.0, seq=i) for i in range(5)]
    out = tmp_path / "run.mcap"
    exclude = ["--set", 'exclude=["kinbot/sim/*/depth"]']
    if subscribe:
        exclude += ["--set", 'subscribe=["kinbot/r1/**", "kinbot/test/**"]']
    rec = procs(
        PY, "-m", "services.recorder", "record", "--out", str(out), *bus_args(router), *exclude
    )
    rec.wait_for("recording", 60)

    def probed() -> bool:
        bus.transport.put(PROBE, codec.encode({"stamp_ns": time.time_ns()}))
        return _written(bus) > 0

    assert wait_until(probed, 60, 0.1)
    probes = _written(bus)
    for f in frames:
        payload = codec.encode(f)
        bus.transport.put("kinbot/sim/r1/depth", payload)  # excluded
        bus.transport.put("kinbot/r1/depth", payload)
        bus.transport.put("kinbot/r1/goal", codec.encode({"stamp_ns": 1, "x": 1.0, "y": 2.0}))
        time.sleep(0.05)
    assert wait_until(lambda: _written(bus) >= probes + 2 * len(frames), 60, 0.1)
    replies = bus.get("kinbot/r1/recorder/stats", "Stats", timeout_s=5.0)
    excluded = len(frames) if not subscribe else 0
    assert max(r.msg["extra"]["excluded"] for r in replies if r.msg) == excluded
    assert rec.stop() == 0
    recorded = [r for r in iter_recording(out) if r.key != PROBE]
    assert {r.key for r in recorded} == {"kinbot/r1/depth", "kinbot/r1/goal"}
    depth = [r for r in recorded if r.key == "kinbot/r1/depth"]
    assert len(depth) == len(frames)
    for r, f in zip(depth, frames, strict=True):
        assert len(r.payload) < 0.75 * len(codec.encode(f))  # stored compressed
        got = codec.decode(r.payload)
        assert np.array_equal(got["depth_mm"], f["depth_mm"]) and got["seq"] == f["seq"]
        assert r.stamp_ns == f["stamp_ns"]

    # `info`: each key's stored bytes per second, and the file's
    s = summarise(out)
    by_key = {c["key"]: c for c in s["channels"]}
    stored = sum(c["stored_bytes"] for c in s["channels"])
    assert sum(len(r.payload) for r in depth) * 0.8 < by_key["kinbot/r1/depth"]["stored_bytes"]
    assert (
        by_key["kinbot/r1/goal"]["stored_bytes"] < by_key["kinbot/r1/depth"]["stored_bytes"] / 100
    )
    assert stored <= s["bytes"]
    for c in s["channels"]:
        # stored_bytes is rounded to a byte
        assert c["bytes_per_s"] * s["duration_s"] == pytest.approx(c["stored_bytes"], abs=0.5)
    assert s["bytes_per_s"] == pytest.approx(s["bytes"] / s["duration_s"])
    info = procs(PY, "-m", "services.recorder", "info", str(out))
    assert info.p.wait(60) == 0
    line = next(ln for ln in info.output().splitlines() if ln.startswith("kinbot/r1/depth "))
    assert float(line.split()[-1]) == pytest.approx(
        by_key["kinbot/r1/depth"]["bytes_per_s"] / 1e3, abs=0.1
    )
    # replay puts the depth frames back on the bus as they were sent, byte for byte
    rx = open_bus(router)
    got = []
    rx.subscribe_raw("kinbot/r5/depth", lambda _k, p: got.append(p))
    sync(bus, rx)
    _replay(procs, router, out, "kinbot/r1/depth", "kinbot/r5")
    assert wait_until(lambda: len(got) == len(frames))
    rx.close()
    assert got == [codec.encode(f) for f in frames]
    js = procs(PY, "-m", "services.recorder", "info", str(out), "--json", "--verify")
    assert js.p.wait(60) == 0
    verified = json.loads(js.output().strip().splitlines()[-1])
    assert {c["key"]: c["stored_bytes"] for c in verified["channels"]} == pytest.approx(
        {k: c["stored_bytes"] for k, c in by_key.items()}, rel=0.05
    )
