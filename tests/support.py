"""Test support: real child processes in their own process group, loopback ports, bus helpers."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common.bus import Bus, open_bus
from common.gridmap import GridMap
from common.paths import ROOT
from common.procgroup import signal_group, stop_group
from common.recording import key_matches
from common.router import free_port as free_port  # re-exported for the tests
from common.waiting import Deadline, wait_until

DATA = ROOT / "tests" / "data"  # real recordings (sources and licences in its README)
PY = sys.executable


class Proc:
    """A child process in its own session/process group; `stop()` signals the whole group."""

    def __init__(
        self,
        args: list[str],
        log: Path,
        env: dict[str, str] | None = None,
        pass_fds: tuple[int, ...] = (),
    ) -> None:
        self.args = args
        self.log_path = log
        self._log = open(log, "wb")
        self.p = subprocess.Popen(
            args,
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            pass_fds=pass_fds,
        )

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_for(self, text: str, timeout_s: float = 20.0) -> None:
        # a process that exited prints no more: stop looking then
        wait_until(lambda: text in self.output() or self.p.poll() is not None, timeout_s)
        if text not in self.output():
            raise AssertionError(f"{self.args} never printed {text!r}; output:\n{self.output()}")

    def signal(self, sig: int) -> None:
        signal_group(self.p, sig)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        stop_group(self.p, timeout_s)
        self.signal(signal.SIGKILL)  # anything the child left behind in its group
        self._log.close()
        return self.p.returncode


def bus_args(endpoint: str, robot: str = "r1") -> list[str]:
    return ["--connect", endpoint, "--robot", robot]


class Heard:
    """Every (key, payload) on some key expressions, through its own session, in arrival order;
    the subscription is routed once the constructor returns. `close()` ends the session.

    One subscription to everything, filtered here: each zenoh subscription delivers from its own
    thread, so two of them would interleave their samples in any order."""

    def __init__(self, endpoint: str, *keys: str) -> None:
        self.bus = open_bus(endpoint)
        self._keys = keys
        self._got: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.bus.subscribe_raw("**", self._on)
        probe = open_bus(endpoint)
        try:
            sync(probe, self.bus)
        finally:
            probe.close()

    def _on(self, key: str, payload: bytes) -> None:
        if not any(key_matches(k, key) for k in self._keys):
            return
        with self._lock:
            self._got.append((key, payload))

    def got(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return list(self._got)

    def __len__(self) -> int:
        with self._lock:
            return len(self._got)

    def close(self) -> None:
        self.bus.close()


def sync(tx: Bus, rx: Bus, timeout_s: float = 10.0) -> None:
    """Return once samples from `tx` reach subscriptions `rx` declared before this call.

    Declarations travel in order, so a probe subscription declared last being routed means the
    earlier ones are too.
    """
    import uuid

    key = f"test/sync/{uuid.uuid4().hex}"
    seen = threading.Event()
    rx.subscribe_raw(key, lambda k, p: seen.set())
    deadline = Deadline(timeout_s)
    while not seen.is_set():
        if deadline.expired():
            raise AssertionError("subscriptions never reached the publisher")
        tx.transport.put(key, b"probe")
        seen.wait(0.05)


def standing(
    truth: list[dict[str, Any]], since_ns: int, samples: int = 5, tol_m: float = 1e-4
) -> dict[str, Any]:
    """The simulator's Truth once the robot stands: the last `samples` samples of `truth` (a
    list a subscriber appends to), all stamped after `since_ns`, within `tol_m` of each other in
    position and `tol_m` rad in heading. A robot's truth comes at truth_hz (50) for its first
    second standing (5 samples span 0.08 s), then at truth_idle_hz (5)."""

    def still() -> bool:
        last = truth[-samples:]
        if len(last) < samples or last[0]["stamp_ns"] <= since_ns:
            return False
        return all(
            math.dist((t["x"], t["y"]), (last[0]["x"], last[0]["y"])) <= tol_m
            and abs(math.remainder(t["theta"] - last[0]["theta"], math.tau)) <= tol_m
            for t in last
        )

    assert wait_until(still, 60), truth[-samples:]
    return dict(truth[-1])


def truth_later(truth: list[dict[str, Any]], samples: int) -> dict[str, Any]:
    """The Truth sample `samples` after the newest one now (plant time, not wall time: at
    truth_hz 50, 50 samples are 1 s of simulation however slow the machine)."""
    n = len(truth) + samples
    assert wait_until(lambda: len(truth) >= n, 60)
    return dict(truth[n - 1])


def tracked_pose(x: float, y: float, theta: float, stamp_ns: int | None = None) -> dict[str, Any]:
    """A converged, tracking PoseEstimate at (x, y) m, theta rad, stamped now by default."""
    return {
        "stamp_ns": time.time_ns() if stamp_ns is None else stamp_ns,
        "x": x,
        "y": y,
        "theta": theta,
        "cov": [0.0] * 9,
        "converged": True,
        "confidence": 0.9,
        "particles": 100,
        "mode": "tracking",
    }


def motor_state(command_id: int, state: str, reason: str = "", target: int = 0) -> dict[str, Any]:
    """The MotorState a motor gateway with a working link reports for one command, now."""
    return {
        "stamp_ns": time.time_ns(),
        "command_id": command_id,
        "state": state,
        "reason": reason,
        "travelled": 0,
        "target": target,
        "link_ok": True,
    }


def map_reply(grid: GridMap, site: str, version: int) -> dict[str, Any]:
    """The Map a map store of `site` answers with for `grid` (its occupancy layer), now."""
    h, w = grid.shape
    return {
        "stamp_ns": time.time_ns(),
        "site": site,
        "version": version,
        "resolution_m": grid.resolution_m,
        "origin": list(grid.origin_xy_m),
        "width": w,
        "height": h,
        "occ": grid.occ,
    }
