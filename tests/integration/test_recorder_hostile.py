"""No payload stops the real recorder or costs it its file, and a restarted recorder never
overwrites what the killed one wrote: real processes over a loopback router."""

from __future__ import annotations

import signal
import time

import msgpack
import numpy as np
from mcap.reader import make_reader

from common import codec
from common.recording import (
    RecordingError,
    iter_recording,
    recording_parts,
    summarise,
)
from tests.support import PY, bus_args, wait_until

PROBE = "kinbot/test/probe"


def _stats(bus) -> dict:
    replies = bus.get("kinbot/r1/recorder/stats", "Stats", timeout_s=5.0)
    return next((r.msg for r in replies if r.msg), {"extra": {"written": 0}})


def _written(bus) -> int:
    return int(_stats(bus)["extra"]["written"])


def _start(procs, router, out, bus):
    rec = procs(PY, "-m", "services.recorder", "record", "--out", str(out), *bus_args(router))
    rec.wait_for("recording", 60)
    assert wait_until(lambda: bus.alive("kinbot/r1/health/recorder"), 60)
    before = _written(bus)

    def probed() -> bool:  # the recorder's subscription is routed once a probe gets written
        bus.transport.put(PROBE, codec.encode({"stamp_ns": time.time_ns()}))
        return _written(bus) > before

    assert wait_until(probed, 60, 0.1)
    return rec


def _odom(stamp, seq: int = 0) -> bytes:
    """An Odometry packed with plain msgpack: nothing checks `stamp` on the way."""
    return msgpack.packb(
        {
            "stamp_ns": stamp,
            "seq": seq,
            "x": 0.0,
            "y": 0.0,
            "theta": 0.0,
            "left_m": 0.0,
            "right_m": 0.0,
            "moving": False,
        }
    )


def _goal(i: int) -> bytes:
    return codec.encode({"stamp_ns": time.time_ns(), "x": float(i), "y": 1.0})


def test_hostile_payloads_neither_stop_the_recorder_nor_spoil_its_file(
    router, bus, procs, tmp_path
):
    out = tmp_path / "hostile.mcap"
    rec = _start(procs, router, out, bus)
    rng = np.random.default_rng(3)
    hostile = [
        ("kinbot/r1/odom", _odom(-1)),  # the stamp that crashed the MCAP writer
        ("kinbot/r1/odom", _odom(2**64 - 1)),
        ("kinbot/r1/odom", _odom(-(2**63))),
        ("kinbot/r1/odom", _odom("yesterday")),
        ("kinbot/r1/odom", rng.bytes(300)),  # random bytes on a key with a schema
        ("kinbot/r1/goal", b""),
        ("kinbot/r1/goal", b"\xc1"),  # a byte msgpack never uses
        ("kinbot/r1/depth", rng.bytes(24 << 20)),  # far bigger than any real depth frame
        ("kinbot/nobody/knows/this/key", rng.bytes(64)),  # no schema at all
    ]
    for key, payload in hostile:
        bus.transport.put(key, payload)
    normal = [("kinbot/r1/goal", _goal(i)) for i in range(20)]
    for key, payload in normal:
        bus.transport.put(key, payload)
    base = 1  # the probe(s) already written
    assert wait_until(lambda: _written(bus) >= base + len(hostile) + len(normal), 120, 0.2)
    assert rec.p.poll() is None, rec.output()
    st = _stats(bus)
    assert st["errors"] == 0 and st["rejected"] == 0, st  # every sample was recordable
    assert rec.stop() == 0, rec.output()
    assert "Traceback" not in rec.output(), rec.output()

    with open(out, "rb") as f:  # a finished, valid file: summary, index, every CRC
        reader = make_reader(f)
        assert reader.get_summary() is not None
        got = [(c.topic, m) for _s, c, m in reader.iter_messages(log_time_order=False)]
    got = [(k, m) for k, m in got if k != PROBE]
    # the recorder keeps what was on the bus, garbage included, in receive order
    assert [(k, m.data) for k, m in got] == hostile + normal
    assert all(m.publish_time == m.log_time for _k, m in got)  # never the message's stamp
    recorded = [r for r in iter_recording(out) if r.key != PROBE]
    assert [r.stamp_ns for r in recorded[:4]] == [-1, 2**64 - 1, -(2**63), None]
    assert [codec.decode(r.payload)["x"] for r in recorded[-20:]] == [float(i) for i in range(20)]
    assert summarise(out)["notes"] == []


def test_a_restart_after_sigkill_keeps_the_first_part_and_writes_the_next(
    router, bus, procs, tmp_path
):
    out = tmp_path / "run.mcap"
    rec = _start(procs, router, out, bus)
    for i in range(50):
        bus.transport.put("kinbot/r1/goal", _goal(i))

    def on_disk() -> int:  # goals in complete chunks (the recorder flushes every second)
        try:
            recs = list(iter_recording(out, on_note=lambda n: None))
        except RecordingError:  # nothing flushed yet
            return 0
        return sum(1 for r in recs if r.key == "kinbot/r1/goal")

    assert wait_until(lambda: on_disk() == 50, 60, 0.2)
    rec.signal(signal.SIGKILL)
    rec.p.wait(30)
    first = out.read_bytes()
    assert first, "the killed recorder flushed nothing"

    rec2 = _start(procs, router, out, bus)  # the same --out, as the launcher restarts it
    assert f"{out} exists: recording to its next part {tmp_path / 'run.1.mcap'}" in rec2.output()
    for i in range(50, 80):
        bus.transport.put("kinbot/r1/goal", _goal(i))
    assert wait_until(lambda: _written(bus) >= 31, 60, 0.1)
    assert rec2.stop() == 0, rec2.output()

    assert out.read_bytes() == first  # the first part is untouched
    assert recording_parts(out) == [out, tmp_path / "run.1.mcap"]
    notes: list[str] = []
    xs = [
        codec.decode(r.payload)["x"]
        for r in iter_recording(out, on_note=notes.append)
        if r.key == "kinbot/r1/goal"
    ]
    assert xs == [float(i) for i in range(80)]
    assert len(notes) == 1 and notes[0].startswith(f"{out}: unfinished"), notes

    info = procs(PY, "-m", "services.recorder", "info", str(out))
    assert info.p.wait(60) == 0, info.output()
    text = info.output()
    assert f"parts: {out}, {tmp_path / 'run.1.mcap'}" in text, text
    assert "kinbot/r1/goal" in text and "Traceback" not in text, text
    goal = next(c for c in summarise(out)["channels"] if c["key"] == "kinbot/r1/goal")
    assert goal["messages"] == 80


def test_a_part_the_disk_refuses_is_left_readable_and_the_recording_goes_on(
    router, bus, procs, tmp_path
):
    """A file size limit (as a full disk does) makes a write fail inside the MCAP writer."""
    out = tmp_path / "small.mcap"
    rec = procs(
        "prlimit",
        "--fsize=200000",
        PY,
        "-m",
        "services.recorder",
        "record",
        "--out",
        str(out),
        *bus_args(router),
        "--set",
        "flush_interval_s=0.2",
    )
    rec.wait_for("recording", 60)
    assert wait_until(lambda: bus.alive("kinbot/r1/health/recorder"), 60)
    rng = np.random.default_rng(5)
    i = 0

    def blob() -> None:  # 20 kB that zstd cannot shrink, numbered
        nonlocal i
        bus.transport.put("kinbot/test/blob", i.to_bytes(4, "big") + rng.bytes(20_000))
        i += 1
        time.sleep(0.05)

    while len(recording_parts(out)) < 3:  # each part fills up to the limit and is left
        assert rec.p.poll() is None and i < 2000, rec.output()
        blob()
    last = i
    for _ in range(3):
        blob()
    assert wait_until(lambda: _written(bus) >= 3 + 5, 60, 0.2)
    st = _stats(bus)
    assert st["errors"] > 0 and any("OSError" in k for k in st.get("errors_by_kind", {})), st
    assert rec.stop() == 0, rec.output()
    log = rec.output()
    assert log.count("error in recorder write: OSError") <= 1, log  # logged once per kind
    assert f"recording goes on in {tmp_path / 'small.1.mcap'}" in log, log

    notes: list[str] = []
    got = [int.from_bytes(r.payload[:4], "big") for r in iter_recording(out, on_note=notes.append)]
    assert got == sorted(got) and got[-3:] == [last, last + 1, last + 2], got
    assert notes and all("unfinished" in n for n in notes), notes  # the parts left behind
    assert summarise(recording_parts(out)[-1])["notes"] == []  # the last part was finished
