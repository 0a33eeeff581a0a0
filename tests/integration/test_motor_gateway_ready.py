"""The motor gateway's readiness: `port: auto` waits for the simulator however late it comes,
never opens a device it was not given, and its health token follows the serial link."""

import math
import signal
import threading

import pytest

from tests.support import PY, bus_args, standing, wait_until

# the plant runs in real time at the line's byte rate: no other test beside it
pytestmark = pytest.mark.plant

HEALTH = "kinbot/r1/health/motor_gateway"
SERIAL = "kinbot/sim/r1/serial"
EXACT = ["--set", "slip_std=0", "--set", "speed_noise_std=0", "--set", "motor_mismatch_std=0"]


def stats(bus):
    replies = bus.get("kinbot/r1/motor_gateway/stats", "Stats", timeout_s=5.0)
    msgs = [r.msg for r in replies if r.msg is not None]
    return msgs[0] if msgs else None


def start_sim(procs, router, link):
    sim = procs(
        PY, "-m", "services.sim", "run", *bus_args(router), *EXACT, "--set", f"link_path={link}"
    )
    sim.wait_for("firmware UART", 120)
    return sim


def healthy(bus):
    return bus.alive(HEALTH) == [HEALTH]


def count_lookups(bus):
    """The gateway's questions for the simulator's pty, counted by a queryable that answers
    none of them (as if no simulator were there); `lookups[0]` is the count."""
    lookups = [0]

    def on(_req, _key, _params):
        lookups[0] += 1

    bus.queryable(SERIAL, "SerialPort", on)
    return lookups


def test_gateway_started_before_the_simulator_becomes_ready_and_drives(
    router, bus, procs, tmp_path
):
    lookups = count_lookups(bus)
    gw = procs(PY, "-m", "services.motor_gateway", *bus_args(router))
    assert wait_until(lambda: (s := stats(bus)) is not None and SERIAL in s["waiting_for"], 60)
    # the simulator comes late: after three unanswered lookups the gateway is still waiting
    assert wait_until(lambda: lookups[0] >= 3, 60)
    st = stats(bus)
    assert st is not None and not st["ready"] and SERIAL in st["waiting_for"], st
    assert not healthy(bus)

    start_sim(procs, router, tmp_path / "uart")
    sim_health = "kinbot/r1/health/sim"  # world loaded, pty open, truth flowing
    assert wait_until(lambda: bus.alive(sim_health) == [sim_health], 60)
    assert wait_until(lambda: healthy(bus), 60), gw.output()
    st = stats(bus)
    assert st["ready"] and st["waiting_for"] == "" and st["extra"]["port"] == str(tmp_path / "uart")

    truth, states = [], []
    lock = threading.Lock()

    def keep(into):
        def on(m, _k):
            with lock:
                into.append(m)

        return on

    bus.subscribe("kinbot/sim/r1/truth", "Truth", keep(truth))
    bus.subscribe("kinbot/r1/motor/state", "MotorState", keep(states))
    assert wait_until(lambda: truth and states, 30)
    t0 = dict(truth[-1])
    bus.publish(
        "kinbot/r1/motor/cmd", "MotionCommand", {"id": 3, "kind": "forward", "magnitude": 30}
    )
    assert wait_until(lambda: states[-1]["command_id"] == 3 and states[-1]["state"] == "done", 60)
    t1 = standing(truth, states[-1]["stamp_ns"])
    assert abs(math.hypot(t1["x"] - t0["x"], t1["y"] - t0["y"]) - 0.30) <= 0.012


def test_gateway_without_a_simulator_waits_and_opens_no_device(router, bus, procs):
    lookups = count_lookups(bus)
    gw = procs(
        PY, "-m", "services.motor_gateway", *bus_args(router), "--set", "lookup_period_s=0.2"
    )
    assert wait_until(lambda: stats(bus) is not None, 60)
    assert wait_until(lambda: lookups[0] >= 10, 60)  # many lookups: none may fall back to a device
    st = stats(bus)
    assert not st["ready"] and st["waiting_for"] == f"simulator pty on {SERIAL}", st
    assert not healthy(bus)
    out = gw.output()
    assert out.count("waiting for simulator pty") == 1, out  # logged once, not per lookup
    assert "/dev/" not in out and "serial link on" not in out, out


def test_health_follows_the_link_and_a_restarted_simulator_on_a_new_pty(
    router, bus, procs, tmp_path
):
    sim = start_sim(procs, router, tmp_path / "uart-a")
    gw = procs(PY, "-m", "services.motor_gateway", *bus_args(router))
    assert wait_until(lambda: healthy(bus), 60), gw.output()

    sim.signal(signal.SIGKILL)  # the link is lost: the gateway cannot drive any more
    assert wait_until(lambda: not healthy(bus), 60), gw.output()
    assert wait_until(
        lambda: (s := stats(bus)) is not None and not s["ready"] and SERIAL in s["waiting_for"], 60
    ), stats(bus)

    start_sim(procs, router, tmp_path / "uart-b")  # back, on another path
    assert wait_until(lambda: healthy(bus), 60), gw.output()
    st = stats(bus)
    assert st["ready"] and st["extra"]["port"] == str(tmp_path / "uart-b"), st
    assert "serial link lost" in gw.output()
