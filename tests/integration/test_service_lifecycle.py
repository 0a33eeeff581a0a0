"""A real service process: liveliness, stats, and clean exit on SIGTERM/SIGINT."""

import signal
import time

import pytest

from tests.support import PY, bus_args, wait_until


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_within_2s_and_withdraws_liveliness(router, bus, procs, tmp_path, sig):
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
    assert wait_until(lambda: bus.alive("kinbot/r1/health/*") == ["kinbot/r1/health/recorder"])
    (stats,) = bus.get("kinbot/r1/recorder/stats", "Stats")
    assert stats.msg["service"] == "recorder" and stats.msg["robot"] == "r1"
    t0 = time.monotonic()
    rec.p.send_signal(sig)
    rc = rec.p.wait(5)
    assert time.monotonic() - t0 < 2.0
    assert rc == 0, rec.output()
    assert "stopped" in rec.output()
    assert wait_until(lambda: bus.alive("kinbot/r1/health/*") == [])


def test_bad_config_is_a_clear_error(router, procs, tmp_path):
    p = procs(
        PY,
        "-m",
        "services.recorder",
        "record",
        "--out",
        str(tmp_path / "r.mcap"),
        "--set",
        "flush_every=3",
        *bus_args(router),
    )
    assert p.p.wait(20) == 2
    assert "unknown key(s) flush_every" in p.output()
