"""Plant + real firmware + pseudo-terminal, in real time.

    python -m services.sim.plant_main [--rate HZ] [--seed N] [--link PATH] [--thesis-mode]

prints the serial device path (a symlink to the pty) and runs until SIGINT/SIGTERM.
`PlantSim` is the embeddable form used by the simulator service and the tests.
"""

from __future__ import annotations

import argparse
import math
import select
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from common.messages import Truth
from services.sim.firmware_lib import Mode
from services.sim.plant import Plant, PlantConfig
from services.sim.pty_link import PtyLink

TruthCallback = Callable[[Truth], None]  # the world frame


@dataclass(frozen=True)
class PlantEvent:
    """A transition seen by the plant, stamped in simulation time (seconds).

    kind: "drive" (value: any motor duty non-zero), "moving" (value: a wheel turns
    faster than 1 mm/s), "fw_state" (value: firmware run state, see protocol.State).
    """

    t_s: float
    kind: str
    value: int


@dataclass(frozen=True)
class PlantSnapshot:
    """A consistent view of the plant at one instant (sim time t_s, seconds)."""

    t_s: float
    x: float
    y: float
    theta: float
    v_left: float
    v_right: float
    fw_state: int
    fw_reason: int
    count_left: int
    count_right: int
    connected: bool

    @property
    def moving(self) -> bool:
        return max(abs(self.v_left), abs(self.v_right)) > 1e-3


class PlantSim:
    """Runs a `Plant` against the wall clock in a thread and serves its UART on a pty.

    time_scale > 1 runs faster than real time; the serial line is scaled with it, so
    the byte timing stays 9600 baud in simulated time.
    """

    def __init__(
        self,
        config: PlantConfig | None = None,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        link_path: str | Path | None = None,
        time_scale: float = 1.0,
        truth_hz: float = 50.0,
        baud: int = 9600,
    ) -> None:
        if time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        if truth_hz <= 0:
            raise ValueError(f"truth_hz must be > 0, got {truth_hz}")
        self.plant = Plant(config, pose)
        self.link = PtyLink(baud, link_path)
        self.time_scale = time_scale
        self.truth_period_s = 1.0 / truth_hz
        self._callbacks: list[TruthCallback] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._wall0 = 0.0
        self._sim0 = 0.0
        self._next_truth = 0.0
        self.overruns = 0
        self.events: deque[PlantEvent] = deque(maxlen=10000)
        self._last = {"drive": 0, "moving": 0, "fw_state": self.plant.fw.state}

    # -- lifecycle ---------------------------------------------------------------------
    @property
    def port(self) -> str:
        """Serial device path for pyserial (stable across unplug/replug)."""
        return self.link.path

    def start(self) -> str:
        if self._thread is not None:
            return self.port
        self.link.open()
        self._wall0 = time.monotonic()
        self._sim0 = self.plant.t_s
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="plant-sim", daemon=True)
        self._thread.start()
        return self.port

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            self.link.shutdown()
            self.plant.close()

    def __enter__(self) -> PlantSim:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def unplug(self) -> None:
        """Close the pty: the host sees its device vanish, the firmware hears silence."""
        with self._lock:
            self.link.close()

    def replug(self) -> str:
        with self._lock:
            return self.link.open()

    # -- truth -------------------------------------------------------------------------
    def add_truth_callback(self, cb: TruthCallback) -> None:
        """cb(Truth dict) from the sim thread at truth_hz: stamp_ns, x, y, theta."""
        with self._lock:
            self._callbacks.append(cb)

    def truth(self) -> tuple[float, float, float]:
        with self._lock:
            return self.plant.pose

    def twist(self) -> tuple[float, float]:
        with self._lock:
            return self.plant.twist

    def snapshot(self) -> PlantSnapshot:
        with self._lock:
            p = self.plant
            return PlantSnapshot(
                p.t_s,
                p.x,
                p.y,
                p.theta,
                p.vel[0],
                p.vel[1],
                p.fw.state,
                p.fw.reason,
                p.fw.count(0),
                p.fw.count(1),
                self.link.connected,
            )

    def teleport(self, x: float, y: float, theta: float) -> None:
        with self._lock:
            self.plant.teleport(x, y, theta)

    def sim_time(self, wall_monotonic: float | None = None) -> float:
        """Simulation time that corresponds to a time.monotonic() reading (default: now)."""
        w = time.monotonic() if wall_monotonic is None else wall_monotonic
        return self._sim0 + (w - self._wall0) * self.time_scale

    def events_since(self, t_s: float, kind: str | None = None) -> list[PlantEvent]:
        with self._lock:
            return [e for e in self.events if e.t_s >= t_s and (kind is None or e.kind == kind)]

    def _note(self) -> None:
        p = self.plant
        now = {
            "drive": int(p.fw.duty(0) != 0.0 or p.fw.duty(1) != 0.0),
            "moving": int(p.moving),
            "fw_state": p.fw.state,
        }
        for k, v in now.items():
            if v != self._last[k]:
                self._last[k] = v
                self.events.append(PlantEvent(p.t_s, k, v))

    # -- loop --------------------------------------------------------------------------
    def _sim_now(self) -> float:
        return self.sim_time()

    def _advance(self, target: float) -> None:
        plant, link = self.plant, self.link
        link.poll_host(target)  # written some time since the last pass: arrival from now
        n = 0
        while plant.t_s + plant.dt <= target:
            data = link.arrived(plant.t_s)
            if data:
                plant.rx(data)
                self._note()  # a pause cuts the duty on receipt, before the step
            plant.step()
            self._note()
            out = plant.tx()
            if out:
                link.send(out, plant.t_s)
            n += 1
            if n % 64 == 0:
                link.poll_host(plant.t_s)
        data = link.arrived(target)
        if data:
            plant.rx(data)
        link.flush(target)
        if n > 200:
            self.overruns += 1  # fell behind the wall clock by more than ~0.2 s

    def _run(self) -> None:
        while self._running.is_set():
            now = self._sim_now()
            truths: list[Truth] = []
            with self._lock:
                self._advance(now)
                if self.plant.t_s >= self._next_truth:
                    # a fixed schedule: re-arming from "now" would lose a little every period
                    self._next_truth = max(self._next_truth + self.truth_period_s, self.plant.t_s)
                    x, y, th = self.plant.pose
                    truths.append({"stamp_ns": time.time_ns(), "x": x, "y": y, "theta": th})
                callbacks = list(self._callbacks)
                fd = self.link.master
                nxt = self.link.next_event()
                step_due = self.plant.t_s + self.plant.dt
            for t in truths:
                for cb in callbacks:
                    cb(t)
            wake = step_due if nxt is None else min(nxt, step_due)
            timeout = max(0.0, (wake - self._sim_now()) / self.time_scale)
            if fd is not None:
                try:
                    select.select([fd], [], [], min(timeout, 0.005))
                except (OSError, ValueError):
                    time.sleep(0.001)  # fd closed by an unplug in the meantime
            else:
                time.sleep(min(timeout, 0.005))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=960.0, help="plant integration rate, Hz")
    ap.add_argument("--seed", type=int, default=None, help="seed for slip/noise/encoder phase")
    ap.add_argument("--link", default=None, help="device path to create (default: temp dir)")
    ap.add_argument("--thesis-mode", action="store_true", help="thesis protocol (unsafe)")
    ap.add_argument("--slip", type=float, default=0.0, help="wheel slip std, fraction")
    ap.add_argument("--noise", type=float, default=0.0, help="motor speed noise std, fraction")
    ap.add_argument(
        "--pose",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "THETA"),
        help="start pose, m m rad",
    )
    ap.add_argument("--time-scale", type=float, default=1.0, help="simulated s per wall s")
    args = ap.parse_args(argv)
    cfg = replace(
        PlantConfig(),
        step_hz=args.rate,
        seed=args.seed,
        mode=Mode.THESIS if args.thesis_mode else Mode.SAFE,
        slip_std=args.slip,
        speed_noise_std=args.noise,
    )
    sim = PlantSim(cfg, tuple(args.pose), args.link, time_scale=args.time_scale)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    port = sim.start()
    print(port, flush=True)
    try:
        while not stop.wait(1.0):
            s = sim.snapshot()
            print(
                f"t={s.t_s:8.1f}s x={s.x:+.3f} y={s.y:+.3f} "
                f"theta={math.degrees(s.theta):+7.2f}deg fw_state={s.fw_state}",
                file=sys.stderr,
                flush=True,
            )
    finally:
        sim.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
