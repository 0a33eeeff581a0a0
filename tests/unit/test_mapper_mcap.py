"""The mapper reads an MCAP recording of ours (kinbot/<robot>/scan + odom, as the recorder
writes them) and maps it as it maps a CARMEN log."""

from __future__ import annotations

from common import codec
from common.recording import KeyWriter
from evaluation.slam.metrics import ate_rms
from evaluation.slam.simlog import OFFICE_LOOP_ROUTE, simulated_log, world_grid
from services.mapper.offline import read_log, run_slam

T0_NS = 1_700_000_000_000_000_000


def test_slam_on_an_mcap_recording(tmp_path) -> None:
    events = simulated_log(world_grid("office_loop"), OFFICE_LOOP_ROUTE[:3], seed=2)
    path = tmp_path / "drive.mcap"
    with open(path, "wb") as f:
        w = KeyWriter(f)
        for k, ev in enumerate(events):
            stamp = T0_NS + round(ev.t_s * 1e9)
            x, y, th = ev.odom
            odom = {"stamp_ns": stamp, "seq": k, "x": x, "y": y, "theta": th}
            odom |= {"left_m": 0.0, "right_m": 0.0, "moving": True}
            assert ev.truth is not None
            truth = dict(zip(("x", "y", "theta"), ev.truth, strict=True)) | {"stamp_ns": stamp}
            w.add("kinbot/sim/r2/truth", codec.encode(truth), stamp)
            w.add("kinbot/r2/odom", codec.encode(odom), stamp)
            w.add("kinbot/r2/scan", codec.encode({**ev.scan, "stamp_ns": stamp}), stamp + 1000)
        w.finish()
    log = read_log(path, robot="r2")
    assert log.kind == "mcap"
    assert len(log.events) == len(events)
    run = run_slam(log.events)
    assert run.truth is not None
    assert ate_rms(run.trajectory[:, 1:], run.truth) < 0.5 * ate_rms(run.odometry, run.truth)
