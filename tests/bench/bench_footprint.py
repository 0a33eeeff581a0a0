"""The stack's footprint as `make up` runs it: start-up time, CPU per process standing still and
driving to a goal, memory, and the recording's bitrate.

The all-in-one profile (with the simulator) runs through the launcher in its own process group,
on a free port, with its recording in a temporary folder. One launch first warms the caches
(page cache, numba's compiled functions), then the measured launch: from starting the launcher
to its "every node ready" line; 20 s standing still; a goal sent over the bus as `make goal`
does; 20 s of driving once the navigator drives. Per process (tests/footprint.py: matched by
its working folder and `-m` module): CPU % of one core, PSS, USS and RSS; the totals are of the
stack without the simulator, next to their targets.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.paths import ROOT
from common.recording import recording_parts
from common.waiting import Deadline, wait_until
from tests.bench.report import record, section
from tests.footprint import (
    cpu_percent,
    cpu_s,
    find_nodes,
    memory_mb,
    table,
)
from tests.support import PY, Proc, free_port, open_bus

WINDOW_S = 20.0
GOAL = (7.9, 2.8)  # `make goal`'s default, in the map frame
TARGET_STILL_PCT, TARGET_DRIVE_PCT, TARGET_START_S, TARGET_PSS_MB = 15.0, 35.0, 3.0, 600.0
TARGET_RECORDING_MBPS = 0.3
READY = re.compile(r"every node ready after ([0-9.]+) s")


class Launch:
    """`python -m services.launch` in its own process group, its output in `runs/launch.log`."""

    def __init__(self, runs: Path, args: tuple[str, ...] = ()) -> None:
        runs.mkdir(parents=True, exist_ok=True)
        self.router = f"tcp/127.0.0.1:{free_port()}"
        argv = [PY, "-m", "services.launch", "--router", self.router, "--runs", str(runs)]
        argv += ["--console-port", str(free_port()), *args]
        self.t0 = time.monotonic()
        self.proc = Proc(argv, runs / "launch.log")
        self.pid = self.proc.p.pid

    def wait_ready(self, timeout_s: float = 180.0) -> float:
        """Seconds from starting the launcher to its "every node ready" line."""
        done = wait_until(
            lambda: READY.search(self.proc.output()) or self.proc.p.poll() is not None, timeout_s
        )
        took = time.monotonic() - self.t0
        if not READY.search(self.proc.output()):
            tail = "\n".join(self.proc.output().splitlines()[-40:])
            raise AssertionError(f"the stack never became ready ({done}); launcher output:\n{tail}")
        return took

    def timeline(self) -> list[str]:
        return [line.strip() for line in self.proc.output().splitlines() if "launch |" in line]

    def stop(self) -> None:
        """SIGTERM (the launcher stops every node in order), SIGKILL to what is left."""
        nodes = find_nodes(ROOT, parent=self.pid)
        self.proc.stop(60.0)
        for p in nodes.values():  # each node runs in its own group
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)


def recording_bytes(runs: Path) -> int:
    return sum(
        part.stat().st_size
        for path in runs.glob("*.mcap")
        for part in recording_parts(path)
        if part.exists()
    )


def depth_sent(bus: Any) -> int:
    """Depth frames depth capture has published so far (its stats: frames less those skipped
    at rest), so the bench says at what depth rate it measured without subscribing to depth."""
    for r in bus.get("kinbot/r1/depth_capture/stats", "Stats", timeout_s=2.0):
        if r.msg is not None:
            extra = r.msg["extra"]
            return int(extra["frames"]) - int(extra.get("skipped_at_rest", 0))
    raise AssertionError("depth capture's stats went unanswered")


@dataclass
class Window:
    cpu: dict[str, float]  # % of one core per node
    mbps: float  # the recording's growth, MB/s
    depth_hz: float
    mem: dict[str, tuple[float, float]]  # (PSS, RSS) MB per node at the window's end


def window(nodes: dict[str, Any], bus: Any, runs: Path) -> Window:
    """WINDOW_S of the running stack."""
    b0, f0, t0 = recording_bytes(runs), depth_sent(bus), time.monotonic()
    cpu = cpu_percent(nodes, WINDOW_S)
    dt = time.monotonic() - t0
    mbps = (recording_bytes(runs) - b0) / dt / 1e6
    return Window(cpu, mbps, (depth_sent(bus) - f0) / dt, memory_mb(nodes))


def drive(bus: Any) -> float:
    """Send the goal; returns when the navigator started driving."""
    nav: dict[str, Any] = {}
    bus.subscribe("kinbot/r1/nav/state", "NavState", lambda m, k: nav.update(m))
    goal = {"stamp_ns": time.time_ns(), "x": GOAL[0], "y": GOAL[1], "id": "footprint"}
    deadline = Deadline(30.0)
    while nav.get("state") != "driving" and not deadline.expired():
        if nav.get("goal_id") != "footprint":
            bus.publish("kinbot/r1/goal", "Goal", goal)
        time.sleep(0.5)
    if nav.get("state") != "driving":
        raise AssertionError(f"the navigator never drove to the goal: {nav}")
    return time.monotonic()


def totals(cpu: dict[str, float]) -> float:
    return sum(v for n, v in cpu.items() if n != "sim")


def main() -> int:
    section("footprint: make up's stack (all-in-one, with the simulator)")
    with tempfile.TemporaryDirectory() as d:
        runs = Path(d)
        warm = Launch(runs / "warm")
        try:
            warm.wait_ready()
        finally:
            warm.stop()
        launch = Launch(runs / "measured")
        try:
            start_s = launch.wait_ready()
            print("\n".join(f"  {line}" for line in launch.timeline()), flush=True)
            nodes = find_nodes(ROOT, parent=launch.pid)
            start_cpu_s = sum(cpu_s(p) for p in nodes.values())  # a little past ready
            print(f"  processes: {', '.join(sorted(nodes))}", flush=True)
            bus = open_bus(launch.router)
            try:
                still = window(nodes, bus, runs / "measured")
                drive(bus)
                driving = window(nodes, bus, runs / "measured")
            finally:
                bus.close()
        finally:
            launch.stop()
    mem = {n: max(still.mem[n], driving.mem.get(n, still.mem[n])) for n in still.mem}
    print(table(still.cpu, driving.cpu, mem), flush=True)
    for n in sorted(nodes):
        record(f"footprint {n} cpu standing", still.cpu[n], "%", "of one core")
        record(f"footprint {n} cpu driving", driving.cpu[n], "%", "of one core")
        m = mem[n]
        record(f"footprint {n} pss", m.pss, "MB", f"uss {m.uss:.0f}, rss {m.rss:.0f} MB")
    record(
        "footprint start-up to every node ready", start_s, "s", f"target <= {TARGET_START_S}; was 7"
    )
    record(
        "footprint start-up cpu of every node",
        start_cpu_s,
        "s",
        f"CPU s to ready (with the simulator), over {os.cpu_count()} cores",
    )
    targets = (
        ("standing", still, TARGET_STILL_PCT, 88),
        ("driving", driving, TARGET_DRIVE_PCT, 77),
    )
    for what, w, target, was in targets:
        raw = totals(w.cpu)
        record(f"footprint stack cpu {what} (no sim)", raw, "%", f"target <= {target}; was {was}")
        record(
            f"footprint stack cpu {what} per simulator cpu",
            raw / w.cpu["sim"],
            "x",
            "the simulator's fixed workload as the yardstick"
            + ("; 1.29 at 35.8 % in a fast hour" if what == "driving" else ""),
        )
    stack = [m for n, m in mem.items() if n != "sim"]
    rss = sum(m.rss for m in stack)
    record(
        "footprint stack pss (no sim)",
        sum(m.pss for m in stack),
        "MB",
        f"target <= {TARGET_PSS_MB}; rss {rss:.0f} (was ~1200)",
    )
    record(
        "footprint stack uss (no sim)",
        sum(m.uss for m in stack),
        "MB",
        "private to the nodes; PSS adds the libraries' share, which follows the page cache",
    )
    for what, w in (("standing", still), ("driving", driving)):
        ref = f"target <= {TARGET_RECORDING_MBPS}; depth at 10 Hz (the graph's thins), the rest in full"
        record(f"footprint recording {what}", w.mbps, "MB/s", ref)
    record("footprint depth rate standing", still.depth_hz, "Hz", "depth capture's idle_rate_hz")
    record(
        "footprint depth rate driving",
        driving.depth_hz,
        "Hz",
        "30 (the camera's rate; lower: CPU understated)",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
