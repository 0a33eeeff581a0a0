"""Motor link latency against the 9600-baud floor, on the plant running the real firmware.

    .venv/bin/python -m tests.bench.bench_motor

command issued -> firmware drives the wheels / wheels turn, and pause issued -> drive cut /
wheels at rest, p50 and p95 over 25 trials, each beside the time the bytes alone need on
the line (safe protocol: motion frame + echo + commit = 18 bytes before the firmware may
start; pause: 6 bytes). Plus the odometry rate while moving and the 100 cm error.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from common.waiting import wait_until
from services.motor_gateway.link import LinkConfig, MotorLink
from services.sim.plant import PlantConfig
from services.sim.plant_main import PlantSim
from tests.bench.report import record, section

BYTE_MS = 10.0 / 9600 * 1000.0
TRIALS = 25


def wait(pred: Callable[[], bool], timeout_s: float = 20.0) -> None:
    if not wait_until(pred, timeout_s, interval_s=0.002):
        raise RuntimeError("timed out")


def main() -> None:
    sim = PlantSim(PlantConfig(seed=3))
    port = sim.start()
    odom_times: list[float] = []
    lock = threading.Lock()

    def on_odom(m: dict) -> None:
        with lock:
            odom_times.append(time.monotonic())

    link = MotorLink(LinkConfig(port=port), on_odom=on_odom)
    link.start()
    start_drive, start_move, pause_cut, pause_rest = [], [], [], []
    try:
        wait(lambda: link.state()["link_ok"])
        for i in range(TRIALS):
            time.sleep(0.05 + 0.01 * (i % 5))  # spread the phase against polls and ticks
            t0 = sim.sim_time()
            link.forward(40, command_id=i)
            wait(lambda: bool(sim.events_since(t0, "moving")))  # noqa: B023 (called at once)
            ev = sim.events_since(t0)
            start_drive.append(next(e.t_s for e in ev if e.kind == "drive" and e.value) - t0)
            start_move.append(next(e.t_s for e in ev if e.kind == "moving" and e.value) - t0)
            time.sleep(0.25 + 0.013 * (i % 7))
            t1 = sim.sim_time()
            link.pause()
            wait(lambda: any(not e.value for e in sim.events_since(t1, "moving")))  # noqa: B023
            ev = sim.events_since(t1)
            pause_cut.append(next(e.t_s for e in ev if e.kind == "drive" and not e.value) - t1)
            pause_rest.append(next(e.t_s for e in ev if e.kind == "moving" and not e.value) - t1)
            link.halt()
            wait(lambda: link.state()["state"] == "stopped")
        # odometry rate and accuracy on one long run
        x0, y0, _ = sim.truth()
        with lock:
            odom_times.clear()
        link.forward(100, command_id=999)
        wait(lambda: link.state()["command_id"] == 999 and link.state()["state"] == "done")
        with lock:
            ts = list(odom_times)
        wait(lambda: not sim.snapshot().moving)
        x, y, _ = sim.truth()
        err_cm = abs(math.hypot(x - x0, y - y0) * 100 - 100)
    finally:
        link.stop()
        sim.stop()

    def ms(v: list[float], q: float) -> float:
        return float(np.percentile(np.array(v) * 1000.0, q))

    cmd_floor = 18 * BYTE_MS
    pause_floor = 6 * BYTE_MS
    section(f"motor link latency ({TRIALS} trials, 9600 baud pty, real firmware core)")
    record(
        "motor.command_to_drive_p50",
        ms(start_drive, 50),
        "ms",
        f"line floor {cmd_floor:.1f} ms (frame+echo+commit, 18 B)",
    )
    record(
        "motor.command_to_drive_p95", ms(start_drive, 95), "ms", f"line floor {cmd_floor:.1f} ms"
    )
    record(
        "motor.command_to_wheels_turning_p50",
        ms(start_move, 50),
        "ms",
        f"line floor {cmd_floor:.1f} ms + motor spin-up",
    )
    record(
        "motor.command_to_wheels_turning_p95",
        ms(start_move, 95),
        "ms",
        f"line floor {cmd_floor:.1f} ms + motor spin-up",
    )
    record(
        "motor.pause_to_drive_cut_p50",
        ms(pause_cut, 50),
        "ms",
        f"line floor {pause_floor:.1f} ms (6 B)",
    )
    record(
        "motor.pause_to_drive_cut_p95",
        ms(pause_cut, 95),
        "ms",
        f"line floor {pause_floor:.1f} ms; + one poll exchange (19 B) worst case",
    )
    record(
        "motor.pause_to_wheels_at_rest_p50",
        ms(pause_rest, 50),
        "ms",
        f"line floor {pause_floor:.1f} ms + braking to < 1 mm/s",
    )
    record(
        "motor.pause_to_wheels_at_rest_p95",
        ms(pause_rest, 95),
        "ms",
        f"line floor {pause_floor:.1f} ms + braking",
    )
    gaps = np.diff(ts)
    record("motor.odom_rate_moving", 1.0 / float(np.mean(gaps)), "Hz", "target >= 10 Hz")
    record("motor.odom_gap_max", float(np.max(gaps)) * 1000.0, "ms", "target <= 100 ms")
    record("motor.forward_100cm_error", err_cm, "cm", "thesis < 1.2 cm per movement")


if __name__ == "__main__":
    main()
