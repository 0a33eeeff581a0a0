"""A recording rewritten with Foxglove schemas (protobuf), through the same converter as the
live bridge; each converted message keeps the log time of the message it came from."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from common import codec, schemas
from common.errors import MessageError
from common.recording import iter_recording

from .convert import Converter


def export(
    src: Path, out: Path, keep_msgpack: bool = False, depth_rate_hz: float = 0.0
) -> dict[str, int]:
    """Write `out` from the recording `src`; returns {topic: messages written}. With
    `keep_msgpack` the original channels are copied too (their JSON Schemas with them)."""
    conv = Converter(depth_period_ns=int(1e9 / depth_rate_hz) if depth_rate_hz > 0 else 0)
    counts: dict[str, int] = {}
    part = out.with_name(out.name + ".part")  # `out` appears only once complete
    try:
        _write(src, part, conv, counts, keep_msgpack)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    part.replace(out)
    return counts


def _write(
    src: Path, part: Path, conv: Converter, counts: dict[str, int], keep_msgpack: bool
) -> None:
    with part.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="kinbot foxglove_bridge export")
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}

        def channel(topic: str, encoding: str, schema: str, sch_enc: str, data: bytes) -> int:
            cid = channel_ids.get(topic)
            if cid is None:
                sid = schema_ids.get(schema) if data else 0  # 0: a channel without schema
                if sid is None:
                    sid = schema_ids[schema] = w.register_schema(schema, sch_enc, data)
                cid = channel_ids[topic] = w.register_channel(topic, encoding, sid)
            return cid

        for rec in iter_recording(src):
            if keep_msgpack:
                text = _json_schema(rec.schema)
                enc = "jsonschema" if text else ""
                cid = channel(rec.key, rec.encoding, rec.schema, enc, text)
                w.add_message(cid, rec.log_time_ns, rec.payload, rec.publish_time_ns)
                counts[rec.key] = counts.get(rec.key, 0) + 1
            if rec.encoding != "msgpack" or not rec.schema:
                continue
            try:
                msg: Any = codec.decode(rec.payload)
                sch = _schema(rec.schema)
                if sch is None:
                    continue
                sch.validate(msg)
                converted = conv.convert(rec.schema, msg)
            except (MessageError, KeyError, TypeError, ValueError):
                continue  # a message the converter cannot read is left out, not the file
            for topic, fmsg in converted:
                s = fmsg.get_schema()
                cid = channel(topic, s.encoding, s.name, s.encoding, s.data)
                w.add_message(cid, rec.log_time_ns, fmsg.encode(), rec.log_time_ns)
                counts[topic] = counts.get(topic, 0) + 1
        w.finish()


@cache
def _schema(name: str) -> schemas.Schema | None:
    try:
        return schemas.get(name)
    except KeyError:
        return None


def _json_schema(name: str) -> bytes:
    sch = _schema(name) if name else None
    return sch.text if sch else b""
