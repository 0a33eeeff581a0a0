"""`record`: every sample on a key expression into an MCAP file, flushed at least once a second."""

from __future__ import annotations

import os
import queue
import time
from dataclasses import dataclass
from pathlib import Path

from common.service import Context
from services.recorder.mcapfile import KeyWriter


@dataclass(frozen=True)
class RecorderConfig:
    keys: str = "kinbot/**"
    flush_interval_s: float = 1.0
    chunk_size_bytes: int = 4 << 20
    compression: str = "zstd"


def record(cfg: RecorderConfig, ctx: Context, out: Path) -> None:
    """Record until ctx.stop; the file is finished (index + summary) on a clean stop."""
    out.parent.mkdir(parents=True, exist_ok=True)
    q: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
    with open(out, "wb") as f:
        w = KeyWriter(f, cfg.chunk_size_bytes, cfg.compression,
                      {"robot": ctx.robot, "keys": cfg.keys, "host": os.uname().nodename})  # fmt: skip
        ctx.extra_stats = lambda: {
            "written": w.messages,
            "bytes_in": w.bytes_in,
            "queued": q.qsize(),
        }
        # the zenoh callback only enqueues: writing and compression stay off its thread
        ctx.bus.subscribe_raw(cfg.keys, lambda k, p: q.put((k, p, time.time_ns())))
        ctx.log.info("recording %s to %s", cfg.keys, out)
        next_flush = time.monotonic() + cfg.flush_interval_s
        while True:
            try:
                key, payload, t_ns = q.get(timeout=0.05)
                w.add(key, payload, t_ns)
                ctx.bus.counters.got(None)
            except queue.Empty:
                if ctx.stop.is_set():
                    break
            if time.monotonic() >= next_flush:
                w.flush()
                next_flush = time.monotonic() + cfg.flush_interval_s
        w.finish()
    ctx.log.info("wrote %d messages to %s", w.messages, out)
