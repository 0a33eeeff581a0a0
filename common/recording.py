"""MCAP writing and reading for kinbot messages (no bus).

One channel per key, `message_encoding="msgpack"`, the key's JSON Schema from `schemas/`
(`encoding="jsonschema"`); log_time = publish_time = receive time (a message's own `stamp_ns`
is never trusted for a record; it stays in the payload, `Recorded.stamp_ns`).
A recording is `X.mcap` and its later parts `X.1.mcap`, ... (`recording_parts`); readers take
the first name, read every part, and read an unfinished part up to its last complete chunk.
"""

from __future__ import annotations

import glob
import io
import itertools
import logging
import os
import struct
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer

from common import codec, schemas

log = logging.getLogger("kinbot.recording")


class RecordingError(Exception):
    """A recording that cannot be read; the message names the file and what is wrong."""


U64 = 1 << 64


class Refused(Exception):
    """A sample the writer will not record; `reason` is a short kind for stats."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


class KeyWriter:
    """Thread-safe MCAP writer that registers a channel (and its schema) per key on first use.

    Nothing a sample carries reaches the MCAP records but its key and bytes: log_time and
    publish_time are the receive time given by the caller. A sample that cannot be recorded
    raises `Refused` before the writer is touched, so the file stays valid."""

    def __init__(
        self,
        stream: IO[bytes],
        chunk_size: int = 4 << 20,
        compression: str = "zstd",
        metadata: dict[str, str] | None = None,
        max_keys: int = 4096,
    ) -> None:
        self._w = Writer(
            stream, chunk_size=chunk_size, compression=CompressionType[compression.upper()]
        )
        self._w.start(profile="", library="kinbot")
        if metadata:
            self._w.add_metadata("kinbot", metadata)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._lock = threading.Lock()
        self.max_keys = min(max_keys, 0xFFFF)  # MCAP channel ids are 16 bits
        self.messages = 0
        self.bytes_in = 0

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            if len(self._channels) >= self.max_keys:
                raise Refused("too many keys", f"{key}: already {self.max_keys} keys in this file")
            try:
                key.encode()
            except UnicodeError:
                raise Refused("bad key", f"{key!r}: not UTF-8") from None
            sch = schemas.for_key(key)
            sid = 0
            if sch is not None:
                sid = self._schemas.get(sch.name) or self._w.register_schema(
                    name=sch.name, encoding="jsonschema", data=sch.text
                )
                self._schemas[sch.name] = sid
            cid = self._w.register_channel(topic=key, message_encoding="msgpack", schema_id=sid)
            self._channels[key] = cid
            self._seq[cid] = 0
        return cid

    def add(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """Append one sample received at `log_time_ns` (ns since the epoch), which is also its
        publish_time; the message's own `stamp_ns` stays inside the payload."""
        if not isinstance(log_time_ns, int) or not 0 <= log_time_ns < U64:
            raise Refused("bad receive time", f"{key}: receive time {log_time_ns!r} ns")
        if not isinstance(payload, bytes):
            raise Refused("bad payload", f"{key}: payload is {type(payload).__name__}, not bytes")
        with self._lock:
            cid = self._channel(key)
            self._w.add_message(
                cid,
                log_time=log_time_ns,
                data=payload,
                publish_time=log_time_ns,
                sequence=self._seq[cid],
            )
            self._seq[cid] = (self._seq[cid] + 1) % (1 << 32)
            self.messages += 1
            self.bytes_in += len(payload)

    def flush(self) -> None:
        """Close the open chunk and push it to the OS: a SIGKILL after this loses nothing before."""
        with self._lock:
            self._w.flush()

    def finish(self) -> None:
        with self._lock:
            self._w.finish()


@dataclass
class Recorded:
    key: str
    payload: bytes
    log_time_ns: int  # receive time
    publish_time_ns: int  # the receive time too (older recordings: the message's stamp)
    encoding: str = "msgpack"  # the channel's message encoding
    schema: str = ""  # name of the schema the channel was recorded with ("" for none)

    @property
    def stamp_ns(self) -> int | None:
        """The message's own `stamp_ns` from its payload; None if it has none or is garbage."""
        return codec.peek_stamp_ns(self.payload)


def _warn(note: str) -> None:
    log.warning("%s", note)


def recording_parts(path: Path) -> list[Path]:
    """The files of the recording named `path`, in order: `X.mcap`, then `X.1.mcap`,
    `X.2.mcap`, ... (a recorder restarted on an existing name writes the next part)."""
    path = Path(path)
    numbered = []
    for p in path.parent.glob(f"{glob.escape(path.stem)}.*{glob.escape(path.suffix)}"):
        n = p.name[len(path.stem) + 1 : len(p.name) - len(path.suffix)]
        if n.isdigit():
            numbered.append((int(n), p))
    return ([path] if path.exists() else []) + [p for _, p in sorted(numbered)]


def create_part(path: Path) -> tuple[Path, IO[bytes]]:
    """Open the first free part of `path` for writing (`X.mcap`, else `X.1.mcap`, ...);
    never truncates an existing file."""
    path = Path(path)
    for n in itertools.count():
        p = path if n == 0 else path.with_name(f"{path.stem}.{n}{path.suffix}")
        try:
            return p, open(p, "xb")
        except FileExistsError:
            continue
    raise AssertionError("unreachable")


@dataclass
class PartRead:
    """What reading one file of a recording found."""

    path: Path
    finished: bool = False  # it has a summary
    messages: int = 0
    chunks: int = 0
    first_ns: int = 0
    last_ns: int = 0
    problem: str = ""  # why reading stopped before the end of the data ("" if it did not)
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)  # messages per channel id
    # bytes on disk per channel id: each chunk's compressed size shared among its channels in
    # proportion to their bytes in it (a chunk compresses every key together)
    stored: dict[int, float] = field(default_factory=dict)

    def _store(self, sizes: dict[int, int], on_disk: int) -> None:
        total = sum(sizes.values())
        for cid, n in sizes.items():
            self.stored[cid] = self.stored.get(cid, 0.0) + on_disk * n / total

    def _count(self, m: Message) -> None:
        self.first_ns = min(self.first_ns, m.log_time) if self.messages else m.log_time
        self.last_ns = max(self.last_ns, m.log_time)
        self.messages += 1
        self.counts[m.channel_id] = self.counts.get(m.channel_id, 0) + 1

    def note(self) -> str:
        """One line about a file not read to its end ("" when it was)."""
        if self.finished and not self.problem:
            return ""
        what = "damaged" if self.finished else "unfinished (writer stopped before the summary)"
        if self.problem and not self.problem.startswith("truncated"):
            what += f", {self.problem}"
        at = (self.last_ns - self.first_ns) / 1e9
        return (
            f"{self.path}: {what}; read {self.messages} messages up to the last complete "
            f"chunk at {at:.1f} s"
        )


def _damage(e: Exception) -> str:
    if isinstance(e, (EndOfFile, struct.error)):
        return "truncated"
    if isinstance(e, CRCValidationError):
        return "a chunk fails its CRC"
    if isinstance(e, RecordLengthLimitExceeded):
        return f"{str(e).split(' that ')[0]}, more than the file holds"
    if isinstance(e, ChunkTooBig):
        return str(e)
    return f"{type(e).__name__}: {e}".rstrip(": ")[:200]


MAX_CHUNK_BYTES = 2 << 30  # no kinbot chunk comes near (4 MB + one payload of <= 256 MB)


class ChunkTooBig(Exception):
    pass


class _Capped(io.BufferedReader):
    """A file that never reads past its end, however much is asked: a damaged length field
    claiming terabytes costs nothing instead of an allocation of that size."""

    def __init__(self, path: Path) -> None:
        super().__init__(io.FileIO(path, "rb"))
        self.size = os.fstat(self.fileno()).st_size

    def read(self, n: int | None = -1, /) -> bytes:
        if n is not None and n > 0:
            n = min(n, max(0, self.size - self.tell()))
            if n == 0:
                return b""
        return super().read(n)


def _summary(f: IO[bytes]) -> Summary | None:
    """The summary of a finished file, None if it has none (or one that cannot be trusted)."""
    try:
        s = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - no readable summary: the file is read linearly instead
        return None
    if s is None or s.statistics is None:
        return None
    if any(c.uncompressed_size > MAX_CHUNK_BYTES for c in s.chunk_indexes):
        return None  # read linearly: each chunk is checked before it is decompressed
    return s


def _chunk_records(rec: Chunk) -> list[Any]:
    if rec.uncompressed_size > MAX_CHUNK_BYTES:
        raise ChunkTooBig(
            f"a chunk claims {rec.uncompressed_size} bytes uncompressed, more "
            f"than {MAX_CHUNK_BYTES >> 30} GiB"
        )
    return list(breakup_chunk(rec, validate_crc=True))  # whole or nothing


def read_part(path: Path, part: PartRead) -> Iterator[tuple[Channel, Message]]:
    """Messages of one file; a finished file in log-time order, an unfinished or damaged one in
    file order (the recorder's receive order) up to its last complete chunk. Fills `part`."""
    with _Capped(path) as f:
        summary = _summary(f)
        if summary is not None:
            part.finished = True
            part.channels, part.schemas = dict(summary.channels), dict(summary.schemas)
            part.chunks = len(summary.chunk_indexes)
            f.seek(0)
            try:
                reader = make_reader(f, validate_crcs=True)
                for _schema, channel, m in reader.iter_messages(log_time_order=True):
                    part._count(m)
                    yield channel, m
            except Exception as e:  # noqa: BLE001 - a damaged chunk ends this file's messages
                part.problem = _damage(e)
            return
        f.seek(0)
        try:
            records_of = StreamReader(
                f, skip_magic=False, emit_chunks=True, record_size_limit=max(f.size, 1)
            ).records
            for rec in records_of:
                if isinstance(rec, Chunk):
                    records = _chunk_records(rec)
                    part.chunks += 1
                    sizes: dict[int, int] = {}
                    for r in records:
                        if isinstance(r, Message):
                            sizes[r.channel_id] = sizes.get(r.channel_id, 0) + _size(r)
                    part._store(sizes, len(rec.data))
                else:
                    records = [rec]
                    if isinstance(rec, Message):
                        part._store({rec.channel_id: _size(rec)}, _size(rec))
                for r in records:
                    if isinstance(r, Schema):
                        part.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        part.channels[r.id] = r
                    elif isinstance(r, Message) and r.channel_id in part.channels:
                        part._count(r)
                        yield part.channels[r.channel_id], r
        except Exception as e:  # noqa: BLE001 - any damage ends the file, keeping what came before
            part.problem = _damage(e)


MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time


def _size(m: Message) -> int:
    return MESSAGE_HEAD + len(m.data)


MESSAGE_INDEX = 0x07


def _message_index(data: bytes) -> Iterator[tuple[int, int]]:
    """(offset in the chunk, channel id) of each message in a chunk's MessageIndex records:
    opcode u8 | length u64 | channel id u16 | u32 bytes of (log time u64, offset u64) pairs."""
    pos = 0
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        body = data[pos + 9 : pos + 9 + n]
        pos += 9 + n
        if op != MESSAGE_INDEX or len(body) < 6:
            continue
        cid, size = struct.unpack_from("<HI", body)
        pairs = body[6 : 6 + size]
        for _t, offset in struct.iter_unpack("<QQ", pairs[: len(pairs) // 16 * 16]):
            yield offset, cid


def _stored_from_index(f: IO[bytes], summary: Summary) -> dict[int, float]:
    """`PartRead.stored` of a finished file from its chunk and message indexes (no chunk is
    decompressed): a message's size is the distance to the next one in its chunk."""
    part = PartRead(Path())
    for ci in summary.chunk_indexes:
        f.seek(ci.chunk_start_offset + ci.chunk_length)
        data = f.read(ci.message_index_length)
        starts = sorted(_message_index(data))
        ends = [o for o, _ in starts[1:]] + [ci.uncompressed_size]
        sizes: dict[int, int] = {}
        for (start, cid), end in zip(starts, ends, strict=True):
            sizes[cid] = sizes.get(cid, 0) + end - start
        if sizes:
            part._store(sizes, ci.compressed_size)
    return part.stored


def _stored_part(path: Path, summary: Summary) -> dict[int, float]:
    try:
        with _Capped(path) as f:
            return _stored_from_index(f, summary)
    except Exception:  # noqa: BLE001 - a damaged index: no sizes (info still lists the keys)
        return {}


def iter_recording(
    path: Path, keys: str | None = None, on_note: Callable[[str], None] = _warn
) -> Iterator[Recorded]:
    """Messages of a recording and its later parts (`recording_parts`), each part in log-time
    order. A part whose writer did not finish is read up to its last complete chunk and
    reported once through `on_note`; only a recording with nothing readable raises."""
    parts = recording_parts(Path(path))
    if not parts:
        raise RecordingError(f"{path}: no such file")
    match: dict[str, bool] = {}
    empty: list[str] = []
    total = 0
    for p in parts:
        part = PartRead(p)
        for channel, m in read_part(p, part):
            if keys is not None and channel.topic not in match:
                match[channel.topic] = key_matches(keys, channel.topic)
            if keys is None or match[channel.topic]:
                sch = part.schemas.get(channel.schema_id)
                yield Recorded(
                    channel.topic,
                    m.data,
                    m.log_time,
                    m.publish_time,
                    channel.message_encoding,
                    sch.name if sch else "",
                )
        total += part.messages
        if part.messages == 0 and part.problem:
            empty.append(f"{p}: {_unreadable(part)}")
        elif part.note():
            on_note(part.note())
    if empty and not total:
        raise RecordingError("; ".join(empty))
    for e in empty:
        on_note(e + " (skipped)")


def _unreadable(part: PartRead) -> str:
    size = part.path.stat().st_size
    if size == 0:
        return "empty file"
    if part.problem.startswith("InvalidMagic") or size < 8:
        return "not an MCAP recording"
    return "nothing readable (no complete chunk)"


def key_matches(expr: str, key: str) -> bool:
    import zenoh

    return bool(zenoh.KeyExpr(expr).intersects(zenoh.KeyExpr(key)))


def summarise(path: Path, verify: bool = False) -> dict[str, Any]:
    """Channels, schemas, counts, rates and duration of a recording and its later parts: from
    the summary of a finished part (with `verify`, by reading it and checking every chunk's
    CRC), by reading an unfinished one up to its last complete chunk. `notes` has one line per
    part that was not read to its end."""
    paths = recording_parts(Path(path))
    if not paths:
        raise RecordingError(f"{path}: no such file")
    parts = []
    for p in paths:
        part = PartRead(p)
        with _Capped(p) as f:
            summary = None if verify else _summary(f)
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            part.finished, part.chunks = True, st.chunk_count
            part.channels, part.schemas = dict(summary.channels), dict(summary.schemas)
            part.counts = dict(st.channel_message_counts)
            part.messages = st.message_count
            part.first_ns, part.last_ns = st.message_start_time, st.message_end_time
            part.stored = _stored_part(p, summary)
        else:
            for _ in read_part(p, part):
                pass
            if part.finished and not part.problem:  # read in log-time order: no chunk sizes
                with _Capped(p) as f:
                    s = _summary(f)
                part.stored = _stored_part(p, s) if s is not None else {}
        parts.append(part)
    bad = [q for q in parts if q.problem and not q.messages]
    good = [q for q in parts if q not in bad]
    if not good:
        raise RecordingError("; ".join(f"{q.path}: {_unreadable(q)}" for q in bad))
    counts: dict[str, int] = {}
    stored: dict[str, float] = {}
    schema_of: dict[str, str] = {}
    encoding_of: dict[str, str] = {}
    for q in good:
        for cid, ch in q.channels.items():
            counts[ch.topic] = counts.get(ch.topic, 0) + q.counts.get(cid, 0)
            stored[ch.topic] = stored.get(ch.topic, 0.0) + q.stored.get(cid, 0.0)
            sch = q.schemas.get(ch.schema_id)
            schema_of.setdefault(ch.topic, sch.name if sch else "")
            encoding_of.setdefault(ch.topic, ch.message_encoding)
    timed = [q for q in good if q.messages]
    start_ns = min((q.first_ns for q in timed), default=0)
    end_ns = max((q.last_ns for q in timed), default=0)
    dur_s = max(0.0, (end_ns - start_ns) / 1e9)
    chans = [
        {
            "key": k,
            "schema": schema_of[k],
            "encoding": encoding_of[k],
            "messages": n,
            "rate_hz": n / dur_s if dur_s > 0 else 0.0,
            "stored_bytes": round(stored[k]),
            "bytes_per_s": stored[k] / dur_s if dur_s > 0 else 0.0,
        }
        for k, n in sorted(counts.items())
    ]
    size = sum(q.path.stat().st_size for q in parts)
    return {
        "file": str(path),
        "parts": [str(q.path) for q in parts],
        "notes": [q.note() for q in good if q.note()]
        + [f"{q.path}: {_unreadable(q)} (skipped)" for q in bad],
        "messages": sum(q.messages for q in good),
        "channels": chans,
        "schemas": sorted({c["schema"] for c in chans if c["schema"]}),
        "duration_s": dur_s,
        "start_ns": start_ns,
        "chunks": sum(q.chunks for q in good),
        "bytes": size,
        "bytes_per_s": size / dur_s if dur_s > 0 else 0.0,  # the files' bytes per second
        "recorded_at": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(start_ns / 1e9)),
    }


def recover(broken: Path, out: Path) -> dict[str, Any]:
    """Write every message of the complete chunks of `broken` into a new, finished file `out`.
    `out` appears whole or not at all: it is written under a temporary name, linked to `out`
    only if nothing is there (never overwritten) and the temporary file is always removed."""
    if not broken.exists():
        raise RecordingError(f"{broken}: no such file")
    if out.exists():
        raise RecordingError(f"{out} exists: recover writes a new file, give another OUT")
    part = PartRead(broken)
    cids: dict[int, int] = {}
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    tmp = Path(tmp_name)
    try:
        with open(fd, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="kinbot recover")
            sids: dict[int, int] = {}
            for c, m in read_part(broken, part):
                if c.id not in cids:
                    sch = part.schemas.get(c.schema_id)
                    if sch is not None and sch.id not in sids:
                        sids[sch.id] = w.register_schema(sch.name, sch.encoding, sch.data)
                    cids[c.id] = w.register_channel(
                        c.topic, c.message_encoding, sids.get(c.schema_id, 0), c.metadata
                    )
                w.add_message(cids[c.id], m.log_time, m.data, m.publish_time, m.sequence)
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # the mode of any new file, not mkstemp's 0600
        if part.problem and not part.messages:
            raise RecordingError(f"{broken}: {_unreadable(part)}")
        try:
            os.link(tmp, out)  # fails if `out` appeared meanwhile: never replaced
        except FileExistsError:
            raise RecordingError(
                f"{out} exists: recover writes a new file, give another OUT"
            ) from None
    finally:
        tmp.unlink(missing_ok=True)
    return {
        "messages": part.messages,
        "channels": len(cids),
        "note": part.note() or "the file was finished; copied",
    }
