"""CARMEN logs laid out as corrected logs are: raw ODOM lines re-anchored on the corrected pose
after every scan, FLASER odom fields that repeat the corrected pose. Written here, small."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common.carmen import read_carmen_log
from common.geometry import wrap_angle
from common.gridmap import save_map_server
from common.odombuf import Pose, carry
from common.scanlog import ScanEvent
from evaluation.localiser.__main__ import main
from evaluation.localiser.raysim import CARMEN_LASER
from evaluation.localiser.scenarios import sim_log_events
from evaluation.localiser.synthmap import rooms_and_corridor

SCALE = 1.06  # raw odometry overstates every distance by 6 %
YAW_BIAS = 0.01  # rad of heading drift per scan


def _raw_step(a: Pose, b: Pose) -> Pose:
    """The drifting raw increment for the true motion a -> b, in a's robot frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    fx, fy = SCALE * (c * dx + s * dy), SCALE * (-s * dx + c * dy)
    return fx, fy, float(b[2] - a[2]) + YAW_BIAS


def _compose(p: Pose, d: Pose) -> Pose:
    c, s = math.cos(p[2]), math.sin(p[2])
    return p[0] + c * d[0] - s * d[1], p[1] + s * d[0] + c * d[1], p[2] + d[2]


def _flaser(r: np.ndarray, truth: Pose, ts: float) -> str:
    r = np.where(np.isfinite(r), r, 8.0)
    x, y, th = truth
    return (
        f"FLASER {r.size} "
        + " ".join(f"{v:.3f}" for v in r)
        + f" {x:.5f} {y:.5f} {th:.6f} {x:.5f} {y:.5f} {th:.6f} {ts:.6f} h {ts:.6f}"
    )


def write_corrected_log(path: Path, events: list[ScanEvent], coarse: bool = False) -> None:
    """Per scan: an ODOM line half-way and one at the scan's stamp (previous corrected pose +
    drifting raw increment), the FLASER with the corrected pose in both pose fields, then an
    ODOM line re-anchored on the corrected pose with stamp 0. The 2nd and 3rd real ODOM lines
    are swapped (a stamp going back); one last scan has no odometry near it."""
    lines = ["# corrected log"]
    truths = [e.truth for e in events]
    for k, ev in enumerate(events):
        assert ev.truth is not None
        ts = math.floor(ev.t_s) if coarse else ev.t_s
        if k == 0:
            lines.append(f"ODOM {ev.truth[0]} {ev.truth[1]} {ev.truth[2]} 0 0 0 {ts:.6f} h {ts}")
        else:
            prev, cur = truths[k - 1], ev.truth
            assert prev is not None
            mid = (
                (prev[0] + cur[0]) / 2,
                (prev[1] + cur[1]) / 2,
                prev[2] + wrap_angle(cur[2] - prev[2]) / 2,
            )
            tm = math.floor(ev.t_s) if coarse else (events[k - 1].t_s + ev.t_s) / 2
            for t, q in ((tm, mid), (ts, cur)):
                p = _compose(prev, _raw_step(prev, q))
                lines.append(f"ODOM {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 0 0 0 {t:.6f} h {t:.6f}")
        lines.append(_flaser(np.asarray(ev.scan["ranges_m"], np.float64), ev.truth, ts))
        x, y, th = ev.truth
        lines.append(f"ODOM {x:.6f} {y:.6f} {th:.6f} 0 0 0 0 h 0")
    odom = [i for i, line in enumerate(lines) if line.startswith("ODOM") and " 0 h 0" not in line]
    lines[odom[1]], lines[odom[2]] = lines[odom[2]], lines[odom[1]]
    last = events[-1]
    assert last.truth is not None
    t_end = math.floor(last.t_s) + 5.0 if coarse else last.t_s + 5.0
    lines.append(_flaser(np.asarray(last.scan["ranges_m"], np.float64), last.truth, t_end))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def corrected(tmp_path_factory):
    d = tmp_path_factory.mktemp("carmen")
    grid = rooms_and_corridor()
    events = sim_log_events(grid, 3, CARMEN_LASER, legs=1)
    log = d / "corrected.log"
    write_corrected_log(log, events)
    return save_map_server(grid, d, "site"), log, events


def test_motion_comes_from_the_raw_odom_lines(corrected):
    _, log, events = corrected
    r = read_carmen_log(log)
    assert r.odometry == "raw" and not r.coarse_stamps and not r.warnings
    assert r.scans_in == len(events) + 1 and r.scans_dropped == 1
    assert len(r.events) == len(events)
    assert r.odom_reordered == 1 and r.odom_frames == 1 + len(events)  # one per re-anchoring
    # every step between scans is the drifting raw increment, not the corrected one
    for a, b, ta, tb in zip(r.events, r.events[1:], events, events[1:], strict=False):
        assert ta.truth is not None and tb.truth is not None
        want = _compose(ta.truth, _raw_step(ta.truth, tb.truth))
        got = carry(ta.truth, a.odom, b.odom)
        assert got[0] == pytest.approx(want[0], abs=1e-4)
        assert got[1] == pytest.approx(want[1], abs=1e-4)
        assert wrap_angle(got[2] - want[2]) == pytest.approx(0, abs=1e-4)
    # chained, the raw odometry drifts from the truth; the FLASER fields are the truth
    p = events[0].truth
    for a, b in zip(r.events, r.events[1:], strict=False):
        p = carry(p, a.odom, b.odom)
    end = events[-1].truth
    assert math.hypot(p[0] - end[0], p[1] - end[1]) > 0.1
    perfect = read_carmen_log(log, odometry="flaser")
    for e in perfect.events:
        assert e.truth is not None and e.odom == pytest.approx(e.truth)


def test_evaluate_on_raw_odometry_reports_the_pairing_and_honest_figures(corrected, capsys):
    map_yaml, log, _ = corrected
    args = ["evaluate", "--map", str(map_yaml), "--log", str(log), "--json"]
    assert main([*args, "--seeds", "2"]) == 0
    cap = capsys.readouterr()
    assert "1 reordered" in cap.err and "1 dropped" in cap.err
    out = json.loads(cap.out)
    assert out["log"]["odometry"] == "raw" and out["log"]["scans_dropped"] == 1
    agg = out["aggregate"]
    assert agg["runs"] == 2 and agg["success"] == 2
    assert agg["min_within_frac"] > 0.95 and agg["false_conf"] == 0
    assert agg["median_converge_m"] is not None and agg["max_converge_s"] < 10
    for s in out["seeds"]:
        assert s["converge_scan"] < s["scans"] and s["max_pos_m"] >= s["rms_pos_m"]


def test_coarse_stamps_warn_and_figures_are_per_scan(corrected, tmp_path, capsys):
    map_yaml, _, events = corrected
    log = tmp_path / "coarse.log"
    write_corrected_log(log, events, coarse=True)
    r = read_carmen_log(log)
    assert r.coarse_stamps and "per scan" in r.warnings[0]
    assert main(["evaluate", "--map", str(map_yaml), "--log", str(log), "--json"]) == 0
    cap = capsys.readouterr()
    assert "warning:" in cap.err and "per scan" in cap.err
    s = json.loads(cap.out)["summary"]
    assert s["converge_s"] is None and s["longest_lost_s"] is None and s["duration_s"] is None
    assert s["converge_scan"] is not None and s["longest_lost_scans"] < 10
    assert s["within_frac"] > 0.9
