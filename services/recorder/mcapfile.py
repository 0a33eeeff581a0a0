"""MCAP writing and reading for kinbot messages (no bus).

One channel per key, `message_encoding="msgpack"`, the key's JSON Schema from `schemas/`
(`encoding="jsonschema"`); log_time = receive time, publish_time = the message's `stamp_ns`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from common import codec, schemas


class RecordingError(Exception):
    """A recording that cannot be read; the message names the file and what is wrong."""


class KeyWriter:
    """Thread-safe MCAP writer that registers a channel (and its schema) per key on first use."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 4 << 20, compression: str = "zstd",
                 metadata: dict[str, str] | None = None) -> None:  # fmt: skip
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
        self.messages = 0
        self.bytes_in = 0

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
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

    def add(
        self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        if publish_time_ns is None:
            publish_time_ns = codec.peek_stamp_ns(payload) or log_time_ns
        with self._lock:
            cid = self._channel(key)
            self._w.add_message(cid, log_time=log_time_ns, data=payload,
                                publish_time=publish_time_ns, sequence=self._seq[cid])  # fmt: skip
            self._seq[cid] += 1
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
    log_time_ns: int
    publish_time_ns: int


def iter_recording(path: Path, keys: str | None = None) -> Iterator[Recorded]:
    """Messages of a finished recording in log-time order."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, msg in reader.iter_messages(log_time_order=True):
                if keys is None or key_matches(keys, channel.topic):
                    yield Recorded(channel.topic, msg.data, msg.log_time, msg.publish_time)
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (McapError, ValueError, OSError) as e:
        raise RecordingError(
            f"{path}: not a readable MCAP recording ({e}); try `recover`"
        ) from None


def key_matches(expr: str, key: str) -> bool:
    import zenoh

    return bool(zenoh.KeyExpr(expr).intersects(zenoh.KeyExpr(key)))


def salvage(path: Path) -> tuple[list[Schema], list[Channel], list[Message], str]:
    """Every schema, channel and message of complete records, reading until the damage."""
    found_schemas: list[Schema] = []
    channels: list[Channel] = []
    messages: list[Message] = []
    why = "end of file"
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    found_schemas.append(rec)
                elif isinstance(rec, Channel):
                    channels.append(rec)
                elif isinstance(rec, Message):
                    messages.append(rec)
        except Exception as e:  # noqa: BLE001 - any damage ends the salvage, keeping what came before
            why = f"stopped at damage: {type(e).__name__}: {e}"
    return found_schemas, channels, messages, why


def summarise(path: Path) -> dict[str, Any]:
    """Channels, schemas, counts, rates and duration, from the summary when it exists."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (McapError, ValueError) as e:
        raise RecordingError(f"{path}: not an MCAP file ({e})") from None
    if summary is None or summary.statistics is None:
        raise RecordingError(f"{path}: no summary (the writer did not finish); run `recover`")
    st = summary.statistics
    dur_s = max(0.0, (st.message_end_time - st.message_start_time) / 1e9)
    chans = []
    for cid, ch in sorted(summary.channels.items()):
        n = st.channel_message_counts.get(cid, 0)
        sch = summary.schemas.get(ch.schema_id)
        chans.append({"key": ch.topic, "schema": sch.name if sch else "", "messages": n,
                      "rate_hz": n / dur_s if dur_s > 0 else 0.0})  # fmt: skip
    return {
        "file": str(path),
        "messages": st.message_count,
        "channels": chans,
        "schemas": sorted({c["schema"] for c in chans if c["schema"]}),
        "duration_s": dur_s,
        "start_ns": st.message_start_time,
        "chunks": st.chunk_count,
        "bytes": path.stat().st_size,
        "recorded_at": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(st.message_start_time / 1e9)),
    }


def recover(broken: Path, out: Path) -> dict[str, Any]:
    """Write every complete record of `broken` into a new, finished file `out`."""
    if not broken.exists():
        raise RecordingError(f"{broken}: no such file")
    if out.resolve() == broken.resolve():
        raise RecordingError("recover writes a new file: OUT must differ from BROKEN")
    found_schemas, channels, messages, why = salvage(broken)
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="kinbot recover")
        sids = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in found_schemas}
        cids = {
            c.id: w.register_channel(
                c.topic, c.message_encoding, sids.get(c.schema_id, 0), c.metadata
            )
            for c in channels
        }
        kept = 0
        for m in messages:
            if m.channel_id in cids:
                w.add_message(cids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                kept += 1
        w.finish()
    tmp.replace(out)
    return {"messages": kept, "channels": len(cids), "note": why}
