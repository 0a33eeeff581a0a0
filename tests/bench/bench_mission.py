"""Obstacle response and whole missions, with every process real (simulator, firmware, bus).

Obstacle response: the robot drives at cruise speed towards a box that appears about 0.7 m
ahead of it; from the first depth frame in which the obstacle watch sees it in the corridor
(the ObstacleEvent carries the frame's stamp) to the pause command on the bus, and to the robot
at rest in the simulator's truth; plus the distance left between the robot's front and the box.
The pose fed to the obstacle watch is the simulator's truth, to time the response alone.

Missions: `make demo`'s mission, repeated: time to goal against path length / cruise speed,
final goal error, re-plans.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from common.paths import ROOT
from common.waiting import wait_until
from evaluation.demo.mission import MissionSpec, run_mission
from tests.bench.report import record, section
from tests.support import PY, Proc, free_port, open_bus

CRUISE_MPS = 0.35  # 70 % duty of the 0.5 m/s top wheel speed: the firmware's upper clamp
BOX_X = 2.2  # world x of the box centre; the robot starts at x = 1.0 facing it
BOX_HALF = 0.15
FRONT_M = 0.30  # robot front ahead of the rotation centre


def _world(tmp: Path) -> Path:
    w = tmp / "response.yaml"
    base = ROOT / "worlds" / "default.yaml"
    w.write_text(f"""name: response
base: {base}
actors:
  - type: box
    name: parcel
    center: [{BOX_X}, 0.8]
    size: [{2 * BOX_HALF}, 0.4, 0.4]
    appear_time: 1.2
""")
    return w


def obstacle_response(trials: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        ep = f"tcp/127.0.0.1:{free_port()}"
        bus_flags = ["--connect", ep, "--robot", "r1"]
        procs = [Proc([PY, "-m", "common.router", "--listen", ep], tmp / "router.log")]
        procs[0].wait_for("router listening")
        exact = [
            "--set",
            "slip_std=0",
            "--set",
            "speed_noise_std=0",
            "--set",
            "motor_mismatch_std=0",
        ]
        procs += [
            Proc(
                [
                    PY,
                    "-m",
                    "services.sim",
                    "run",
                    "--world",
                    str(_world(tmp)),
                    *bus_flags,
                    *exact,
                    "--set",
                    f"link_path={tmp / 'uart'}",
                ],
                tmp / "sim.log",
            ),
            Proc([PY, "-m", "services.depth_capture", *bus_flags], tmp / "dc.log"),
            Proc([PY, "-m", "services.motor_gateway", *bus_flags], tmp / "gw.log"),
            Proc([PY, "-m", "services.obstacle_watch", *bus_flags], tmp / "ow.log"),
        ]
        bus = open_bus(ep)
        lock = threading.Lock()
        truth: list[tuple[int, float, float]] = []
        events: list[dict] = []
        pauses: list[int] = []
        state: dict = {}

        def on_truth(m: dict, _k: str) -> None:
            with lock:
                truth.append((m["stamp_ns"], m["x"], m["y"]))
            bus.publish(
                "kinbot/r1/pose",
                "PoseEstimate",
                {
                    "stamp_ns": m["stamp_ns"],
                    "x": m["x"],
                    "y": m["y"],
                    "theta": m["theta"],
                    "cov": [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-4],
                    "converged": True,
                    "confidence": 1.0,
                    "particles": 0,
                    "mode": "tracking",
                },
            )

        def on_event(m: dict, _k: str) -> None:
            with lock:
                events.append(m)

        def on_cmd(m: dict, _k: str) -> None:
            if m["kind"] == "pause":
                with lock:
                    pauses.append(time.time_ns())

        bus.subscribe("kinbot/sim/r1/truth", "Truth", on_truth)
        bus.subscribe("kinbot/r1/obstacle", "ObstacleEvent", on_event)
        bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", on_cmd)
        bus.subscribe("kinbot/r1/motor/state", "MotorState", lambda m, k: state.update(m))
        try:
            for p in procs[1:]:
                p.wait_for("started")
            wait_until(lambda: state.get("link_ok"), 30, interval_s=0.1)
            to_pause, to_rest, left = [], [], []
            for trial in range(trials):
                bus.publish(
                    "kinbot/sim/r1/control",
                    "SimControl",
                    {"op": "teleport", "x": 1.0, "y": 0.8, "theta": 0.0},
                )
                time.sleep(0.3)
                bus.publish(
                    "kinbot/r1/path",
                    "Path",
                    {
                        "stamp_ns": time.time_ns(),
                        "goal_id": f"t{trial}",
                        "status": "OK",
                        "message": "",
                        "waypoints": [[1.0, 0.8], [5.0, 0.8]],
                        "raw_length_m": 4.0,
                        "length_m": 4.0,
                        "map_version": 0,
                        "time_ms": 0.0,
                    },
                )
                time.sleep(0.2)
                with lock:
                    events.clear()
                    pauses.clear()
                    truth.clear()
                t_restart = time.time_ns()
                bus.publish("kinbot/sim/r1/control", "SimControl", {"op": "restart_actors"})
                bus.publish(
                    "kinbot/r1/motor/cmd",
                    "MotionCommand",
                    {"id": 1000 + trial, "kind": "forward", "magnitude": 150},
                )
                time.sleep(4.0)
                bus.publish(
                    "kinbot/r1/motor/cmd", "MotionCommand", {"id": 2000 + trial, "kind": "stop"}
                )
                with lock:
                    # frames of the box left from the last trial are older than the restart
                    fresh = [e for e in events if e["stamp_ns"] > t_restart + 500_000_000]
                    first = next((e for e in fresh if e["blocked"] and e["state"] != "stale"), None)
                    tr = list(truth)
                    pz = [p for p in pauses if first and p >= first["stamp_ns"]]
                if first is None or not pz or len(tr) < 10:
                    continue
                t0 = first["stamp_ns"]
                to_pause.append((pz[0] - t0) / 1e6)
                rest = None
                for (ta, xa, ya), (tb, xb, yb) in itertools.pairwise(tr):
                    if tb > t0 and math.hypot(xb - xa, yb - ya) / max((tb - ta) / 1e9, 1e-3) < 0.01:
                        rest = (tb, xb)
                        break
                if rest is not None:
                    to_rest.append((rest[0] - t0) / 1e6)
                    left.append((BOX_X - BOX_HALF) - (rest[1] + FRONT_M))
                time.sleep(0.5)
        finally:
            bus.close()
            for p in reversed(procs):
                p.stop()
    n = len(to_pause)
    period_ms = 1000 / 30
    record("obstacle: trials measured", n, "trials", f"of {trials}")
    if n:
        record(
            "obstacle: first frame -> pause on the bus p50",
            float(np.percentile(to_pause, 50)),
            "ms",
            f"floor one frame {period_ms:.0f} ms; thesis 500-1000 ms (table 4-3)",
        )
        record(
            "obstacle: first frame -> pause on the bus p95",
            float(np.percentile(to_pause, 95)),
            "ms",
            "target p95 <= 60 ms (to the motor command)",
        )
    if to_rest:
        record(
            "obstacle: first frame -> robot at rest p50",
            float(np.percentile(to_rest, 50)),
            "ms",
            "includes the serial pause (~7 ms) and braking (~180 ms)",
        )
        record(
            "obstacle: first frame -> robot at rest p95",
            float(np.percentile(to_rest, 95)),
            "ms",
            "thesis 500-1000 ms",
        )
        record("obstacle: distance left to the box (min)", min(left), "m", "> 0: no contact")
        record(
            "obstacle: distance left to the box (median)",
            statistics.median(left),
            "m",
            "stop zone 0.8 m from the centre",
        )


def missions(n: int) -> bool:
    """`make demo`'s mission n times; False if any run did not arrive."""
    times, errs, replans, ratio, ready = [], [], [], [], []
    for _ in range(n):
        res = run_mission(
            MissionSpec(quiet=True, out_dir=Path(tempfile.mkdtemp(prefix="kinbot-bench-")))
        )
        s = res.score
        ready.append(res.ready_s)
        if not s.ok():
            print(f"  mission {s.outcome}: {s.reason} (collisions {s.collisions})")
            continue
        times.append(s.time_s)
        errs.append(s.final_error_m)
        replans.append(s.replans)
        ratio.append(s.time_s / (s.path_length_m / CRUISE_MPS))
    record(
        "mission: success rate",
        100.0 * len(times) / n,
        "%",
        f"{len(times)} of {n} arrived, target 100 %",
    )
    record(
        "mission: start to every node ready (median)",
        statistics.median(ready),
        "s",
        f"max {max(ready):.1f} s over {n} runs",
    )
    if times:
        record(
            "mission: time to goal (median)",
            statistics.median(times),
            "s",
            f"path length / cruise speed ({CRUISE_MPS} m/s) x {statistics.median(ratio):.2f}",
        )
        record(
            "mission: final goal error (median)",
            statistics.median(errs) * 100,
            "cm",
            "target median <= 5 cm",
        )
        record(
            "mission: re-plans (median)",
            statistics.median(replans),
            "plans",
            "box on the path: >= 1",
        )
    return len(times) == n


def make_up_ready(runs: int) -> bool:
    """`make up` (python -m services.launch) to "every node ready", quiet and with one core
    kept busy, side by side; then Ctrl-C to every node stopped."""
    quiet, loaded, stops = [], [], []
    for i in range(2 * runs):
        busy = i % 2 == 1
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            hog = Proc([PY, "-c", "while True: pass"], tmp / "hog.log") if busy else None
            up = Proc(
                [
                    PY,
                    "-m",
                    "services.launch",
                    "--router",
                    f"tcp/127.0.0.1:{free_port()}",
                    "--runs",
                    str(tmp),
                ],
                tmp / "up.log",
            )
            try:
                up.wait_for("every node ready after", 300)
                line = next(x for x in up.output().splitlines() if "every node ready after" in x)
                (loaded if busy else quiet).append(float(line.rsplit("after", 1)[1].split()[0]))
                t0 = time.monotonic()
                up.signal(signal.SIGINT)
                up.p.wait(60)
                stops.append(time.monotonic() - t0)
            except (AssertionError, subprocess.TimeoutExpired) as e:
                print(f"  make up did not come up: {e}")
            finally:
                up.stop()
                if hog is not None:
                    hog.stop()
    if quiet:
        ref = (
            f"one core busy: {statistics.median(loaded):.1f} s"
            if loaded
            else "one core busy: never"
        )
        record("make up: start to every node ready (median)", statistics.median(quiet), "s", ref)
    if stops:
        record(
            "make up: Ctrl-C to every node stopped (max)",
            max(stops),
            "s",
            "stop budgets: 12 s recorder, 5 s others",
        )
    return len(quiet) == runs and len(loaded) == runs


def main() -> int:
    section("obstacle response (sim + depth capture + motor gateway + obstacle watch)")
    obstacle_response(int(os.environ.get("KINBOT_BENCH_TRIALS", "20")))
    section("bring-up (make up)")
    up_ok = make_up_ready(int(os.environ.get("KINBOT_BENCH_UPS", "2")))
    section("missions (make demo's mission)")
    ok = missions(int(os.environ.get("KINBOT_BENCH_MISSIONS", "3")))
    if not (ok and up_ok):
        print("some runs failed: see above")
    return 0 if ok and up_ok else 1


if __name__ == "__main__":
    sys.exit(main())
