"""CARMEN input for the mapper: malformed ODOM / FLASER lines are counted and skipped (the
reader without skip_bad still refuses them), and `python -m services.mapper slam` (and the same
run as `python -m evaluation.slam slam`) writes a map folder, the trajectory and a PNG from a
log with bad lines in it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.carmen import read_carmen_log
from common.paths import ROOT
from common.scanlog import LogFormatError, write_carmen
from evaluation.slam.metrics import ate_rms
from evaluation.slam.simlog import OFFICE_LOOP_ROUTE, simulated_log, world_grid
from services.map_store.mapfolder import load_map_folder


def _flaser(n: int, x: float, ts: float) -> str:
    ranges = " ".join(["2.0"] * n)
    return f"FLASER {n} {ranges} {x} 0 0 {x} 0 0 {ts} host {ts}"


LINES = [
    "# a comment",
    "PARAM robot_use_laser on 1 host 1",
    "ODOM 0.0 0 0 0 0 0 1.0 host 1.0",
    _flaser(5, 0.0, 1.0),
    "ODOM 0.1 0 0 0 0 0 1.1 host 1.1",
    "ODOM 0.1 0 0",  # too few fields
    _flaser(5, 0.1, 1.1),
    "FLASER 5 2.0 2.0 oops 2.0 2.0 0.2 0 0 0.2 0 0 1.2 host 1.2",  # bad number
    "FLASER 7 2.0 2.0",  # fewer fields than n says
    "ODOM nan 0 0 0 0 0 1.15 host 1.15",  # not finite
    "ODOM 0.2 0 0 0 0 0 1.2 host 1.2",
    _flaser(5, 0.2, 1.2),
]


def test_malformed_lines_are_counted_and_skipped(tmp_path) -> None:
    log = tmp_path / "bad.log"
    log.write_text("\n".join(LINES) + "\n")
    r = read_carmen_log(log, skip_bad=True)
    assert r.bad_lines == 4
    assert r.report()["bad_lines"] == 4
    assert [round(ev.truth[0], 3) for ev in r.events] == [0.0, 0.1, 0.2]
    assert [round(ev.odom[0], 3) for ev in r.events] == [0.0, 0.1, 0.2]
    assert any(":6: ODOM needs" in w for w in r.warnings)  # file and line named
    with pytest.raises(LogFormatError, match=":6: ODOM needs"):
        read_carmen_log(log)


COMMANDS = ["services.mapper", "evaluation.slam"]


@pytest.mark.parametrize("module", COMMANDS)
def test_slam_command_on_a_carmen_log(tmp_path, module) -> None:
    events = simulated_log(world_grid("office_loop"), OFFICE_LOOP_ROUTE[:3], seed=1)
    log = tmp_path / "drive.log"
    write_carmen(log, events)
    with open(log, "a") as f:
        f.write("ODOM 1 2\nFLASER 3 1 1\n")
    out = tmp_path / "out"
    rc, stdout, stderr = _slam(module, log, out)
    assert rc == 0, stderr
    assert f"{len(events)} scans read, 2 malformed lines skipped" in stderr
    summary = json.loads(stdout)
    assert summary["scans"] == len(events)
    assert summary["log"]["bad_lines"] == 2
    loaded = load_map_folder(out)
    assert loaded.navigable.any()
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert rows.shape == (len(events), 4)
    truth = np.array([ev.truth for ev in events])
    odom = np.array([ev.odom for ev in events])
    assert ate_rms(rows[:, 1:], truth) < 0.5 * ate_rms(odom, truth)
    assert (out / "map.png").stat().st_size > 0


@pytest.mark.parametrize("module", COMMANDS)
def test_slam_command_refuses_a_missing_log(tmp_path, module) -> None:
    rc, _, stderr = _slam(module, tmp_path / "no.log", tmp_path / "out")
    assert rc == 2
    assert "no such log file" in stderr
    assert not (tmp_path / "out").exists()


def _slam(module: str, log: Path, out: Path) -> tuple[int, str, str]:
    """`python -m MODULE slam` in its own session (it starts no children; `run` kills it on
    timeout): (exit code, stdout, stderr)."""
    cmd = [sys.executable, "-m", module, "slam", "--log", str(log), "--out", str(out)]
    p = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, start_new_session=True
    )
    return p.returncode, p.stdout, p.stderr


def test_evaluate_a_drive_shorter_than_the_long_window(tmp_path, capsys) -> None:
    from evaluation.slam.__main__ import main

    events = simulated_log(world_grid("office_loop"), [(1.5, 1.25), (5.0, 1.25)], seed=1)
    log = tmp_path / "short.log"
    write_carmen(log, events)
    assert main(["evaluate", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "RPE 10 m n/a (drive too short)" in out and "RPE 1 m 0." in out
