"""`python -m evaluation.localiser evaluate` on MCAP recordings written like the recorder writes them."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common import codec
from common.geometry import wrap_angle
from common.gridmap import save_map_server
from common.recording import KeyWriter
from common.scanlog import events_at_stamps
from evaluation.localiser.scenarios import World, random_start
from evaluation.localiser.synthmap import rooms_and_corridor
from tests.support import PY, ROOT

T0_NS = 1_700_000_000_000_000_000
Record = tuple[str, dict[str, Any], int]  # key, message, log time


def evaluate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", "evaluation.localiser", "evaluate", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def write(path: Path, records: list[Record]) -> Path:
    with open(path, "wb") as f:
        w = KeyWriter(f)
        for key, msg, t in records:
            w.add(key, codec.encode(msg), t)
        w.finish()
    return path


def recording(robot: str, seed: int) -> list[Record]:
    """A turn in place, then facing the freest direction and driving up to 1.5 m: odometry every
    0.1 s, scans every 0.2 s (received 1 ms after their stamp), truth every 0.1 s."""
    grid = rooms_and_corridor()
    rng = np.random.default_rng(seed)
    world = World(grid, random_start(grid, rng), rng)
    out: list[Record] = []

    def take(steps: Any) -> None:
        for odom, scan in steps:
            stamp = T0_NS + odom["stamp_ns"]
            t = world.truth
            truth = {"stamp_ns": stamp, "x": float(t[0]), "y": float(t[1]), "theta": float(t[2])}
            out.append((f"kinbot/sim/{robot}/truth", truth, stamp))
            out.append((f"kinbot/{robot}/odom", {**odom, "stamp_ns": stamp}, stamp))
            if scan["seq"] % 2 == 0:
                out.append((f"kinbot/{robot}/scan", {**scan, "stamp_ns": stamp}, stamp + 1_000_000))

    take(world.turn(2 * math.pi))
    bearing, free = world.freest_bearing()
    take(world.turn(float(wrap_angle(bearing - float(world.truth[2])))))
    take(world.drive(max(0.5, min(1.5, free - 0.5))))
    return out


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[Record]]:
    tmp = tmp_path_factory.mktemp("mcap")
    map_yaml = save_map_server(rooms_and_corridor(), tmp / "map", "map")
    records = recording("r7", seed=5)
    return map_yaml, write(tmp / "run.mcap", records), records


def test_evaluate_scores_a_recording_against_the_simulator_truth(site):
    map_yaml, log, records = site
    p = evaluate("--map", str(map_yaml), "--log", str(log), "--robot", "r7", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    s = out["summary"]
    assert s["scans"] == sum(1 for k, _, _ in records if k.endswith("/scan"))
    assert s["converge_s"] is not None and s["converge_s"] < s["duration_s"]
    assert s["rms_pos_m"] < 0.1 and s["rms_theta_deg"] < 3.0
    assert s["final_err_m"] < 0.2 and s["final_err_deg"] < 5.0 and s["final_mode"] == "tracking"
    # the series is sampled once per second of log time, with errors against the truth
    ts = [row["t_s"] for row in out["series"]]
    assert ts == sorted(ts) and len(ts) >= int(s["duration_s"])
    assert all(row["err_m"] is not None for row in out["series"])


def test_evaluate_without_truth_still_runs_and_says_so(site, tmp_path):
    map_yaml, _, records = site
    log = write(tmp_path / "no_truth.mcap", [r for r in records if "/sim/" not in r[0]])
    p = evaluate("--map", str(map_yaml), "--log", str(log), "--robot", "r7", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)["summary"]
    assert s["converge_s"] is None and s["final_err_m"] is None and s["scans"] > 0


def test_evaluate_rejects_bad_recordings_naming_file_and_key(site, tmp_path):
    map_yaml, log, records = site
    # wrong robot: nothing of it in the recording
    p = evaluate("--map", str(map_yaml), "--log", str(log), "--robot", "r9")
    assert p.returncode == 2 and "no message on kinbot/r9/scan" in p.stderr, p.stderr
    # a payload that does not decode
    broken = tmp_path / "broken.mcap"
    with open(broken, "wb") as f:
        w = KeyWriter(f)
        for key, msg, t in records[:40]:
            w.add(key, codec.encode(msg), t)
        w.add("kinbot/r7/scan", b"\xc1 not msgpack", records[40][2])
        w.finish()
    p = evaluate("--map", str(map_yaml), "--log", str(broken), "--robot", "r7")
    assert p.returncode == 2
    assert str(broken) in p.stderr and "kinbot/r7/scan" in p.stderr, p.stderr
    # not an MCAP file at all; the file is left as it was
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap recording")
    p = evaluate("--map", str(map_yaml), "--log", str(junk))
    assert p.returncode == 2 and str(junk) in p.stderr, p.stderr
    assert junk.read_bytes() == b"not an mcap recording"


def test_scans_are_paired_with_odometry_and_truth_interpolated_at_their_stamp():
    def pose(stamp: int, x: float, theta: float = 0.0) -> dict[str, Any]:
        return {"stamp_ns": stamp, "x": x, "y": 0.0, "theta": theta}

    ms = 1_000_000
    scan = {"stamp_ns": 150 * ms, "ranges_m": np.ones(3, np.float32)}
    msgs = [
        ("kinbot/r1/odom", pose(100 * ms, 1.0)),
        ("kinbot/sim/r1/truth", pose(100 * ms, 5.0, 0.2)),
        ("kinbot/r1/scan", scan),  # received before the odometry after its stamp
        ("kinbot/r1/odom", pose(200 * ms, 2.0)),
        ("kinbot/sim/r1/truth", pose(200 * ms, 6.0, 0.4)),
        ("kinbot/r1/scan", {**scan, "stamp_ns": 900 * ms}),  # no odometry within 0.25 s
        ("kinbot/r1/odom", pose(1500 * ms, 3.0)),
        ("kinbot/r1/scan", {**scan, "stamp_ns": 1600 * ms}),  # after the last odometry
    ]
    evs = list(events_at_stamps(msgs, "r1"))
    assert [round(e.t_s, 3) for e in evs] == [0.15, 1.6]
    assert evs[0].odom == pytest.approx((1.5, 0.0, 0.0))
    assert evs[0].truth == pytest.approx((5.5, 0.0, 0.3))
    assert evs[1].odom == (3.0, 0.0, 0.0) and evs[1].truth is None


def test_evaluate_runs_the_services_filter_with_overrides(site):
    """The filter is the params file's `localiser.filter` block; --set changes one key and a
    bad key or value is refused naming it."""
    map_yaml, log, _ = site
    base = ("--map", str(map_yaml), "--log", str(log), "--robot", "r7", "--json")
    # the recording's scans are cast on the grid itself: no surface inset is the exact model
    p = evaluate(*base, "--set", "surface_inset_frac=0")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["summary"]["rms_pos_m"] < 0.1
    p = evaluate(*base, "--set", "no_such_key=1")
    assert p.returncode == 2 and "no_such_key" in p.stderr, p.stderr
    p = evaluate(*base, "--set", "surface_inset_frac=3")
    assert p.returncode == 2 and "surface_inset_frac" in p.stderr, p.stderr
