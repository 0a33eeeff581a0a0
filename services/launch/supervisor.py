"""Start a set of processes, prefix their output, restart the ones that crash, stop them all.

Each child runs in its own process group; stopping sends SIGTERM to every group, waits
`stop_timeout_s`, then SIGKILLs what is left. A child that exits non-zero (or is killed) while the
supervisor runs is restarted after a back-off that doubles up to `max_backoff_s`, and the restart
is logged; a child that exits 0 is left stopped.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO

COLOURS = ["36", "33", "35", "32", "34", "31", "96", "93", "95", "92"]


@dataclass
class Child:
    name: str
    argv: list[str]
    restart: bool = True
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    backoff_s: float = 0.5
    next_start: float = 0.0
    colour: str = ""
    done: bool = False


@dataclass
class Supervisor:
    children: list[Child]
    out: IO[str] = field(default_factory=lambda: sys.stdout)
    max_backoff_s: float = 8.0
    stop_timeout_s: float = 5.0
    env: dict[str, str] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def say(self, name: str, text: str, colour: str = "1") -> None:
        tty = self.out.isatty()
        tag = f"\x1b[{colour}m{name:>14} |\x1b[0m" if tty else f"{name:>14} |"
        with self._lock:
            self.out.write(f"{tag} {text}\n")
            self.out.flush()

    def _pump(self, c: Child, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b""):
            self.say(c.name, raw.decode(errors="replace").rstrip(), c.colour)

    def start(self, c: Child) -> None:
        c.proc = subprocess.Popen(
            c.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **self.env},
        )  # fmt: skip
        assert c.proc.stdout is not None
        threading.Thread(target=self._pump, args=(c, c.proc.stdout), daemon=True).start()

    def run(self, stop: threading.Event, ready: threading.Event | None = None) -> None:
        for i, c in enumerate(self.children):
            c.colour = COLOURS[i % len(COLOURS)]
            self.start(c)
        if ready:
            ready.set()
        while not stop.wait(0.2):
            now = time.monotonic()
            for c in self.children:
                if c.done or c.proc is None:
                    if not c.done and now >= c.next_start:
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
                c.proc = None
                c.next_start = now + c.backoff_s
                c.backoff_s = min(self.max_backoff_s, c.backoff_s * 2)
        self.stop_all()

    def stop_all(self) -> None:
        live = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
        for c in reversed(live):
            _killpg(c.proc, signal.SIGTERM)  # type: ignore[arg-type]
        deadline = time.monotonic() + self.stop_timeout_s
        for c in live:
            assert c.proc is not None
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
                self.say(c.name, f"stopped ({c.proc.returncode})", "1")
            except subprocess.TimeoutExpired:
                self.say(c.name, "did not stop in time: killed", "1")
                _killpg(c.proc, signal.SIGKILL)
                c.proc.wait()


def _killpg(p: subprocess.Popen[bytes], sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, sig)
