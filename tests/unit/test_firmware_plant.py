"""The plant running the real firmware core, driven with frames directly (no pty)."""

from __future__ import annotations

import math

import pytest

from services.motor_gateway.protocol import (
    Frame,
    FrameType,
    Mode,
    Parser,
    Reason,
    State,
    commit_for,
    encode,
)
from services.sim.firmware_lib import Firmware
from services.sim.firmware_lib import Mode as FirmwareMode
from services.sim.plant import Plant, PlantConfig

COUNT_CM = 47.123 / 40


def start(p: Plant, motion: Frame) -> None:
    p.rx(encode(motion))
    p.rx(encode(commit_for(motion)))
    p.tx()


def settle(p: Plant, limit_s: float = 10.0) -> None:
    for _ in range(int(limit_s / p.dt)):
        p.step()
        if p.fw.state != State.MOVING and not p.moving:
            return
    raise AssertionError("plant did not settle")


def noisy(seed: int) -> PlantConfig:
    return PlantConfig(
        seed=seed, watchdog_ms=0, slip_std=0.01, speed_noise_std=0.05, motor_mismatch_std=0.03
    )


@pytest.mark.parametrize("seed", range(8))
def test_forward_100cm_within_encoder_resolution(seed: int) -> None:
    p = Plant(noisy(seed), pose=(1.0, 2.0, 0.5))
    start(p, Frame(FrameType.FORWARD, 1, 100))
    settle(p)
    d_cm = math.hypot(p.x - 1.0, p.y - 2.0) * 100
    assert abs(d_cm - 100) <= COUNT_CM
    assert p.fw.state == State.DONE
    assert p.fw.reason == Reason.REACHED


@pytest.mark.parametrize("seed", range(8))
def test_turns_90_within_3_deg(seed: int) -> None:
    p = Plant(noisy(100 + seed))
    kind = FrameType.LEFT if seed % 2 else FrameType.RIGHT
    start(p, Frame(kind, 1, 90))
    settle(p)
    turned = math.degrees(p.theta) * (1 if kind == FrameType.LEFT else -1)
    assert abs(turned - 90) <= 3.0
    assert math.hypot(p.x, p.y) < 0.02  # in place


def test_same_seed_same_run() -> None:
    runs = []
    for _ in range(2):
        p = Plant(noisy(7))
        start(p, Frame(FrameType.FORWARD, 1, 50))
        settle(p)
        runs.append(p.pose)
    assert runs[0] == runs[1]


def test_watchdog_stops_plant_without_frames() -> None:
    p = Plant(PlantConfig(seed=3))  # default watchdog 500 ms
    start(p, Frame(FrameType.FORWARD, 1, 500))
    p.run(0.3)
    assert p.moving
    t_last = 0.0  # the commit was the last valid frame, at t=0
    while p.fw.state == State.MOVING:
        p.step()
    assert p.fw.state == State.FAULT and p.fw.reason == Reason.WATCHDOG
    assert p.t_s - t_last <= 0.5 + 1 / 24 + 1e-9
    p.run(0.3)
    assert not p.moving


def test_blocked_wheels_fault_as_stall() -> None:
    p = Plant(PlantConfig(seed=1, watchdog_ms=0))
    p.gain = [0.0, 0.0]
    start(p, Frame(FrameType.FORWARD, 1, 100))
    p.run(1.3)
    assert p.fw.state == State.FAULT and p.fw.reason == Reason.STALL


def test_teleport_moves_truth_not_encoders() -> None:
    p = Plant(PlantConfig(seed=1, watchdog_ms=0), pose=(0.5, -1.0, math.pi / 2))
    assert p.pose == (0.5, -1.0, math.pi / 2)
    before = (p.fw.count(0), p.fw.count(1))
    p.teleport(3.0, 4.0, -1.0)
    p.run(0.2)
    assert p.pose == (3.0, 4.0, -1.0)
    assert (p.fw.count(0), p.fw.count(1)) == before
    start(p, Frame(FrameType.FORWARD, 1, 20))
    settle(p)
    assert p.x == pytest.approx(3.0 + 0.2 * math.cos(-1.0), abs=0.015)
    assert p.y == pytest.approx(4.0 + 0.2 * math.sin(-1.0), abs=0.015)


def test_top_speed_and_encoder_rate() -> None:
    """100 % duty is not reachable through the controller (70 % clamp); at the clamp the
    wheels run at ~0.35 m/s and the encoders tick once per 1.178 cm."""
    p = Plant(PlantConfig(seed=2, watchdog_ms=0))
    start(p, Frame(FrameType.FORWARD, 1, 1000))
    p.run(1.0)
    assert p.vel[0] == pytest.approx(0.35, abs=0.03)
    travelled_cm = 0.5 * (p.wheel_m[0] + p.wheel_m[1]) * 100
    counts = 0.5 * (p.fw.count(0) + p.fw.count(1))
    assert counts == pytest.approx(travelled_cm / COUNT_CM, abs=1.0)


def test_thesis_mode_starts_without_commit() -> None:
    p = Plant(PlantConfig(seed=1, mode=FirmwareMode.THESIS))
    p.rx(encode(Frame(FrameType.FORWARD, 0, 30), Mode.THESIS))
    assert Parser(Mode.THESIS).feed(p.tx()) == [Frame(FrameType.FORWARD, 0, 30)]
    settle(p)
    assert math.hypot(p.x, p.y) * 100 == pytest.approx(30, abs=COUNT_CM)


def test_bad_config_is_named() -> None:
    with pytest.raises(ValueError, match=r"PlantConfig\.track_m"):
        PlantConfig(track_m=0)


def test_firmware_instances_are_independent() -> None:
    a, b = Firmware(watchdog_ms=0), Firmware(watchdog_ms=0)
    m = Frame(FrameType.FORWARD, 1, 10)
    a.rx(encode(m) + encode(commit_for(m)), 0)
    assert a.state == State.MOVING and b.state == State.IDLE


def test_twist_is_the_body_motion_the_wheels_make() -> None:
    """The body's (v, omega) from the wheels, against the pose it integrates to over 50 ms."""
    for kind in (FrameType.FORWARD, FrameType.LEFT):
        p = Plant(PlantConfig(seed=2, watchdog_ms=0))
        start(p, Frame(kind, 1, 100 if kind == FrameType.FORWARD else 180))
        for _ in range(int(0.5 / p.dt)):  # up to speed
            p.step()
        (x0, y0, th0), (v, w) = p.pose, p.twist
        steps = int(0.05 / p.dt)
        for _ in range(steps):
            p.step()
        dt = steps * p.dt
        assert math.hypot(p.x - x0, p.y - y0) / dt == pytest.approx(abs(v), abs=0.01)
        assert (p.theta - th0) / dt == pytest.approx(w, rel=0.05, abs=0.01)
        assert (abs(v) > 0.1) == (kind == FrameType.FORWARD)
        assert (abs(w) > 0.3) == (kind == FrameType.LEFT)
