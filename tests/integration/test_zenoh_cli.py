"""The `zenoh` command-line client with the project's msgpack codec, against a test router."""

import json
import subprocess
from pathlib import Path

import numpy as np

from tests.support import PY, open_bus, sync, wait_until

ZENOH = str(Path(PY).with_name("zenoh"))


def cli(router: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [ZENOH, "--mode", "client", "--connect", router, *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_put_goal_fills_defaults_and_validates(router, bus):
    got = []
    bus.subscribe("kinbot/r1/goal", "Goal", lambda m, k: got.append(m))
    rx_probe = open_bus(router)
    sync(rx_probe, bus)
    rx_probe.close()
    r = cli(
        router, "put", "-k", "kinbot/r1/goal", "--encoder", "msgpack", "-v", '{"x": 6.0, "y": 3.5}'
    )
    assert r.returncode == 0, r.stderr
    assert wait_until(lambda: got)
    (goal,) = got
    assert goal["x"] == 6.0 and goal["y"] == 3.5 and goal["tolerance_m"] == 0.1
    assert goal["stamp_ns"] > 0

    r = cli(
        router,
        "put",
        "-k",
        "kinbot/r1/goal",
        "--encoder",
        "msgpack",
        "-v",
        '{"x": "six", "y": 3.5}',
    )
    assert r.returncode != 0 and "data.x must be number" in r.stderr
    r = cli(router, "put", "-k", "kinbot/r1/goal", "--encoder", "msgpack", "-v", "{not json")
    assert r.returncode != 0 and "not JSON" in r.stderr
    assert len(got) == 1


def test_get_stats_prints_json_lines(router, bus, procs, tmp_path):
    from tests.support import bus_args

    rec = procs(
        PY,
        "-m",
        "services.recorder",
        "record",
        "--out",
        str(tmp_path / "r.mcap"),
        *bus_args(router),
    )
    rec.wait_for("recording")
    bus.queryable(
        "kinbot/r1/fake/stats",
        "Stats",
        lambda *_: {
            "stamp_ns": 1,
            "service": "fake",
            "robot": "r1",
            "uptime_s": 1.0,
            "messages_in": 0,
            "messages_out": 0,
            "rejected": 0,
            "errors": 0,
            "rejected_by_reason": {},
            "last_latency_ms": 0.0,
            "extra": {"image": np.zeros((480, 640), np.uint16)},
        },
    )
    assert wait_until(lambda: len(bus.get("kinbot/**/stats", "Stats", timeout_s=1)) == 2)
    r = cli(router, "get", "-s", "kinbot/**/stats", "--decoder", "msgpack")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert sorted(s["service"] for s in lines) == ["fake", "recorder"]
    fake = next(s for s in lines if s["service"] == "fake")
    assert fake["extra"]["image"] == {
        "ndarray": {"dtype": "<u2", "shape": [480, 640], "min": 0, "max": 0, "mean": 0.0}
    }
    assert len(r.stdout) < 2000  # arrays are summarised, not printed
