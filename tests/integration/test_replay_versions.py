"""Replay of a recording made by another version: payloads that no longer match the current
schema of their key stay off the bus (counted in one summary line) unless asked for, and a
recording of foreign encodings is refused with a clear message. Real processes, loopback."""

from __future__ import annotations

import subprocess
from pathlib import Path

import msgpack
from mcap.writer import CompressionType, Writer

from tests.support import PY, ROOT, Heard, bus_args, wait_until

T0 = 1_700_000_000_000_000_000


def _odom(i: int, **change) -> bytes:
    msg = {
        "stamp_ns": T0 + i,
        "seq": i,
        "x": 0.1 * i,
        "y": 0.0,
        "theta": 0.0,
        "left_m": 0.0,
        "right_m": 0.0,
        "moving": True,
    }
    msg.update(change)
    return msgpack.packb({k: v for k, v in msg.items() if v is not None})


def old_recording(path: Path) -> list[tuple[str, bytes, bool]]:
    """A file as an older kinbot wrote it (publish_time = the message stamp, its own schema
    texts); returns [(key, payload, fits today's schema)] in file order."""
    msgs = [
        ("kinbot/r1/odom", _odom(0), True),
        ("kinbot/r1/odom", _odom(1, moving=None), False),  # a field the old version lacked
        ("kinbot/r1/odom", _odom(2, x=1e6), False),  # beyond today's coordinate bound
        ("kinbot/r1/odom", _odom(3, stamp_ns=-1), False),
        ("kinbot/r1/odom", _odom(4, heading=1.0), False),  # a field since removed
        ("kinbot/r1/goal", msgpack.packb({"stamp_ns": T0 + 5, "x": 1.0, "y": 2.0}), True),
        ("kinbot/r1/goal", b"\x93\x01", False),  # torn msgpack
        ("kinbot/r1/legacy", b'{"speed": 1}', False),  # JSON: not a kinbot encoding
        ("kinbot/test/free", b"anything", True),  # no schema today: nothing to check against
        ("kinbot/r1/odom", _odom(9), True),
    ]
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile="", library="kinbot 0.1")
        old = w.register_schema("Odometry", "jsonschema", b'{"type": "object"}')
        goal = w.register_schema("GoalV0", "jsonschema", b'{"type": "object"}')
        cids = {
            "kinbot/r1/odom": w.register_channel("kinbot/r1/odom", "msgpack", old),
            "kinbot/r1/goal": w.register_channel("kinbot/r1/goal", "msgpack", goal),
            "kinbot/r1/legacy": w.register_channel("kinbot/r1/legacy", "json", 0),
            "kinbot/test/free": w.register_channel("kinbot/test/free", "msgpack", 0),
        }
        for i, (key, payload, _ok) in enumerate(msgs):
            t = T0 + i * 20_000_000
            w.add_message(cids[key], log_time=t, data=payload, publish_time=T0 + i, sequence=i)
        w.finish()
    return msgs


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", "services.recorder", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        start_new_session=True,
    )


def _replay_and_collect(router: str, path: Path, *extra: str, expect: int):
    heard = Heard(router, "kinbot/r9/**", "kinbot/test/free")
    try:
        rp = run(
            "replay",
            str(path),
            "--rate",
            "10",
            "--remap",
            "kinbot/r1=kinbot/r9",
            *extra,
            *bus_args(router),
        )
        assert rp.returncode == 0 and "Traceback" not in rp.stderr, rp.stderr
        # the last recorded message fits: once it is in, anything sent before it is too
        assert wait_until(lambda: len(heard) >= expect, 60)
    finally:
        heard.close()
    return rp, [(k.replace("/r9/", "/r1/"), p) for k, p in heard.got()]


def test_replay_of_an_older_recording_publishes_only_what_fits_today(router, tmp_path):
    path = tmp_path / "old.mcap"
    msgs = old_recording(path)
    fits = [(k, p) for k, p, ok in msgs if ok]
    rp, got = _replay_and_collect(router, path, expect=len(fits))
    assert got == fits
    lines = [ln for ln in rp.stderr.splitlines() if "do not match the current schema" in ln]
    assert len(lines) == 1, rp.stderr
    line = lines[0]
    assert line.startswith("6 of 10 messages do not match"), line
    assert "not published (--publish-invalid sends them)" in line, line
    assert "kinbot/r9/odom: 4 schema" in line, line
    assert "kinbot/r9/goal: 1 codec" in line and "kinbot/r9/legacy: 1 encoding json" in line, line
    assert "recorded as GoalV0, the key now carries Goal" in rp.stderr, rp.stderr
    assert "kinbot/r9/legacy: message encoding 'json' is not 'msgpack'" in rp.stderr, rp.stderr
    assert f"replayed {len(fits)} messages" in rp.stderr, rp.stderr


def test_publish_invalid_sends_every_recorded_payload(router, tmp_path):
    path = tmp_path / "old.mcap"
    msgs = old_recording(path)
    rp, got = _replay_and_collect(router, path, "--publish-invalid", expect=len(msgs))
    assert got == [(k, p) for k, p, _ok in msgs]
    assert "published anyway" in rp.stderr and f"replayed {len(msgs)} messages" in rp.stderr


def test_a_recording_of_foreign_encodings_is_refused_with_what_it_holds(tmp_path):
    path = tmp_path / "ros.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="elsewhere")
        sid = w.register_schema(
            "tf2_msgs/msg/TFMessage", "ros2msg", b"geometry_msgs/TransformStamped[] transforms"
        )
        cid = w.register_channel("/tf", "cdr", sid)
        for i in range(3):
            w.add_message(cid, log_time=T0 + i, data=b"\x00\x01\x00\x00", publish_time=T0 + i)
        w.finish()
    rp = run("replay", str(path), "--connect", "tcp/127.0.0.1:1")
    assert rp.returncode == 2 and "Traceback" not in rp.stderr, rp.stderr
    assert rp.stderr.strip().splitlines()[-1] == (
        f"error: {path}: no kinbot messages to replay: every channel is encoded as cdr, not msgpack"
    ), rp.stderr
    info = run("info", str(path))
    assert info.returncode == 0, info.stderr
    assert "(encoded as cdr, not msgpack)" in info.stdout, info.stdout
