"""The recorder finishes its file within its stop budget, and a restarted recorder never
overwrites what the crashed one wrote: real recorder processes over a loopback router."""

from __future__ import annotations

import re
import signal
import threading
import time

import numpy as np
import pytest

from common import codec
from common.recording import RecordingError, iter_recording, recording_parts, summarise
from evaluation.demo.score import load
from tests.support import PY, bus_args, wait_until

# stop budgets (4.5 s to drain the queue, finish the file and close the session): a machine
# shared with another plant-timed test can spend them, so these never run beside one
pytestmark = pytest.mark.plant


def _start_recorder(procs, router, out, bus, *sets):
    args = [a for kv in sets for a in ("--set", kv)]
    rec = procs(
        PY, "-m", "services.recorder", "record", "--out", str(out), *bus_args(router), *args
    )
    rec.wait_for("recording", 60)
    assert wait_until(lambda: bus.alive("kinbot/r1/health/recorder"), 60)
    return rec


def _extra(bus) -> dict:
    """The recorder's own figures (written, queued, ...), or {} when it does not answer."""
    replies = bus.get("kinbot/r1/recorder/stats", "Stats", timeout_s=5.0)
    return next((r.msg["extra"] for r in replies if r.msg), {"written": 0, "queued": 0})


def _depth_frames(bus, stop: threading.Event) -> None:
    """640x480 depth frames as fast as the link takes them, `seq` counting from 0."""
    rng = np.random.default_rng(11)
    yy, xx = np.mgrid[0:480, 0:640]
    depth = (1500 + 3 * xx + 2 * yy + rng.integers(0, 30, (480, 640))).astype(np.uint16)
    msg = {
        "stamp_ns": 0,
        "seq": 0,
        "frame_id": "cam",
        "width": 640,
        "height": 480,
        "fx": 525.0,
        "fy": 525.0,
        "cx": 320.0,
        "cy": 240.0,
        "depth_mm": depth,
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.25, "forward_m": 0.0, "pitch_rad": 0.0},
    }
    seq = 0
    while not stop.is_set():
        bus.transport.put(
            "kinbot/r1/depth", codec.encode({**msg, "seq": seq, "stamp_ns": time.time_ns()})
        )
        seq += 1


def test_sigterm_with_a_backlog_of_depth_frames_leaves_a_finished_file(
    router, bus, procs, tmp_path
):
    out = tmp_path / "backlog.mcap"
    # a tiny drain budget: most of the backlog must be dropped for the file to be finished
    rec = _start_recorder(procs, router, out, bus, "stop_drain_s=0.2")
    stop = threading.Event()
    pub = threading.Thread(target=_depth_frames, args=(bus, stop), daemon=True)
    pub.start()
    try:
        # the writer falls behind full-rate 640x480 frames: a real backlog before the stop
        assert wait_until(lambda: _extra(bus)["queued"] >= 50, 120, 0.2), "no backlog built up"
        rec.signal(signal.SIGTERM)
        code = rec.p.wait(120)
    finally:
        stop.set()
        pub.join(60)
    log = rec.output()
    assert code == 0, log  # not the hard exit (3) that leaves the file unfinished
    dropped = re.search(r"dropped (\d+) of (\d+) messages queued at stop", log)
    assert dropped and int(dropped[1]) > 0, log
    wrote = re.search(r"wrote (\d+) messages", log)
    assert wrote, log

    info = procs(PY, "-m", "services.recorder", "info", str(out))
    assert info.p.wait(60) == 0, info.output()
    assert "unfinished" not in info.output() and "Traceback" not in info.output(), info.output()
    s = summarise(out)
    assert s["notes"] == [] and s["messages"] == int(wrote[1])
    # what was written is the start of what was sent, in order, nothing torn
    seqs = [codec.decode(m.payload)["seq"] for m in iter_recording(out)]
    assert seqs == list(range(len(seqs)))


def _goals(bus, first: int, n: int) -> None:
    for i in range(first, first + n):
        bus.publish("kinbot/r1/goal", "Goal", {"stamp_ns": time.time_ns(), "x": float(i), "y": 0.0})
        time.sleep(0.005)


def test_a_restarted_recorder_writes_the_next_part_and_readers_read_all_parts(
    router, bus, procs, tmp_path
):
    out = tmp_path / "mission.mcap"
    notes: list[str] = []

    def readable() -> int:
        try:
            return sum(1 for _ in iter_recording(out, on_note=notes.append))
        except RecordingError:  # nothing flushed yet
            return 0

    first = _start_recorder(procs, router, out, bus, "flush_interval_s=0.1")
    _goals(bus, 0, 100)
    # what the crashed recorder leaves is read while it is still being written
    assert wait_until(lambda: readable() >= 50, 60, 0.1)
    first.signal(signal.SIGKILL)
    first.p.wait(60)
    crashed = out.read_bytes()

    second = _start_recorder(procs, router, out, bus)
    assert "mission.mcap exists: recording to its next part" in second.output()
    _goals(bus, 100, 50)
    assert wait_until(lambda: _extra(bus)["written"] >= 50, 60, 0.1)
    assert second.stop(60) == 0, second.output()

    assert out.read_bytes() == crashed  # the crashed part is left as it was
    assert recording_parts(out) == [out, tmp_path / "mission.1.mcap"]
    notes.clear()
    xs = [codec.decode(m.payload)["x"] for m in iter_recording(out, on_note=notes.append)]
    n_first = len(xs) - 50
    assert n_first >= 50
    assert xs == [float(i) for i in range(n_first)] + [float(i) for i in range(100, 150)]
    assert len(notes) == 1 and "mission.mcap: unfinished" in notes[0], notes
    assert [g["x"] for _, g in load(out).goal] == xs  # a mission is scored over every part

    info = procs(PY, "-m", "services.recorder", "info", str(out))
    assert info.p.wait(60) == 0, info.output()
    text = info.output()
    assert f"{len(xs)} messages" in text and "mission.1.mcap" in text, text
    assert text.count("unfinished") == 1 and "Traceback" not in text, text
