"""`python -m services.sim.plant_main` as a process: prints its device, serves the link,
exits cleanly on SIGTERM."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from common.paths import ROOT
from services.motor_gateway.link import LinkConfig, MotorLink
from tests.integration.test_link_motion import Watch
from tests.support import wait_until

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant


def test_plant_main_process(tmp_path: Path) -> None:
    dev = tmp_path / "ttyROBOT"
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.sim.plant_main", "--seed", "4", "--link", str(dev)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        assert line == str(dev) and dev.is_symlink()
        w = Watch()
        link = MotorLink(LinkConfig(port=line), on_state=w.on_state, on_odom=w.on_odom)
        link.start()
        try:
            w.wait(lambda m: m["link_ok"])  # commands queued while not connected are dropped
            link.forward(15, command_id=1)
            m = w.wait(lambda m: m["command_id"] == 1 and m["state"] in ("done", "fault"))
            assert m["state"] == "done" and m["travelled"] in (15, 16)
            n = len(w.odom)

            def still() -> bool:  # three polls after the stop with the same wheel counts
                last = w.odom[n:][-3:]
                wheels = [(o["left_m"], o["right_m"]) for o in last]
                return len(last) == 3 and wheels.count(wheels[0]) == 3

            assert wait_until(still, 30), w.odom[n:]
            o = link.odometry()
            assert abs(math.hypot(o["x"], o["y"]) * 100 - 15) <= 1.2
        finally:
            link.stop()
        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert not dev.exists()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
