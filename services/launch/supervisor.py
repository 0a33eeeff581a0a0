"""Start a set of processes in dependency order, prefix their output, restart the ones that crash,
stop them all.

A child starts once every child it `needs` is ready (`ready(child)`, supplied by the caller: a
health token on the bus, a listening port); until then the supervisor says, every
`report_every_s`, which child waits for which and what that one still waits for (`why(child)`).
A child with needs (or a delay) is loaded first: its process starts at once with a start gate
(`KINBOT_START_GATE`, a pipe common.service waits on before it opens its bus session), so it
imports its code while the children it needs come up; it is started (the gate opened) once
they are ready. A child that was loaded but exited before its start is started again as a
crash is. A child may also be given a start delay (`delay_s`, for start-order tests). Each child runs in
its own process group. A child that exits non-zero (or is killed) while the supervisor runs is
restarted after a back-off that doubles up to `max_backoff_s`, and the restart is logged; a child
that exits 0 is left stopped. Stopping goes in reverse start order, in waves of children that do
not need each other (a `stops_last` child, the recorder, after all but its needs): SIGTERM, up to the child's `stop_s`, then SIGKILL; each stop's duration is
logged.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO

from common.procgroup import reap_group, signal_group
from common.service import START_GATE_ENV
from common.waiting import Deadline

COLOURS = ["36", "33", "35", "32", "34", "31", "96", "93", "95", "92"]


@dataclass
class Child:
    name: str
    argv: list[str]
    restart: bool = True
    needs: list[str] = field(default_factory=list)
    stop_s: float = 5.0
    delay_s: float = 0.0  # wait this long (after its needs are ready) before the first start
    stops_last: bool = False  # stop after every child but the ones it needs (the recorder)
    nice: int = 0  # lower its priority by this much (the graph's `nice`)
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    backoff_s: float = 0.5
    next_start: float = 0.0
    colour: str = ""
    done: bool = False
    started_once: bool = False
    started_at: float = 0.0  # monotonic time of the latest start
    ready_at: float | None = None  # monotonic time it was first seen ready
    gate: int | None = None  # write end of the start gate of a loaded, not yet started child


@dataclass
class Supervisor:
    children: list[Child]
    out: IO[str] = field(default_factory=lambda: sys.stdout)
    max_backoff_s: float = 8.0
    env: dict[str, str] = field(default_factory=dict)
    ready: Callable[[Child], bool] = lambda c: c.proc is not None and c.proc.poll() is None
    why: Callable[[Child], str] = lambda c: ""
    report_every_s: float = 10.0
    # set when readiness may have changed (a health token appeared): the loop looks at once
    # instead of at its next tick
    wake: threading.Event = field(default_factory=threading.Event)
    tick_s: float = 0.2
    before_stop: Callable[[], None] = lambda: None  # called once the loop ends, before stop_all
    _lock: threading.Lock = field(default_factory=threading.Lock)
    all_ready: threading.Event = field(default_factory=threading.Event)
    t0: float = field(default_factory=time.monotonic)

    def say(self, name: str, text: str, colour: str = "1") -> None:
        tty = self.out.isatty()
        tag = f"\x1b[{colour}m{name:>14} |\x1b[0m" if tty else f"{name:>14} |"
        with self._lock:
            self.out.write(f"{tag} {text}\n")
            self.out.flush()

    def child(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def kill(self, names: list[str]) -> None:
        """SIGKILL these children's process groups and leave them down (a fault to inject: no
        restart, no stop budget); returns once each is reaped."""
        mine = [c for c in self.children if c.name in names]
        for c in mine:
            c.restart = False  # before the kill: the loop must not see a crash to restart
            c.done = c.done or c.proc is None  # one waiting for its restart after a crash
        for c in mine:
            if c.proc is not None and c.proc.poll() is None:
                signal_group(c.proc, signal.SIGKILL)
        for c in mine:
            if c.proc is not None:
                c.proc.wait()

    def _pump(self, c: Child, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b""):
            self.say(c.name, raw.decode(errors="replace").rstrip(), c.colour)

    def _spawn(self, c: Child, gate: int | None) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **self.env}
        if gate is not None:
            env[START_GATE_ENV] = str(gate)
        c.proc = subprocess.Popen(
            c.argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
            pass_fds=() if gate is None else (gate,),
        )
        if c.nice:  # before it has imported much; lowering needs no privilege
            with contextlib.suppress(OSError):
                os.setpriority(
                    os.PRIO_PROCESS, c.proc.pid, os.getpriority(os.PRIO_PROCESS, 0) + c.nice
                )
        assert c.proc.stdout is not None
        threading.Thread(target=self._pump, args=(c, c.proc.stdout), daemon=True).start()

    def start(self, c: Child) -> None:
        self._spawn(c, None)
        c.started_once, c.started_at = True, time.monotonic()

    def load(self, c: Child) -> None:
        """Start the process of `c` behind its start gate: it imports its code, then waits."""
        read, c.gate = os.pipe()
        try:
            self._spawn(c, read)
        finally:
            os.close(read)

    def _open_gate(self, c: Child, now: float) -> None:
        """Start a loaded child; one that exited while loading is restarted as a crash is."""
        assert c.proc is not None and c.gate is not None
        with contextlib.suppress(OSError):  # a child gone already: its exit is handled below
            os.write(c.gate, b"go")
        os.close(c.gate)
        c.gate = None
        c.started_once, c.started_at = True, time.monotonic()
        rc = c.proc.poll()
        if rc is not None:
            self.say(c.name, f"exited ({rc}) before its start; starting it again", "1")
            c.proc, c.next_start = None, now

    def _loads(self) -> None:
        for c in self.children:
            if c.proc is None and not c.started_once and (c.needs or c.delay_s):
                self.load(c)

    def _is_ready(self, c: Child) -> bool:
        ok = c.proc is not None and c.proc.poll() is None and self.ready(c)
        if ok and c.ready_at is None:
            c.ready_at = time.monotonic()
            if c.restarts:
                took = c.ready_at - c.started_at
                self.say(
                    "launch", f"{c.name} ready again ({took:.1f} s after restart {c.restarts})"
                )
            else:
                self.say("launch", f"{c.name} ready after {c.ready_at - self.t0:.1f} s")
        return ok

    def pending(self) -> dict[str, list[str]]:
        """Children not started yet -> the needs they still wait for."""
        ready = {c.name for c in self.children if c.ready_at is not None}
        return {
            c.name: [n for n in c.needs if n not in ready]
            for c in self.children
            if not c.started_once
        }

    def not_ready(self) -> list[Child]:
        return [c for c in self.children if not c.done and c.ready_at is None]

    def _first_starts(self, now: float) -> None:
        ready = {c.name for c in self.children if c.ready_at is not None}
        for c in self.children:
            if c.started_once or any(n not in ready for n in c.needs):
                continue
            if not c.next_start:
                c.next_start = now + c.delay_s
            if now >= c.next_start:
                if c.gate is not None:
                    self._open_gate(c, now)
                else:
                    self.start(c)

    def _report(self) -> None:
        waits = self.pending()
        for c in self.not_ready():
            if (
                c.proc is None
                or not c.started_once
                or time.monotonic() - c.started_at < self.report_every_s / 2
            ):
                continue  # not started, waiting for its restart, or only just started
            what = self.why(c) or "its health token"
            blocked = [n for n, needs in waits.items() if c.name in needs]
            by = f" (needed by {', '.join(blocked)})" if blocked else ""
            since = time.monotonic() - c.started_at
            self.say("launch", f"{c.name} not ready after {since:.0f} s: waiting for {what}{by}")

    def run(self, stop: threading.Event, started: threading.Event | None = None) -> None:
        for i, c in enumerate(self.children):
            c.colour = COLOURS[i % len(COLOURS)]
        self._loads()
        if started:
            started.set()
        next_report = time.monotonic() + self.report_every_s
        while not stop.is_set():
            now = time.monotonic()
            for c in self.children:
                if c.started_once:
                    self._is_ready(c)
            self._first_starts(now)
            if not self.all_ready.is_set() and not self.not_ready():
                self.all_ready.set()
                self.say("launch", f"every node ready after {now - self.t0:.1f} s")
            if now >= next_report:
                self._report()
                next_report = now + self.report_every_s
            self._restarts(now)
            if not stop.is_set():
                self.wake.wait(self.tick_s)
                self.wake.clear()
        self.before_stop()
        self.stop_all()

    def _restarts(self, now: float) -> None:
        for c in self.children:
            if c.done or not c.started_once:
                continue
            if c.proc is None:
                if now >= c.next_start:
                    c.restarts += 1
                    self.say(c.name, f"restarting (restart {c.restarts})", "1")
                    self.start(c)
                continue
            rc = c.proc.poll()
            if rc is None:
                continue
            if rc == 0 or not c.restart:
                self.say(c.name, f"exited ({rc})", "1")
                c.done = True
                continue
            self.say(c.name, f"crashed (exit {rc}); restarting in {c.backoff_s:.1f} s", "1")
            c.proc, c.ready_at = None, None
            c.next_start = now + c.backoff_s
            c.backoff_s = min(self.max_backoff_s, c.backoff_s * 2)

    def stop_waves(self) -> list[list[Child]]:
        """Reverse dependency order: a child stops before the children it needs."""
        left = [c for c in self.children]
        waves: list[list[Child]] = []
        while left:
            needed = {n for c in left for n in c.needs}
            late = {n for c in left if c.stops_last for n in c.needs}
            others = [c for c in left if not c.stops_last and c.name not in late]
            wave = [c for c in left if c.name not in needed and not (c.stops_last and others)]
            wave = wave or left[:]
            waves.append(wave)
            left = [c for c in left if c not in wave]
        return waves

    def stop_all(self) -> None:
        # a loaded child not started yet exits on its own once its start gate closes
        gated = {c.name for c in self.children if c.gate is not None}
        for c in self.children:
            if c.gate is not None:
                os.close(c.gate)
                c.gate = None
        for wave in self.stop_waves():
            live = [(c, c.proc) for c in wave if c.proc is not None and c.proc.poll() is None]
            t0 = time.monotonic()
            for c, p in live:  # the whole wave at once
                if c.name not in gated:
                    signal_group(p, signal.SIGTERM)
            budgets = [Deadline(c.stop_s) for c, _ in live]  # each child's stop_s from now
            for (c, p), budget in zip(live, budgets, strict=True):
                if reap_group(p, budget.remaining()):
                    took = time.monotonic() - t0
                    self.say(c.name, f"stopped ({p.returncode}) in {took:.2f} s", "1")
                else:
                    self.say(c.name, f"did not stop within {c.stop_s:.1f} s: killed", "1")
