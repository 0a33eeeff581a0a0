"""`record`: every sample on a key expression into an MCAP file, flushed at least once a second,
finished within a fixed budget on SIGTERM."""

from __future__ import annotations

import os
import queue
import time
from dataclasses import dataclass
from pathlib import Path

from common.errors import ConfigError
from common.service import Context
from services.recorder.mcapfile import KeyWriter, create_part

SHUTDOWN_TIMEOUT_S = 4.5  # after SIGTERM the process exits hard; below the launcher's 5 s
FINISH_RESERVE_S = 1.5  # of it kept for the summary, the last chunk and closing the session


@dataclass(frozen=True)
class RecorderConfig:
    keys: str = "kinbot/**"
    flush_interval_s: float = 1.0
    chunk_size_bytes: int = 4 << 20
    compression: str = "zstd"
    stop_drain_s: float = 2.0  # after SIGTERM: longest time spent writing what is still queued


def record(cfg: RecorderConfig, ctx: Context, out: Path) -> None:
    """Record until ctx.stop, then write what is queued for at most `stop_drain_s`, drop (and
    count) the rest and finish the file (index + summary). An existing `out` is never
    overwritten: the recording goes on in its next part (`X.1.mcap`, ...)."""
    if not 0.0 <= cfg.stop_drain_s <= SHUTDOWN_TIMEOUT_S - FINISH_RESERVE_S:
        raise ConfigError(
            f"recorder.stop_drain_s={cfg.stop_drain_s}: must be within 0..{SHUTDOWN_TIMEOUT_S - FINISH_RESERVE_S} s "
            f"(the file is finished after it, before the {SHUTDOWN_TIMEOUT_S} s shutdown limit)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    q: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
    path, f = create_part(out)
    dropped = [0, 0]  # messages, bytes left in the queue when the drain budget ran out
    with f:
        w = KeyWriter(f, cfg.chunk_size_bytes, cfg.compression,
                      {"robot": ctx.robot, "keys": cfg.keys, "host": os.uname().nodename})  # fmt: skip
        ctx.extra_stats = lambda: {
            "written": w.messages,
            "bytes_in": w.bytes_in,
            "queued": q.qsize(),
            "dropped_at_stop": dropped[0],
        }

        def on_sample(key: str, payload: bytes) -> None:
            # only enqueue: writing and compression stay off zenoh's thread; none once stopping
            if not ctx.stop.is_set():
                q.put((key, payload, time.time_ns()))

        ctx.bus.subscribe_raw(cfg.keys, on_sample)
        if path != out:
            ctx.log.warning("%s exists: recording to its next part %s", out, path)
        ctx.log.info("recording %s to %s", cfg.keys, path)
        ctx.ready()  # file open and subscribed
        next_flush = time.monotonic() + cfg.flush_interval_s
        while not ctx.stop.is_set():
            try:
                key, payload, t_ns = q.get(timeout=0.05)
                w.add(key, payload, t_ns)
                ctx.bus.counters.got(None)
            except queue.Empty:
                pass
            if time.monotonic() >= next_flush:
                w.flush()
                next_flush = time.monotonic() + cfg.flush_interval_s
        queued = q.qsize()
        dropped[:] = drain(q, w, cfg.stop_drain_s)
        if dropped[0]:
            ctx.log.warning("dropped %d of %d messages queued at stop (%.1f MB): the file is "
                            "finished within stop_drain_s=%.1f s", dropped[0], queued,
                            dropped[1] / 1e6, cfg.stop_drain_s)  # fmt: skip
        w.finish()
    ctx.log.info("wrote %d messages to %s", w.messages, path)


def drain(q: queue.SimpleQueue[tuple[str, bytes, int]], w: KeyWriter, budget_s: float) -> list[int]:
    """Write queued messages until the queue is empty or `budget_s` is spent, then empty the
    queue without writing; returns [messages, bytes] dropped."""
    deadline = time.monotonic() + budget_s
    while time.monotonic() < deadline:
        try:
            key, payload, t_ns = q.get_nowait()
        except queue.Empty:
            return [0, 0]
        w.add(key, payload, t_ns)
    n = nbytes = 0
    while True:
        try:
            _key, payload, _t = q.get_nowait()
        except queue.Empty:
            return [n, nbytes]
        n += 1
        nbytes += len(payload)
