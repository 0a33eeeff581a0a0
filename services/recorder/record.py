"""`record`: every sample on a key expression into an MCAP file, flushed at least once a second,
finished within a fixed budget on SIGTERM."""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from common import codec
from common.errors import ConfigError, ValidationError
from common.recording import KeyWriter, Refused, create_part, key_matches
from common.service import Context
from common.waiting import Deadline

SHUTDOWN_TIMEOUT_S = 4.5  # after SIGTERM the process exits hard; below the launcher's 5 s
FINISH_RESERVE_S = 1.5  # of it kept for the summary, the last chunk and closing the session


@dataclass(frozen=True)
class RecorderConfig:
    keys: str = "kinbot/**"
    flush_interval_s: float = 1.0
    batch_s: float = 0.05  # queued samples are written this often (s): one wake-up, not one each
    chunk_size_bytes: int = 4 << 20
    compression: str = "zstd"
    stop_drain_s: float = 2.0  # after SIGTERM: longest time spent writing what is still queued
    max_queued_bytes: int = 256 << 20  # samples arriving beyond it are dropped (memory bound)
    max_keys: int = 4096  # distinct keys per part; samples on further keys are refused
    # key expressions within `keys` that are not recorded (the process graph's `drops`)
    exclude: list[str] = field(default_factory=list)
    pack_depth: bool = True  # depth images (`depth_mm`) stored losslessly compressed
    # the expressions subscribed to, within `keys`; empty: `keys` itself. The launcher gives
    # the graph's outputs without `exclude` (graph.recorded_exprs): the router then never
    # sends the recorder what it would drop
    subscribe: list[str] = field(default_factory=list)
    # key expression -> most samples per second recorded on each of its keys, e.g.
    # {"kinbot/*/depth": 10}: depth at a third of its rate (the recording then stays under
    # 0.3 MB/s); empty: everything, at its rate
    rate_limits: dict[str, float] = field(default_factory=dict)


Item = tuple[str, bytes, int]  # key, payload, receive time (ns since the epoch)


class Matcher:
    """The index of the first of `exprs` a key falls under (-1: none); remembered per key (at
    most `MAX_KEYS` of them), so a sample costs a dict lookup."""

    MAX_KEYS = 4096

    def __init__(self, exprs: list[str]) -> None:
        self.exprs = list(exprs)
        self._known: dict[str, int] = {}

    def __call__(self, key: str) -> int:
        if not self.exprs:
            return -1
        hit = self._known.get(key)
        if hit is None:
            hit = next((i for i, e in enumerate(self.exprs) if key_matches(e, key)), -1)
            if len(self._known) < self.MAX_KEYS:
                self._known[key] = hit
        return hit


class Thinned:
    """`rate_limits`: at most that many samples per second are kept on each key under an
    expression (by receive time, keeping the cadence: a 30 Hz stream limited to 10 Hz keeps
    every third sample); the others are dropped and counted."""

    def __init__(self, limits: dict[str, float]) -> None:
        for expr, hz in limits.items():
            if not hz > 0:
                raise ConfigError(f"recorder.rate_limits: {expr!r}: {hz!r} Hz must be > 0")
        self.match = Matcher(list(limits))
        self.period_s = [1.0 / hz for hz in limits.values()]
        self._due: dict[str, float] = {}
        self.dropped = 0

    def __call__(self, key: str, now_s: float) -> bool:
        """Whether the sample on `key` arriving at `now_s` (monotonic s) is dropped."""
        i = self.match(key)
        if i < 0:
            return False
        period, due = self.period_s[i], self._due.get(key)
        if due is not None and now_s < due - 0.25 * period:  # frame jitter: a quarter period
            self.dropped += 1
            return True
        if due is not None or len(self._due) < Matcher.MAX_KEYS:
            self._due[key] = now_s + period if due is None or now_s > due + period else due + period
        return False


class Parts:
    """The recording's current part and its writer. A writer that raised (disk full, a bug) is
    left with what it flushed (readers read it up to its last complete chunk) and the next
    sample opens a new part, at most once per `REOPEN_S`."""

    REOPEN_S = 1.0

    def __init__(
        self, out: Path, cfg: RecorderConfig, metadata: dict[str, str], log: logging.Logger
    ) -> None:
        self.out, self.cfg, self.metadata, self.log = out, cfg, metadata, log
        self.messages = self.bytes_in = 0  # of the abandoned parts
        self._w: KeyWriter | None = None
        self._f: IO[bytes] | None = None
        self._next_open = 0.0
        self.path = self._open()

    def _open(self) -> Path:
        self._next_open = time.monotonic() + self.REOPEN_S
        path, f = create_part(self.out)
        try:
            self._w = KeyWriter(
                f, self.cfg.chunk_size_bytes, self.cfg.compression, self.metadata, self.cfg.max_keys
            )
        except BaseException:
            f.close()
            raise
        self._f, self.path = f, path
        return path

    def _writer(self) -> KeyWriter:
        if self._w is None:
            if time.monotonic() < self._next_open:
                raise OSError("no part open (the last one failed); retrying shortly")
            left = self.path
            self._open()
            self.log.warning(
                "recording goes on in %s (%s stopped at a write error)", self.path, left
            )
        assert self._w is not None
        return self._w

    @property
    def written(self) -> int:
        return self.messages + (self._w.messages if self._w else 0)

    @property
    def written_bytes(self) -> int:
        return self.bytes_in + (self._w.bytes_in if self._w else 0)

    def add(self, key: str, payload: bytes, t_ns: int) -> None:
        self._guard(lambda w: w.add(key, payload, t_ns))

    def flush(self) -> None:
        if self._w is not None:
            self._guard(KeyWriter.flush)

    def _guard(self, op: Callable[[KeyWriter], None]) -> None:
        w = self._writer()
        try:
            op(w)
        except Refused:
            raise
        except BaseException:
            self.abandon()
            raise

    def abandon(self) -> None:
        """Stop writing the current part without its summary: its state is no longer known."""
        if self._w is not None:
            self.messages += self._w.messages
            self.bytes_in += self._w.bytes_in
            self._w = None
        if self._f is not None:
            with contextlib.suppress(OSError):
                self._f.close()  # what the OS has is complete chunks and possibly a torn tail
            self._f = None

    def finish(self) -> None:
        if self._w is None or self._f is None:
            return
        try:
            self._w.finish()
            self._f.close()
        finally:
            self.abandon()


def record(cfg: RecorderConfig, ctx: Context, out: Path) -> None:
    """Record until ctx.stop, then write what is queued for at most `stop_drain_s`, drop (and
    count) the rest and finish the file (index + summary). An existing `out` is never
    overwritten: the recording goes on in its next part (`X.1.mcap`, ...). No sample can stop
    the loop: one that cannot be written is counted, logged once per kind and dropped."""
    if not 0.0 <= cfg.stop_drain_s <= SHUTDOWN_TIMEOUT_S - FINISH_RESERVE_S:
        raise ConfigError(
            f"recorder.stop_drain_s={cfg.stop_drain_s}: must be within 0..{SHUTDOWN_TIMEOUT_S - FINISH_RESERVE_S} s "
            f"(the file is finished after it, before the {SHUTDOWN_TIMEOUT_S} s shutdown limit)"
        )
    if cfg.max_queued_bytes <= 0 or not 1 <= cfg.max_keys <= 0xFFFF:
        raise ConfigError("recorder.max_queued_bytes must be > 0 and max_keys within 1..65535")
    if not 0 < cfg.batch_s <= 1.0:
        raise ConfigError(f"recorder.batch_s={cfg.batch_s}: must be within (0, 1] s")
    checked = (
        ("exclude", cfg.exclude),
        ("subscribe", cfg.subscribe),
        ("rate_limits", cfg.rate_limits),
    )
    for what, exprs in checked:
        for expr in exprs:
            try:
                key_matches(expr, cfg.keys)
            except Exception as e:  # noqa: BLE001 - zenoh's error for a malformed expression
                raise ConfigError(
                    f"recorder.{what}: {expr!r} is not a key expression ({e})"
                ) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    # not SimpleQueue: on CPython 3.11 its get(timeout) on an empty queue can wait for good
    # once a signal (our SIGTERM) interrupts it, and nothing is put after stop
    q: queue.Queue[Item] = queue.Queue()
    queued_bytes = [0]  # payload bytes in q
    qlock = threading.Lock()
    dropped = [0, 0]  # messages, bytes left in the queue when the drain budget ran out
    full = [0]  # samples dropped because the queue held max_queued_bytes
    excluded = Matcher(cfg.exclude)
    thinned = Thinned(cfg.rate_limits)
    skipped = [0]  # samples on excluded keys
    meta = {"robot": ctx.robot, "keys": cfg.keys, "host": os.uname().nodename}
    parts = Parts(out, cfg, meta, ctx.log)
    ctx.extra_stats = lambda: {
        "written": parts.written,
        "bytes_in": parts.written_bytes,
        "queued": q.qsize(),
        "queued_bytes": queued_bytes[0],
        "dropped_at_stop": dropped[0],
        "dropped_queue_full": full[0],
        "excluded": skipped[0],
        "thinned": thinned.dropped,
        "part": str(parts.path),
    }

    def on_sample(key: str, payload: bytes) -> None:
        # only enqueue: writing and compression stay off zenoh's thread; none once stopping
        if ctx.stop.is_set():
            return
        if excluded(key) >= 0:
            skipped[0] += 1
            return
        if thinned(key, time.monotonic()):
            return
        n = len(payload)
        with qlock:
            if queued_bytes[0] + n > cfg.max_queued_bytes:
                full[0] += 1
                first = full[0] == 1
            else:
                queued_bytes[0] += n
                q.put((key, payload, time.time_ns()))
                return
        if first:
            ctx.log.warning(
                "queue full (%d MB waiting): dropped a %d B sample on %s; further "
                "drops are counted in dropped_queue_full",
                queued_bytes[0] >> 20,
                n,
                key,
            )

    def take() -> Item | None:
        """The oldest queued sample, None when there is none (the writer never waits here)."""
        try:
            item = q.get_nowait()
        except queue.Empty:
            return None
        with qlock:
            queued_bytes[0] -= len(item[1])
        return item

    def write(item: Item) -> None:
        key, payload, t_ns = item
        try:
            if cfg.pack_depth:  # here, on the recorder's thread, once per sample
                payload = codec.pack_depth(payload)
            parts.add(key, payload, t_ns)
            ctx.bus.counters.got(None)
        except Refused as e:
            ctx.bus.counters.reject(key, ValidationError(str(e), e.reason))
        except Exception as e:  # noqa: BLE001 - one sample must never stop the recording
            ctx.bus.counters.error("recorder write", e)

    subscriptions = [ctx.bus.subscribe_raw(k, on_sample) for k in cfg.subscribe or [cfg.keys]]
    if parts.path != out:
        ctx.log.warning("%s exists: recording to its next part %s", out, parts.path)
    but = f" but {', '.join(cfg.exclude)}" if cfg.exclude else ""
    what = ", ".join(cfg.subscribe) if cfg.subscribe else cfg.keys
    ctx.log.info("recording %s%s to %s", what, but, parts.path)
    ctx.ready()  # file open and subscribed
    try:
        next_flush = time.monotonic() + cfg.flush_interval_s
        while not ctx.stop.wait(cfg.batch_s):
            # what came in since, in one go: the thread wakes at 1 / batch_s, not once per
            # sample (each wake-up costs more than writing a small sample); no more than was
            # queued, so a writer that falls behind still flushes and sees the stop
            for _ in range(q.qsize()):
                if (item := take()) is None:
                    break
                write(item)
            if time.monotonic() >= next_flush:
                try:
                    parts.flush()
                except Exception as e:  # noqa: BLE001 - e.g. disk full: the next sample retries
                    ctx.bus.counters.error("recorder flush", e)
                next_flush = time.monotonic() + cfg.flush_interval_s
        # nothing more arrives: zenoh runs no callback of ours (copying samples only to drop
        # them) while the queue is written, and none is running when the session closes
        t_stop = time.monotonic()
        for sub in subscriptions:
            ctx.bus.undeclare(sub)
        queued, t_unsubscribed = q.qsize(), time.monotonic()
        dropped[:] = drain(take, write, cfg.stop_drain_s)
        t_drained = time.monotonic()
        if dropped[0]:
            ctx.log.warning(
                "dropped %d of %d messages queued at stop (%.1f MB): the file is "
                "finished within stop_drain_s=%.1f s",
                dropped[0],
                queued,
                dropped[1] / 1e6,
                cfg.stop_drain_s,
            )
        parts.finish()
        phases = {"unsubscribe_s": round(t_unsubscribed - t_stop, 3)}
        phases["drain_s"] = round(t_drained - t_unsubscribed, 3)
        phases["finish_s"] = round(time.monotonic() - t_drained, 3)
    finally:
        parts.abandon()  # an exception above: close what is open, never truncate it
    ctx.log.info("wrote %d messages to %s", parts.written, parts.path, extra={"fields": phases})


def drain(
    take: Callable[[], Item | None], write: Callable[[Item], None], budget_s: float
) -> list[int]:
    """Write queued messages until the queue is empty or `budget_s` is spent, then empty the
    queue without writing; returns [messages, bytes] dropped."""
    deadline = Deadline(budget_s)
    while not deadline.expired():
        item = take()
        if item is None:
            return [0, 0]
        write(item)
    n = nbytes = 0
    while (item := take()) is not None:
        n += 1
        nbytes += len(item[1])
    return [n, nbytes]
