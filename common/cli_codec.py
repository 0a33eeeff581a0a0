"""msgpack codec for the `zenoh` command-line client (package zenoh-cli).

Registered through the `zenoh_cli.codecs.encoders` / `.decoders` entry points, so

    zenoh --mode client --connect tcp/127.0.0.1:7447 put -k kinbot/r1/goal --encoder msgpack -v '{"x": 6, "y": 3.5}'
    zenoh --mode client --connect tcp/127.0.0.1:7447 get -s 'kinbot/**/stats' --decoder msgpack

The encoder reads JSON, looks up the schema of the key, fills the fields the schema gives
defaults for (and `stamp_ns` = now when it is 0 or absent), validates, and packs; an invalid
value stops the command with the schema's reason. The decoder prints one JSON line, numpy arrays
as dtype, shape and a short summary.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from common import codec, schemas
from common.errors import MessageError


class CliCodecError(SystemExit):
    """Stops the zenoh CLI with a readable message instead of a traceback."""


def encode(key: str, value: str) -> bytes:
    try:
        msg = json.loads(value)
    except json.JSONDecodeError as e:
        raise CliCodecError(f"msgpack encoder: value is not JSON: {e}") from None
    if not isinstance(msg, dict):
        raise CliCodecError("msgpack encoder: the value must be a JSON object")
    key = key.split("?", 1)[0]
    # a key with a queryable takes its request schema (`get -v`), any other its sample schema
    schema = schemas.for_key(key, query=True) or schemas.for_key(key)
    if schema is not None:
        props = schema.raw.get("properties", {})
        if "stamp_ns" in props and not msg.get("stamp_ns"):
            msg["stamp_ns"] = time.time_ns()
        try:
            schema.validate(msg)
        except MessageError as e:
            raise CliCodecError(f"msgpack encoder: {key}: {e}") from None
    return codec.encode(msg)


def _summary(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        out: dict[str, Any] = {"dtype": obj.dtype.str, "shape": list(obj.shape)}
        if obj.size and obj.dtype.kind in "iufb":
            finite = obj[np.isfinite(obj)] if obj.dtype.kind == "f" else obj
            if finite.size:
                out |= {
                    "min": finite.min().item(),
                    "max": finite.max().item(),
                    "mean": round(float(finite.mean()), 4),
                }
        return {"ndarray": out}
    if isinstance(obj, dict):
        return {k: _summary(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_summary(v) for v in obj]
    if isinstance(obj, bytes):
        return {"bytes": len(obj)}
    return obj


def decode(key: str, payload: bytes) -> str:
    try:
        msg = codec.decode(payload)
    except MessageError as e:
        return json.dumps({"key": str(key), "error": str(e)})
    return json.dumps(_summary(msg), allow_nan=True, default=str)
