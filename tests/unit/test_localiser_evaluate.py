"""`python -m evaluation.localiser evaluate` on short generated CARMEN logs."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from common.gridmap import save_map_server
from common.paths import ROOT
from common.scanlog import (
    LogFormatError,
    events_from_messages,
    read_carmen,
    write_carmen,
)
from evaluation.localiser.__main__ import main
from evaluation.localiser.raysim import CARMEN_LASER
from evaluation.localiser.scenarios import sim_log_events
from evaluation.localiser.synthmap import rooms_and_corridor


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    d = tmp_path_factory.mktemp("site")
    grid = rooms_and_corridor()
    map_yaml = save_map_server(grid, d, "site")
    log = d / "run.log"
    write_carmen(log, sim_log_events(grid, 3, CARMEN_LASER, legs=1))
    return map_yaml, log


def test_carmen_round_trip(site):
    _, log = site
    events = list(read_carmen(log))
    assert len(events) > 100
    ev = events[0]
    assert ev.truth is not None and len(ev.scan["ranges_m"]) == 181
    assert ev.scan["angle_increment"] == pytest.approx(np.pi / 180)
    assert np.isnan(ev.scan["ranges_m"]).any() or np.nanmax(ev.scan["ranges_m"]) < 8.0


def test_evaluate_json(site, capsys):
    map_yaml, log = site
    assert main(["evaluate", "--map", str(map_yaml), "--log", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    s = out["summary"]
    assert s["converge_s"] is not None and s["converge_s"] < 10
    assert s["rms_pos_m"] < 0.05 and s["rms_theta_deg"] < 2.0
    assert s["final_mode"] == "tracking" and s["longest_lost_s"] < 1.0
    assert out["series"][0]["mode"] == "global"
    assert [p["t_s"] for p in out["series"]] == sorted(p["t_s"] for p in out["series"])


def test_evaluate_text_as_a_process(site):
    map_yaml, log = site
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "evaluation.localiser",
            "evaluate",
            "--map",
            str(map_yaml),
            "--log",
            str(log),
            "--hint",
            "0",
            "0",
            "0",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert "rms_pos_m" in r.stdout and "converge_s" in r.stdout


def test_bad_log_line_is_named(site, tmp_path, capsys):
    map_yaml, _ = site
    bad = tmp_path / "bad.log"
    bad.write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 1.0 x 1.0 0 0 0 0 0 0 1.0 h 1.0\n")
    with pytest.raises(LogFormatError, match=r"bad.log:2"):
        list(read_carmen(bad))
    assert main(["evaluate", "--map", str(map_yaml), "--log", str(bad)]) == 2
    assert "bad.log:2" in capsys.readouterr().err


def test_bus_messages_pair_scans_with_latest_odometry_and_truth():
    scan = {
        "stamp_ns": 2_000_000_000,
        "angle_min": 0.0,
        "angle_increment": 0.1,
        "range_min_m": 0.5,
        "range_max_m": 5.5,
        "ranges_m": np.ones(3, np.float32),
    }
    msgs: list[tuple[str, dict[str, Any]]] = [
        ("kinbot/r1/scan", scan),  # before any odometry: skipped
        ("kinbot/r1/odom", {"x": 1.0, "y": 2.0, "theta": 0.5}),
        ("kinbot/sim/r1/truth", {"x": 1.1, "y": 2.1, "theta": 0.6}),
        ("kinbot/r1/scan", scan),
        ("kinbot/r2/scan", scan),  # another robot
    ]
    evs = list(events_from_messages(msgs, "r1"))
    assert len(evs) == 1
    assert evs[0].odom == (1.0, 2.0, 0.5) and evs[0].truth == (1.1, 2.1, 0.6)
    assert evs[0].t_s == pytest.approx(2.0)


def test_carmen_profile_changes_only_that_robot_s_filter():
    """deploy/localiser/carmen.yaml (`evaluate --params`) loads as the service's filter with
    the CARMEN robot's odometry noise and 8 m laser; the simulated robot's defaults stay."""
    from common import config
    from services.localiser.main import LocaliserServiceConfig

    prof = config.load(
        LocaliserServiceConfig, "localiser", ROOT / "deploy" / "localiser" / "carmen.yaml"
    ).filter
    sim = config.load(LocaliserServiceConfig, "localiser").filter
    assert prof.max_range_m == 8.0 and prof.kld.min_particles == 1000
    assert (prof.noise.alpha1, prof.noise.alpha2, prof.noise.alpha3, prof.noise.alpha4) == (
        0.2,
        0.05,
        0.6,
        0.02,
    )
    assert prof.random_inject_max == sim.random_inject_max == 0.0
    assert sim.noise.alpha3 < prof.noise.alpha3
