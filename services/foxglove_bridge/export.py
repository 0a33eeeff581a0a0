"""A recording rewritten with Foxglove schemas (protobuf), through the same converter as the
live bridge; each converted message keeps the log time of the message it came from."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from common import codec, schemas
from common.errors import MessageError
from common.gridmap import GridMap
from common.recording import Recorded, iter_recording

from .convert import INPUTS, Converter, Out, map_message


def export(
    src: Path,
    out: Path,
    keep_msgpack: bool = False,
    depth_rate_hz: float = 0.0,
    site_map: GridMap | None = None,
    site: str = "lab",
    robot: str = "r1",
) -> dict[str, int]:
    """Write `out` from the recording `src`; returns {topic: messages written}. With
    `keep_msgpack` the original channels are copied too (their JSON Schemas with them).
    A recording holds no map (it is a query answer): `site_map` is written at its start."""
    conv = Converter(depth_period_ns=int(1e9 / depth_rate_hz) if depth_rate_hz > 0 else 0)
    part = out.with_name(out.name + ".part")  # `out` appears only once complete
    try:
        with part.open("wb") as f:
            w = McapOut(f)
            for rec in iter_recording(src):
                if site_map is not None:
                    w.converted(conv.convert("Map", map_message(site_map, site)), rec.log_time_ns)
                    site_map = None
                if keep_msgpack:
                    w.copy(rec)
                w.converted(converted(conv, rec, robot), rec.log_time_ns)
            w.finish()
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    part.replace(out)
    return w.counts


def converted(conv: Converter, rec: Recorded, robot: str) -> Out:
    """The Foxglove messages of one record of `robot`'s inputs; none for one that does not
    decode or fit its schema (it is left out, not the file)."""
    prefix = f"kinbot/{robot}/"
    suffix = rec.key[len(prefix) :] if rec.key.startswith(prefix) else ""
    if rec.encoding != "msgpack" or INPUTS.get(suffix) != rec.schema:
        return []
    sch = _schema(rec.schema)
    if sch is None:
        return []
    try:
        msg: Any = sch.validate(codec.decode(rec.payload))
        return conv.convert(rec.schema, msg)
    except (MessageError, KeyError, TypeError, ValueError):
        return []


class McapOut:
    """An MCAP writer registering a channel (and its schema) per topic on first use."""

    def __init__(self, f: Any) -> None:
        self.w = Writer(f, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="kinbot foxglove_bridge export")
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def channel(self, topic: str, encoding: str, schema: str, sch_enc: str, data: bytes) -> int:
        cid = self.channel_ids.get(topic)
        if cid is None:
            sid = self.schema_ids.get(schema) if data else 0  # 0: a channel without schema
            if sid is None:
                sid = self.schema_ids[schema] = self.w.register_schema(schema, sch_enc, data)
            cid = self.channel_ids[topic] = self.w.register_channel(topic, encoding, sid)
        return cid

    def add(self, cid: int, topic: str, data: bytes, log_time_ns: int, publish_ns: int) -> None:
        self.w.add_message(cid, log_time_ns, data, publish_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def copy(self, rec: Recorded) -> None:
        text = _json_schema(rec.schema)
        cid = self.channel(rec.key, rec.encoding, rec.schema, "jsonschema" if text else "", text)
        self.add(cid, rec.key, rec.payload, rec.log_time_ns, rec.publish_time_ns)

    def converted(self, out: Out, log_time_ns: int) -> None:
        for topic, fmsg in out:
            s = fmsg.get_schema()
            cid = self.channel(topic, s.encoding, s.name, s.encoding, s.data)
            self.add(cid, topic, fmsg.encode(), log_time_ns, log_time_ns)

    def finish(self) -> None:
        self.w.finish()


@cache
def _schema(name: str) -> schemas.Schema | None:
    try:
        return schemas.get(name)
    except KeyError:
        return None


def _json_schema(name: str) -> bytes:
    sch = _schema(name) if name else None
    return sch.text if sch else b""
