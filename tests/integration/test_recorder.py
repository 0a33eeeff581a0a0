"""Record → replay → recover with real processes over a loopback router."""

import json
import signal
import threading
import time

import numpy as np
from mcap.reader import make_reader

from common import codec
from common.recording import iter_recording, summarise
from common.waiting import Deadline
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
    rp = procs(
        PY,
        "-m",
        "services.recorder",
        "replay",
        str(out),
        "--remap",
        "kinbot/r1=kinbot/r9",
        "--keys",
        "kinbot/r1/**",
        *bus_args(router),
    )
    assert rp.p.wait(60) == 0, rp.output()
    assert wait_until(lambda: len(got) == len(sent))
    rx.close()
    assert [(k.replace("r9", "r1"), p) for k, p, _ in got] == [(k, p) for k, p, _ in sent]
    # the original spacing is the one the recording holds (receive times): no message goes out
    # before its time (a busy machine only makes them later; only a slow first delivery can
    # make the rest look early: 50 ms of it allowed, against a pattern spanning seconds)
    rec_s = np.array([r.log_time_ns / 1e9 for r in recorded])
    out_s = np.array([t for *_, t in got])
    early_s = (rec_s - rec_s[0]) - (out_s - out_s[0])
    assert early_s.max() < 0.05, early_s
    assert rec_s[-1] - rec_s[0] > 1.0


def test_sigkill_then_recover_keeps_all_but_the_last_second(router, bus, procs, tmp_path):
    out = tmp_path / "killed.mcap"
    rec = _start_recorder(procs, router, out, bus)
    for_3_s = Deadline(3.0)
    i = 0
    while not for_3_s.expired():
        bus.publish("kinbot/r1/goal", "Goal", {"stamp_ns": time.time_ns(), "x": float(i), "y": 0.0})
        i += 1
        time.sleep(0.01)
    sent = i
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
    # ~100 messages a second: losing at most about a second
    assert len(msgs) >= sent - 130, (len(msgs), sent)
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
