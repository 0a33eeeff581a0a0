"""Simulator + motor gateway as real processes: MotionCommands on the bus move the plant."""

import math
import signal
import threading
import time

import pytest

from common.geometry import wrap_angle
from tests.support import PY, bus_args, standing, truth_later, wait_until

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant

EXACT = ["--set", "slip_std=0", "--set", "speed_noise_std=0", "--set", "motor_mismatch_std=0"]


@pytest.fixture
def robot(router, bus, procs, tmp_path):
    sim = procs(
        PY,
        "-m",
        "services.sim",
        "run",
        *bus_args(router),
        *EXACT,
        "--set",
        f"link_path={tmp_path / 'uart'}",
    )
    sim.wait_for("firmware UART")
    gw = procs(PY, "-m", "services.motor_gateway", *bus_args(router))
    gw.wait_for("serial link")
    seen = {"truth": [], "state": [], "odom": []}
    lock = threading.Lock()

    def keep(name):
        def on(m, _k):
            with lock:
                seen[name].append(m)

        return on

    bus.subscribe("kinbot/sim/r1/truth", "Truth", keep("truth"))
    bus.subscribe("kinbot/r1/motor/state", "MotorState", keep("state"))
    bus.subscribe("kinbot/r1/odom", "Odometry", keep("odom"))
    assert wait_until(lambda: seen["truth"] and seen["state"] and seen["state"][-1]["link_ok"], 20)
    return seen


def _stands(seen):
    """The truth once the robot stands after the newest motor state, and an odometry sample
    from after that."""
    t = standing(seen["truth"], seen["state"][-1]["stamp_ns"])
    assert wait_until(lambda: seen["odom"][-1]["stamp_ns"] > t["stamp_ns"], 30)
    return t


def _run(bus, seen, cid, kind, magnitude):
    bus.publish(
        "kinbot/r1/motor/cmd", "MotionCommand", {"id": cid, "kind": kind, "magnitude": magnitude}
    )
    assert wait_until(
        lambda: seen["state"][-1]["command_id"] == cid and seen["state"][-1]["state"] == "done", 30
    )
    return _stands(seen)


def test_forward_and_turn_over_the_bus(bus, robot):
    seen = robot
    t0 = dict(seen["truth"][-1])
    t1 = _run(bus, seen, 1, "forward", 100)
    assert abs(math.hypot(t1["x"] - t0["x"], t1["y"] - t0["y"]) - 1.0) <= 0.012
    assert abs(seen["odom"][-1]["x"] - 1.0) <= 0.012  # odometry frame starts at the start pose
    t2 = _run(bus, seen, 2, "left", 90)
    turned = math.degrees(wrap_angle(t2["theta"] - t1["theta"]))
    assert abs(turned - 90) <= 3
    stamps = [o["stamp_ns"] for o in seen["odom"][-20:]]
    assert (stamps[-1] - stamps[0]) / 1e9 / 19 <= 0.1  # odometry at >= 10 Hz


def test_pause_stops_and_resume_finishes(bus, robot):
    seen = robot
    t0 = dict(seen["truth"][-1])
    bus.publish(
        "kinbot/r1/motor/cmd", "MotionCommand", {"id": 5, "kind": "forward", "magnitude": 150}
    )
    assert wait_until(
        lambda: seen["state"][-1]["state"] == "moving" and seen["state"][-1]["travelled"] >= 50, 30
    )
    bus.publish("kinbot/r1/motor/cmd", "MotionCommand", {"id": 6, "kind": "pause"})
    assert wait_until(lambda: seen["state"][-1]["state"] == "paused", 5)
    p1 = _stands(seen)
    p2 = truth_later(seen["truth"], 50)  # 1 s of simulation
    assert math.hypot(p2["x"] - p1["x"], p2["y"] - p1["y"]) < 0.005  # stopped
    assert 0.45 < math.hypot(p1["x"] - t0["x"], p1["y"] - t0["y"]) < 1.4
    bus.publish("kinbot/r1/motor/cmd", "MotionCommand", {"id": 7, "kind": "resume"})
    assert wait_until(lambda: seen["state"][-1]["state"] == "done", 30)
    t1 = _stands(seen)
    assert abs(math.hypot(t1["x"] - t0["x"], t1["y"] - t0["y"]) - 1.5) <= 0.012 * 2


def test_a_motion_is_stopped_when_the_navigator_dies(bus, robot, router, procs):
    seen = robot
    nav = procs(PY, "-m", "services.navigator", *bus_args(router), "--set", "site=lab")
    assert wait_until(lambda: bus.alive("kinbot/r1/health/navigator"), 60)
    t0 = dict(seen["truth"][-1])
    bus.publish(
        "kinbot/r1/motor/cmd", "MotionCommand", {"id": 9, "kind": "forward", "magnitude": 300}
    )
    assert wait_until(lambda: seen["state"][-1]["state"] == "moving", 10)
    nav.signal(signal.SIGKILL)  # no clean shutdown: only its session disappears
    assert wait_until(lambda: seen["state"][-1]["state"] == "stopped", 10), seen["state"][-1]
    p1 = _stands(seen)
    p2 = truth_later(seen["truth"], 50)  # 1 s of simulation
    assert math.hypot(p2["x"] - p1["x"], p2["y"] - p1["y"]) < 0.005  # standing
    assert math.hypot(p2["x"] - t0["x"], p2["y"] - t0["y"]) < 2.9  # far short of the 3 m asked


def test_a_motion_is_stopped_when_the_navigator_falls_silent(bus, robot):
    """The navigator's NavState stops coming (a cut link) while its health token may still be
    held here: the gateway stops the motion on its own limit, navigator_silence_s."""
    seen = robot
    beats = threading.Event()
    beats.set()
    done = threading.Event()

    def navigator_heartbeat() -> None:  # NavState at 4 Hz, as the navigator publishes it
        state = {"state": "driving", "goal": [6.0, 3.5], "goal_id": "g1", "segment": 0}
        while not done.is_set():
            if beats.is_set():
                bus.publish(
                    "kinbot/r1/nav/state",
                    "NavState",
                    {
                        **state,
                        "stamp_ns": time.time_ns(),
                        "segments": 1,
                        "progress": 0.0,
                        "reason": "",
                    },
                )
            done.wait(0.25)

    t = threading.Thread(target=navigator_heartbeat, daemon=True)
    t.start()
    try:
        bus.publish(
            "kinbot/r1/motor/cmd", "MotionCommand", {"id": 10, "kind": "forward", "magnitude": 300}
        )
        assert wait_until(lambda: seen["state"][-1]["state"] == "moving", 10)
        start = truth_later(seen["truth"], 0)
        later = truth_later(seen["truth"], 75)  # 1.5 s of simulation, longer than the limit
        assert seen["state"][-1]["state"] == "moving", seen["state"][-1]  # heard: drives on
        assert math.hypot(later["x"] - start["x"], later["y"] - start["y"]) > 0.1
        beats.clear()  # silent, with no session or token gone
        assert wait_until(lambda: seen["state"][-1]["state"] == "stopped", 10), seen["state"][-1]
        p1 = _stands(seen)
        p2 = truth_later(seen["truth"], 50)
        assert math.hypot(p2["x"] - p1["x"], p2["y"] - p1["y"]) < 0.005
    finally:
        done.set()
        t.join()
