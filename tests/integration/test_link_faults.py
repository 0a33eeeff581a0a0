"""A noisy line between the link and the firmware: 1 % of the bytes, each way, are
corrupted, dropped or preceded by an inserted byte (seeded). Over 100 commands, no
command ever moves the robot other than as commanded (plant truth), each one ends done
or faulted-and-stopped, and the link keeps working without a restart."""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import tempfile
import threading
import tty
from pathlib import Path

import pytest

from common.geometry import wrap_angle
from common.waiting import wait_until
from services.motor_gateway.link import LinkConfig, MotorLink
from services.motor_gateway.protocol import State
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim
from tests.integration.test_link_motion import SAFETY_S, Watch

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant


class FaultShim:
    """pty <-> pty forwarder that mangles bytes at `rate` (test only)."""

    def __init__(self, target: str, rate: float, seed: int) -> None:
        self.rate = rate
        self.rng = random.Random(seed)
        self.counts = {"corrupted": 0, "dropped": 0, "inserted": 0, "bytes": 0}
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self._dir = tempfile.TemporaryDirectory(prefix="kinbot-shim-")
        self.path = str(Path(self._dir.name) / "ttyNOISY")
        os.symlink(os.ttyname(self._slave), self.path)
        self.dev = os.open(target, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.dev)
        self._run = True
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def mangle(self, data: bytes) -> bytes:
        out = bytearray()
        for b in data:
            self.counts["bytes"] += 1
            r = self.rng.random()
            if r < self.rate / 3:
                out.append(b ^ self.rng.randint(1, 255))
                self.counts["corrupted"] += 1
            elif r < 2 * self.rate / 3:
                self.counts["dropped"] += 1
            elif r < self.rate:
                out += bytes((self.rng.randint(0, 255), b))
                self.counts["inserted"] += 1
            else:
                out.append(b)
        return bytes(out)

    def _loop(self) -> None:
        pairs = {self.master: self.dev, self.dev: self.master}
        while self._run:
            ready, _, _ = select.select(list(pairs), [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    continue
                if data:
                    with contextlib.suppress(BlockingIOError, OSError):
                        os.write(pairs[fd], self.mangle(data))

    def close(self) -> None:
        self._run = False
        self._t.join(timeout=2)
        for fd in (self.master, self._slave, self.dev):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._dir.cleanup()


def wait_rest(sim: PlantSim) -> None:
    def at_rest() -> bool:
        s = sim.snapshot()
        return not s.moving and s.fw_state != State.MOVING

    if not wait_until(at_rest, SAFETY_S, interval_s=0.01):
        raise AssertionError("robot did not come to rest")


def run_commands(rate: float, n: int, seed: int) -> tuple[dict, dict, MotorLink]:
    # 3x real time; the pty scales its byte timing with the plant (9600 baud in sim time)
    sim = PlantSim(PlantConfig(seed=seed, slip_std=0.005, speed_noise_std=0.03), time_scale=3.0)
    sim.start()
    shim = FaultShim(sim.port, rate=rate, seed=seed + 1)
    w = Watch()
    link = MotorLink(LinkConfig(port=shim.path), on_state=w.on_state)
    link.start()
    rng = random.Random(seed + 2)
    outcomes = {"done": 0, "fault": 0}
    try:
        w.wait(lambda m: m["link_ok"])
        for cid in range(1, n + 1):
            kind = rng.choice(["forward", "forward", "left", "right"])
            mag = rng.randint(4, 8) if kind == "forward" else rng.choice([15, 30])
            x0, y0, th0 = sim.truth()
            link.command(kind, mag, command_id=cid)
            m = w.wait(lambda m, c=cid: m["command_id"] == c and m["state"] in ("done", "fault"))
            wait_rest(sim)  # faulted-and-stopped: the wheels come to rest, firmware not moving
            outcomes[m["state"]] += 1
            x, y, th = sim.truth()
            dth = math.degrees(wrap_angle(th - th0))
            where = f"command {cid} {kind} {mag}: {m}"
            if kind == "forward":
                along = (x - x0) * math.cos(th0) + (y - y0) * math.sin(th0)
                across = -(x - x0) * math.sin(th0) + (y - y0) * math.cos(th0)
                assert abs(dth) <= 3.0 and abs(across) <= 0.01, where
                if m["state"] == "done":
                    assert abs(along * 100 - mag) <= 1.5, where
                else:
                    assert -0.5 <= along * 100 <= mag + 1.5, where
            else:
                turned = dth if kind == "left" else -dth
                assert math.hypot(x - x0, y - y0) <= 0.02, where
                if m["state"] == "done":
                    assert abs(turned - mag) <= 3.0, where
                else:
                    assert -1.0 <= turned <= mag + 3.0, where
        assert shim.counts["corrupted"] and shim.counts["dropped"] and shim.counts["inserted"]
        assert link.stats.resends > 0 and link.stats.rejected + link.stats.timeouts > 0
        # the same link, line now clean: works without a restart
        shim.rate = 0.0
        link.forward(10, command_id=10_000)
        m = w.wait(lambda m: m["command_id"] == 10_000 and m["state"] in ("done", "fault"))
        assert m["state"] == "done"
    finally:
        link.stop()
        shim.close()
        sim.stop()
    print(f"\nrate {rate}: outcomes {outcomes}, line {shim.counts}, link {link.stats}")
    return outcomes, shim.counts, link


@pytest.mark.slow
def test_hundred_commands_over_a_noisy_line() -> None:
    outcomes, _, _ = run_commands(0.01, 100, seed=21)
    assert outcomes["done"] >= 90


@pytest.mark.slow
def test_very_noisy_line_faults_stop_the_robot() -> None:
    """8 % of bytes mangled: some commands fault; each fault leaves the robot stopped."""
    outcomes, _, link = run_commands(0.08, 25, seed=5)
    assert outcomes["fault"] >= 1 and outcomes["done"] >= 1
    assert link.stats.faults >= outcomes["fault"]
