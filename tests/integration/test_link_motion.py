"""Motor link over a real pty to the plant running the real firmware: motions end where
the plant's ground truth says they should."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from common.geometry import wrap_angle
from common.waiting import Deadline, wait_until
from services.motor_gateway.link import CommandError, LinkConfig, MotorLink
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant

COUNT_CM = 47.123 / 40  # thesis: encoder odometry error < 1.2 cm per movement
SAFETY_S = 30.0  # only guards against a hang; never a performance limit


class Watch:
    """Collects MotorState/Odometry callbacks and waits on them."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.states: list[dict] = []
        self.odom: list[dict] = []

    def on_state(self, m: dict) -> None:
        with self.cv:
            self.states.append(m)
            self.cv.notify_all()

    def on_odom(self, m: dict) -> None:
        with self.cv:
            self.odom.append(m)
            self.cv.notify_all()

    def wait(self, pred: Callable[[dict], bool]) -> dict:
        end = Deadline(SAFETY_S)
        with self.cv:
            while True:
                for m in reversed(self.states):
                    if pred(m):
                        return m
                if end.expired():
                    raise AssertionError(f"no such state; last: {self.states[-3:]}")
                self.cv.wait(end.remaining())

    def clear(self) -> None:
        with self.cv:
            self.states.clear()


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[PlantSim, MotorLink, Watch]]:
    sim = PlantSim(
        PlantConfig(seed=11, slip_std=0.005, speed_noise_std=0.03, motor_mismatch_std=0.02)
    )
    port = sim.start()
    w = Watch()
    link = MotorLink(LinkConfig(port=port), on_state=w.on_state, on_odom=w.on_odom)
    link.start()
    w.wait(lambda m: m["link_ok"])
    yield sim, link, w
    link.stop()
    sim.stop()


def plant_runs(sim: PlantSim, dt_s: float, link: MotorLink | None = None) -> None:
    """Return once `dt_s` of the plant's own time has passed and (given a `link`) the link has
    sent the firmware two more frames, so it has acted on what it was told before."""
    t0 = sim.snapshot().t_s
    frames = link.stats.frames_sent + 2 if link is not None else 0

    def sent() -> int:
        return link.stats.frames_sent if link is not None else 0

    end = time.monotonic() + SAFETY_S
    while sim.snapshot().t_s < t0 + dt_s or sent() < frames:
        assert time.monotonic() < end, "the plant or the link stopped"
        time.sleep(0.01)


def finish(sim: PlantSim, w: Watch, command_id: int) -> dict:
    m = w.wait(lambda m: m["command_id"] == command_id and m["state"] in ("done", "fault"))
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    return m


def test_forward_100cm(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    o0 = link.odometry()
    link.forward(100, command_id=1)
    m = finish(sim, w, 1)
    assert m["state"] == "done" and m["reason"] == "target reached"
    assert m["travelled"] in (100, 101) and m["target"] == 100 and m["link_ok"]
    x, y, _ = sim.truth()
    assert abs(math.hypot(x - x0, y - y0) * 100 - 100) <= COUNT_CM
    o = link.odometry()
    assert abs(math.hypot(o["x"] - o0["x"], o["y"] - o0["y"]) * 100 - 100) <= COUNT_CM
    assert o["left_m"] > o0["left_m"] + 0.98 and o["right_m"] > o0["right_m"] + 0.98


@pytest.mark.parametrize(("kind", "sign", "cid"), [("left", 1, 2), ("right", -1, 3)])
def test_turn_90(rig: tuple[PlantSim, MotorLink, Watch], kind: str, sign: int, cid: int) -> None:
    sim, link, w = rig
    x0, y0, th0 = sim.truth()
    odom0 = link.odometry()["theta"]
    link.command(kind, 90, command_id=cid)
    m = finish(sim, w, cid)
    assert m["state"] == "done"
    x, y, th = sim.truth()
    turned = math.degrees(wrap_angle(th - th0)) * sign
    assert abs(turned - 90) <= 3.0
    assert math.hypot(x - x0, y - y0) < 0.02
    odom_turned = math.degrees(wrap_angle(link.odometry()["theta"] - odom0))
    assert abs(odom_turned * sign - 90) <= 4.0


def test_pause_stops_wheels_and_resume_finishes(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    link.forward(100, command_id=4)
    w.wait(lambda m: m["command_id"] == 4 and m["state"] == "moving" and m["travelled"] >= 30)
    t_pause = sim.sim_time()
    link.pause()
    w.wait(lambda m: m["command_id"] == 4 and m["state"] == "paused")
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    drive_off = [e for e in sim.events_since(t_pause, "drive") if e.value == 0]
    assert drive_off, "pause did not cut the motor drive"
    held = sim.truth()
    plant_runs(sim, 0.6, link)  # longer than the firmware watchdog: polls keep the link alive
    assert math.dist(sim.truth()[:2], held[:2]) < 0.001  # braking decays exponentially
    snap = sim.snapshot()
    assert snap.fw_state == 2  # paused, not a watchdog fault
    d_paused = math.hypot(held[0] - x0, held[1] - y0) * 100
    assert 25 < d_paused < 90
    link.resume()
    m = finish(sim, w, 4)
    assert m["state"] == "done"
    x, y, _ = sim.truth()
    assert abs(math.hypot(x - x0, y - y0) * 100 - 100) <= COUNT_CM


def test_stop_mid_motion(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    link.forward(200, command_id=5)
    w.wait(lambda m: m["command_id"] == 5 and m["travelled"] >= 10)
    link.halt()
    w.wait(lambda m: m["state"] == "stopped")
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    d = math.hypot(sim.truth()[0] - x0, sim.truth()[1] - y0) * 100
    assert 10 <= d < 60
    link.resume()  # nothing to resume after a stop
    plant_runs(sim, 0.3, link)
    assert not sim.snapshot().moving


def test_turns_sent_right_after_a_stop_at_speed_keep_the_odometry_heading(
    rig: tuple[PlantSim, MotorLink, Watch],
) -> None:
    """The encoders have one channel: the firmware counts a wheel's edges in the direction of
    its last drive. A turn sent the moment a forward drive is stopped at full speed reverses a
    wheel while it still coasts; the link waits for the wheels to rest first, so the odometry
    turns what the robot turned, within two counts of one wheel (3.75 degrees: the encoders'
    phase where the turn starts and where it ends; without the wait: up to 5.4 degrees more,
    on the side the turn goes)."""
    sim, link, w = rig
    errors = []
    for i, kind in enumerate(["right", "left"] * 3):
        cid = 40 + 3 * i
        link.forward(100, command_id=cid)
        w.wait(lambda m, c=cid: m["command_id"] == c and m["state"] == "moving")
        plant_runs(sim, 0.6)  # at full speed, heading steady
        th0, o0 = sim.truth()[2], link.odometry()["theta"]
        link.command("stop", command_id=cid + 1)
        link.command(kind, 90, command_id=cid + 2)
        assert finish(sim, w, cid + 2)["state"] == "done"
        odom_turn = wrap_angle(link.odometry()["theta"] - o0)
        errors.append(math.degrees(wrap_angle(odom_turn - wrap_angle(sim.truth()[2] - th0))))
    two_counts_deg = math.degrees(2 * COUNT_CM / 100 / LinkConfig(port="").track_m)
    assert max(abs(e) for e in errors) <= two_counts_deg, errors
    assert link.stats.unsettled == 0


def test_bad_commands_are_named(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    _, link, _ = rig
    with pytest.raises(CommandError, match="kind"):
        link.command("backward", 10)
    with pytest.raises(CommandError, match="magnitude"):
        link.command("forward", 70000)


def test_pause_right_after_command_then_resume(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    """The pause may land before the commit (motion held) or after it (motion paused):
    either way the robot holds still until resume, then completes the distance."""
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    link.forward(30, command_id=6)
    link.pause()
    w.wait(lambda m: m["command_id"] == 6 and m["state"] == "paused")
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    held = sim.truth()
    plant_runs(sim, 0.3, link)
    assert math.dist(held[:2], sim.truth()[:2]) < 0.001
    assert math.hypot(held[0] - x0, held[1] - y0) < 0.05
    link.resume()
    m = finish(sim, w, 6)
    assert m["state"] == "done"
    x, y, _ = sim.truth()
    assert abs(math.hypot(x - x0, y - y0) * 100 - 30) <= COUNT_CM


def test_stop_right_after_command(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    w.clear()
    link.forward(50, command_id=7)
    link.halt()
    w.wait(lambda m: m["state"] == "stopped")
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    plant_runs(sim, 0.2, link)
    assert math.hypot(sim.truth()[0] - x0, sim.truth()[1] - y0) < 0.05
    assert not sim.snapshot().moving


def test_queued_motions_run_in_order(rig: tuple[PlantSim, MotorLink, Watch]) -> None:
    sim, link, w = rig
    x0, y0, th0 = sim.truth()
    link.forward(20, command_id=8)
    link.left(90, command_id=9)
    link.forward(10, command_id=10)
    for cid in (8, 9):
        assert finish(sim, w, cid)["state"] == "done"
    assert finish(sim, w, 10)["state"] == "done"
    x, y, th = sim.truth()
    # 20 cm ahead, then 10 cm to the left of the start heading
    ex = x0 + 0.2 * math.cos(th0) - 0.1 * math.sin(th0)
    ey = y0 + 0.2 * math.sin(th0) + 0.1 * math.cos(th0)
    assert math.hypot(x - ex, y - ey) < 0.03
    assert abs(math.degrees(wrap_angle(th - th0)) - 90) <= 3.0


def test_a_persons_stop_outranks_resumes_and_holds_new_motions_until_released(
    rig: tuple[PlantSim, MotorLink, Watch],
) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    link.forward(60, command_id=11)
    w.wait(lambda m: m["command_id"] == 11 and m["state"] == "moving" and m["travelled"] >= 10)
    link.hold("console")
    w.wait(lambda m: m["state"] == "paused" and m["held_by"] == "console")
    wait_until(lambda: not sim.snapshot().moving, SAFETY_S, interval_s=0.01)
    held = sim.truth()
    link.resume()  # what the navigator or the obstacle watch would send: ignored while held
    link.forward(20, command_id=12)  # queued behind the held motion
    plant_runs(sim, 0.5, link)
    assert math.dist(held[:2], sim.truth()[:2]) < 0.001
    assert link.state()["state"] == "paused" and link.stats.held_resumes == 1
    link.release()
    assert finish(sim, w, 11)["state"] == "done"
    assert finish(sim, w, 12)["state"] == "done"
    x, y, _ = sim.truth()
    assert abs(math.hypot(x - x0, y - y0) * 100 - 80) <= 2 * COUNT_CM
    assert link.state()["held_by"] == ""


def test_a_stop_held_while_idle_keeps_the_next_motion_paused_until_released(
    rig: tuple[PlantSim, MotorLink, Watch],
) -> None:
    sim, link, w = rig
    x0, y0, _ = sim.truth()
    link.hold("operator")
    link.forward(20, command_id=13)
    w.wait(lambda m: m["command_id"] == 13 and m["state"] == "paused")
    plant_runs(sim, 0.5, link)
    assert math.hypot(sim.truth()[0] - x0, sim.truth()[1] - y0) < 0.001
    link.halt()  # a stop still goes through, and the hold stays
    w.wait(lambda m: m["state"] == "stopped")
    link.forward(20, command_id=14)
    w.wait(lambda m: m["command_id"] == 14 and m["state"] == "paused")
    link.release()
    assert finish(sim, w, 14)["state"] == "done"
    x, y, _ = sim.truth()
    assert abs(math.hypot(x - x0, y - y0) * 100 - 20) <= COUNT_CM
