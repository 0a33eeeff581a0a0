"""Unplugging the serial adapter mid-motion: the firmware watchdog stops the wheels,
the link reports the fault, and reconnects by itself when the device comes back."""

from __future__ import annotations

import math
import time

import pytest

from common.waiting import Deadline
from services.motor_gateway.link import LinkConfig, MotorLink
from services.motor_gateway.protocol import Reason, State
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim
from tests.integration.test_link_motion import SAFETY_S, Watch, plant_runs

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant


def test_unplug_mid_motion_then_replug() -> None:
    sim = PlantSim(PlantConfig(seed=5))
    port = sim.start()
    w = Watch()
    link = MotorLink(LinkConfig(port=port, reconnect_s=0.1), on_state=w.on_state)
    link.start()
    try:
        w.wait(lambda m: m["link_ok"])
        link.forward(300, command_id=1)
        w.wait(lambda m: m["command_id"] == 1 and m["state"] == "moving" and m["travelled"] >= 10)
        t_unplug = sim.sim_time()
        sim.unplug()
        lost = w.wait(lambda m: not m["link_ok"])
        assert lost["state"] == "fault" and lost["reason"].startswith("link lost")
        end = Deadline(SAFETY_S)
        while (
            sim.snapshot().moving or sim.snapshot().fw_state == State.MOVING
        ) and not end.expired():
            time.sleep(0.01)
        snap = sim.snapshot()
        assert snap.fw_state == State.FAULT and snap.fw_reason == Reason.WATCHDOG
        cut = [e.t_s for e in sim.events_since(t_unplug, "drive") if e.value == 0]
        assert cut, "the motor drive was never cut"
        assert cut[0] - t_unplug <= 0.6
        at_rest = [e.t_s for e in sim.events_since(t_unplug, "moving") if e.value == 0]
        assert at_rest and at_rest[0] - t_unplug <= 0.6 + 0.25  # + braking to < 1 mm/s
        held = sim.truth()
        plant_runs(sim, 0.3)  # unplugged: no frames
        assert math.dist(held[:2], sim.truth()[:2]) < 0.001

        w.clear()
        sim.replug()
        back = w.wait(lambda m: m["link_ok"])
        assert back["state"] == "stopped" and back["reason"] == "reconnected"
        assert not sim.snapshot().moving
        x0, y0, _ = sim.truth()
        link.forward(20, command_id=2)
        done = w.wait(lambda m: m["command_id"] == 2 and m["state"] in ("done", "fault"))
        assert done["state"] == "done"
        while sim.snapshot().moving and not end.expired():
            time.sleep(0.01)
        assert abs(math.hypot(sim.truth()[0] - x0, sim.truth()[1] - y0) * 100 - 20) <= 1.2
        assert link.stats.reconnects == 2
    finally:
        link.stop()
        sim.stop()


def test_link_waits_for_a_missing_device(tmp_path) -> None:
    w = Watch()
    link = MotorLink(
        LinkConfig(port=str(tmp_path / "ttyNONE"), reconnect_s=0.05), on_state=w.on_state
    )
    link.start()
    try:
        link.forward(10, command_id=9)  # queued while blind: must never run later
        time.sleep(0.3)
        assert not link.state()["link_ok"]
        sim = PlantSim(PlantConfig(seed=1), link_path=tmp_path / "ttyNONE")
        sim.start()
        try:
            w.wait(lambda m: m["link_ok"])
            plant_runs(sim, 0.5, link)  # the forward would have been sent by now
            assert not sim.snapshot().moving
            assert sim.snapshot().fw_state in (State.IDLE, State.STOPPED)
        finally:
            sim.stop()
    finally:
        link.stop()
