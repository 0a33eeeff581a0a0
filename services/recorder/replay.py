"""`replay`: put a recording back on the bus keeping the original spacing of messages."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from common.bus import Bus
from services.recorder.mcapfile import iter_recording, log


def remap(key: str, rules: list[tuple[str, str]]) -> str:
    """Replace a leading key prefix (whole chunks): ("kinbot/r1", "kinbot/r2")."""
    for old, new in rules:
        if key == old or key.startswith(old.rstrip("/") + "/"):
            return new.rstrip("/") + key[len(old.rstrip("/")) :]
    return key


def replay(bus: Bus, path: Path, stop: threading.Event, rate: float = 1.0, loop: bool = False,
           start_s: float = 0.0, keys: str | None = None,
           rules: list[tuple[str, str]] | None = None, settle_s: float = 0.5) -> int:  # fmt: skip
    """Publish the recording's payloads unchanged; returns the number of messages sent.

    Waits `settle_s` first: a fresh session's first puts would otherwise race its connection
    set-up and arrive bunched together.
    """
    if rate <= 0:
        raise ValueError("rate must be > 0")
    if stop.wait(settle_s):
        return 0
    sent = 0
    noted: set[str] = set()

    def note_once(note: str) -> None:  # a looping replay reads the same damage every pass
        if note not in noted:
            noted.add(note)
            log.warning("%s", note)

    while not stop.is_set():
        t0_rec: int | None = None
        t0_wall = 0.0
        first = None
        for m in iter_recording(path, keys, note_once):
            if first is None:
                first = m.log_time_ns
            if m.log_time_ns - first < start_s * 1e9:
                continue
            if t0_rec is None:
                t0_rec, t0_wall = m.log_time_ns, time.perf_counter()
            due = t0_wall + (m.log_time_ns - t0_rec) / 1e9 / rate
            left = due - time.perf_counter()
            if left > 0.002 and stop.wait(left - 0.002):
                return sent
            while time.perf_counter() < due:  # the last ~2 ms: spin for precise spacing
                pass
            bus.transport.put(remap(m.key, rules or []), m.payload)
            sent += 1
            if stop.is_set():
                return sent
        if not loop or first is None:
            break
    return sent
