"""JSON Schemas of every message (`schemas/*.schema.json`), compiled once, and key → schema lookup.

Conventions on top of JSON Schema draft-07:
- `x-ndarray: {dtype: [...], ndim: N, max_dim: M}` marks a numpy array field. Before validation
  each array is replaced by `{"dtype": ..., "shape": [...]}` and checked against that.
- Scalar floats must be finite everywhere (JSON Schema cannot say so); arrays may hold NaN.
- Every field states its physical range: numbers a minimum and a maximum (coordinates within
  ±1e5 m, stamps before 2100, counts below 2**53), strings a maxLength, lists a maxItems (a test
  checks), so a receiver never sees a value its arithmetic cannot take.
- `x-keys` lists the key expressions whose samples/replies carry this message, `x-query-keys`
  those whose query payloads do.
- `examples` hold at least one valid message; `{"$ndarray": {dtype, shape, fill}}` stands for an
  array in them.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import fastjsonschema
import numpy as np

from common.errors import ValidationError
from common.paths import ROOT

SCHEMA_DIR = ROOT / "schemas"


@dataclass(frozen=True)
class Schema:
    name: str
    raw: dict[str, Any]
    text: bytes  # the schema file as written, for MCAP channels
    check: Callable[[Any], Any]

    def validate(self, msg: Any) -> dict[str, Any]:
        """Return `msg` with defaults filled in; raise ValidationError otherwise."""
        if not isinstance(msg, dict):
            raise ValidationError(f"{self.name}: expected a map, got {type(msg).__name__}")
        shadow = _shadow(msg, self.name)
        try:
            filled = self.check(shadow)
        except fastjsonschema.JsonSchemaValueException as e:
            raise ValidationError(f"{self.name}: {e.message}") from None
        # defaults land in the shadow copy; copy new top-level keys back
        for k, v in filled.items():
            if k not in msg:
                msg[k] = v
        return msg

    def examples(self) -> list[dict[str, Any]]:
        return [_materialise(copy.deepcopy(e)) for e in self.raw.get("examples", [])]


def _shadow(obj: Any, where: str) -> Any:
    """A copy fit for JSON Schema: arrays become {dtype, shape}; non-finite floats are refused."""
    if isinstance(obj, dict):
        return {k: _shadow(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, list):
        return [_shadow(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, float) and not math.isfinite(obj):
        raise ValidationError(f"{where}: {obj} where a finite number is required", "nonfinite")
    if isinstance(obj, np.ndarray):
        return {"dtype": obj.dtype.str, "shape": list(obj.shape)}
    return obj


def _materialise(obj: Any) -> Any:
    if isinstance(obj, dict):
        if set(obj) == {"$ndarray"}:
            spec = obj["$ndarray"]
            return np.full(spec["shape"], spec.get("fill", 0), dtype=np.dtype(spec["dtype"]))
        return {k: _materialise(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_materialise(v) for v in obj]
    return obj


def _expand_ndarray(node: Any) -> Any:
    if isinstance(node, dict):
        if "x-ndarray" in node:
            spec = node["x-ndarray"]
            return {
                "type": "object",
                "required": ["dtype", "shape"],
                "properties": {
                    "dtype": {"enum": spec["dtype"]},
                    "shape": {
                        "type": "array",
                        "minItems": spec["ndim"],
                        "maxItems": spec["ndim"],
                        "items": {"type": "integer", "minimum": 0, "maximum": spec["max_dim"]},
                    },
                },
            }
        return {k: _expand_ndarray(v) for k, v in node.items() if k != "examples"}
    if isinstance(node, list):
        return [_expand_ndarray(v) for v in node]
    return node


@cache
def get(name: str) -> Schema:
    """The compiled schema called `name` (file `schemas/<name>.schema.json`)."""
    path = SCHEMA_DIR / f"{name}.schema.json"
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise KeyError(f"no schema named {name!r} in {SCHEMA_DIR}") from None
    raw = json.loads(text)
    check = fastjsonschema.compile(_expand_ndarray(raw), use_default=True)
    return Schema(name, raw, text, check)


@cache
def names() -> tuple[str, ...]:
    return tuple(
        sorted(p.name.removesuffix(".schema.json") for p in SCHEMA_DIR.glob("*.schema.json"))
    )


def _chunks_match(pattern: list[str], key: list[str]) -> bool:
    if not pattern:
        return not key
    head = pattern[0]
    if head == "**":
        return any(_chunks_match(pattern[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _chunks_match(pattern[1:], key[1:])


@cache
def _key_table(field: str) -> tuple[tuple[list[str], str], ...]:
    rows = []
    for name in names():
        for pattern in get(name).raw.get(field, []):
            rows.append((pattern.split("/"), name))
    # literal chunks before wildcards, so `kinbot/sim/*/depth` wins over `kinbot/*/depth`
    rows.sort(key=lambda r: [c.startswith("*") for c in r[0]])
    return tuple(rows)


def for_key(key: str, query: bool = False) -> Schema | None:
    """Schema of samples (or, with `query`, of query payloads) on a concrete key; None if unknown."""
    parts = key.split("/")
    for pattern, name in _key_table("x-query-keys" if query else "x-keys"):
        if _chunks_match(pattern, parts):
            return get(name)
    return None
