"""Fuzz messages drawn from the JSON Schemas in schemas/ (read at run time, so a tightened bound
is followed without editing this file).

    corpus("Goal", n=100, seed=0) -> {"valid": [bytes], "invalid": [...], "random": [...],
                                      "truncated": [...]}

- valid: what hypothesis-jsonschema draws from the schema (edges included), with every
  `x-ndarray` field a small numpy array of an allowed dtype and shape: empty, all NaN / inf /
  extreme values, one axis at `max_dim` where that stays small.
- invalid: a valid message with one thing broken (a required field dropped, a wrong type, a
  number past its bound, an extra field, 2**64-1 or -2**63, a 10 kB string, nested junk, an array
  of the wrong dtype or shape); each breaks the schema by construction.
- random: random bytes; truncated: a valid message's msgpack cut short.

The same seed gives the same messages (hypothesis with a fixed seed and no database; one
`random.Random` and one numpy generator seeded from it).
"""

from __future__ import annotations

import copy
import random
from typing import Any

import msgpack
import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st
from hypothesis_jsonschema import from_schema

from common import codec, schemas
from common.errors import CodecError

KINDS = ("valid", "invalid", "random", "truncated")
ARRAY_BUDGET_BYTES = 8 * 1024 * 1024  # largest array drawn (a 2048 x 2048 depth frame)
WIRE_DTYPES = ["|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f2", "<f4", "<f8"]
INT_MIN, UINT_MAX = -(2**63), 2**64 - 1  # what msgpack can carry
JUNK: list[Any] = [None, True, "x", [], {}, [[[[{"a": [1, {"b": None}]}]]]], {"k": {"k": {"k": 1}}}]


def _array_fields(raw: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {k: p["x-ndarray"] for k, p in raw.get("properties", {}).items() if "x-ndarray" in p}


def _without_arrays(raw: dict[str, Any]) -> dict[str, Any]:
    """The schema for hypothesis-jsonschema: array fields and our `x-` keywords removed."""
    arrays = _array_fields(raw)
    out = {k: v for k, v in raw.items() if not k.startswith("x-") and k not in ("examples", "$id")}
    out["properties"] = {k: v for k, v in raw.get("properties", {}).items() if k not in arrays}
    out["required"] = [k for k in raw.get("required", []) if k not in arrays]
    return out


def _draw(strategy: st.SearchStrategy[Any], n: int, seed: int) -> list[Any]:
    """Up to `n` examples of `strategy`, the same ones for the same seed."""
    out: list[Any] = []

    @settings(
        max_examples=n,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @hypothesis_seed(seed)
    @given(strategy)
    def collect(x: Any) -> None:
        out.append(x)

    collect()
    return out[:n]


def array(
    spec: dict[str, Any], rng: np.random.Generator, pick: random.Random, full: bool = False
) -> np.ndarray:
    """An array of one allowed dtype and shape: empty, small, one axis at max_dim, or (`full`)
    every axis at max_dim if that fits ARRAY_BUDGET_BYTES."""
    dtype = np.dtype(pick.choice(spec["dtype"]))
    ndim, max_dim = spec["ndim"], spec["max_dim"]
    shapes = [[0] * ndim, [pick.randint(1, 8) for _ in range(ndim)], [1] * ndim]
    for axis in range(ndim):  # one axis at its limit, the others 1 (or 0: no data at all)
        shapes.append([max_dim if i == axis else pick.choice([0, 1]) for i in range(ndim)])
    shape = pick.choice(shapes)
    if full and max_dim**ndim * dtype.itemsize <= ARRAY_BUDGET_BYTES:
        shape = [max_dim] * ndim
    size = int(np.prod(shape))
    if size * dtype.itemsize > ARRAY_BUDGET_BYTES:
        shape = [0] * ndim
    fill = pick.choice(["random", "zero", "max", "min", "nan", "inf"])
    if dtype.kind == "f":
        info_f = np.finfo(dtype)
        values = {
            "random": rng.normal(0, 10, shape),
            "zero": 0,
            "max": info_f.max,
            "min": info_f.min,
            "nan": np.nan,
            "inf": pick.choice([np.inf, -np.inf]),
        }
        v = values[fill]
    elif dtype.kind == "b":
        v = rng.integers(0, 2, shape).astype(bool) if fill == "random" else fill in ("max", "inf")
    else:
        info_i = np.iinfo(dtype)
        big = {
            "random": rng.integers(info_i.min, info_i.max, shape, dtype=dtype, endpoint=True),
            "max": info_i.max,
            "inf": info_i.max,
            "min": info_i.min,
        }
        v = big.get(fill, 0)
    return np.broadcast_to(np.asarray(v, dtype=dtype), shape).copy()


def _encodable(msg: dict[str, Any]) -> bool:
    try:
        codec.encode(msg)
    except CodecError:
        return False
    return True


def valid(name: str, n: int, seed: int = 0) -> list[dict[str, Any]]:
    """Up to `n` messages that pass the schema (edges included): the schema's examples, then
    drawn messages alternating with an example that has one field taken from a drawn one (a
    coherent message with one value at an edge reaches deeper into a service). One array at
    most has every axis at max_dim."""
    sch = schemas.get(name)
    arrays = _array_fields(sch.raw)
    required = set(sch.raw.get("required", []))
    pick, rng = random.Random(seed), np.random.default_rng(seed)
    examples = sch.examples()
    out = [copy.deepcopy(e) for e in examples]
    for i, msg in enumerate(_draw(from_schema(_without_arrays(sch.raw)), n, seed)):
        for field, spec in arrays.items():
            if field in required or pick.random() < 0.5:
                msg[field] = array(spec, rng, pick, full=i == n // 2)
        if i % 2 and examples and msg:
            field = pick.choice(sorted(msg))
            msg = {**copy.deepcopy(pick.choice(examples)), field: msg[field]}
        if _encodable(msg):  # integers past 64 bits cannot travel at all
            out.append(msg)
    return out[:n]


def _types(prop: dict[str, Any]) -> set[str]:
    """JSON types a property accepts ("any" when it says nothing we can break by type)."""
    if "x-ndarray" in prop:
        return {"ndarray"}
    if "enum" in prop or "const" in prop:
        return {"enum"}
    t = prop.get("type")
    if t is not None:
        return set(t if isinstance(t, list) else [t])
    subs = prop.get("oneOf") or prop.get("anyOf")
    if subs:
        return set().union(*(_types(s) for s in subs))
    return {"any"}


def _of_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, np.ndarray):
        return "ndarray"
    return "object"


def _accepts_type(types: set[str], v: Any) -> bool:
    t = _of_type(v)
    # an array reaches the schema as {dtype, shape}: an object
    return (
        t in types
        or (t == "integer" and "number" in types)
        or (t, "object") in {("ndarray", x) for x in types}
    )


def _breaks(prop: dict[str, Any], pick: random.Random) -> list[tuple[str, Any]]:
    """(why, value) pairs that this property refuses."""
    types = _types(prop)
    if "any" in types:
        return []
    out: list[tuple[str, Any]] = []
    wrong: list[Any] = [*JUNK, 1.5, 7, UINT_MAX, INT_MIN, "y" * 10_000, np.zeros(3, "<f8")]
    if "enum" in types:
        allowed = prop.get("enum", [prop.get("const")])
        out += [
            ("not in enum", v)
            for v in wrong
            if all(not isinstance(v, type(a)) or v != a for a in allowed)
        ]
        out.append(("not in enum", "z" * 10_000))
    else:
        out += [(f"wrong type {_of_type(v)}", v) for v in wrong if not _accepts_type(types, v)]
    if types & {"number", "integer"}:
        hi = prop.get("maximum", prop.get("exclusiveMaximum"))
        lo = prop.get("minimum", prop.get("exclusiveMinimum"))
        if hi is not None:
            out += [("above maximum", hi + 1), ("above maximum", UINT_MAX if hi < UINT_MAX else hi)]
            out.append(("above maximum", float(hi) + abs(float(hi)) * 10 + 1.0))
        if lo is not None:
            out += [("below minimum", lo - 1), ("below minimum", INT_MIN if lo > INT_MIN else lo)]
        if "number" in types:
            out += [("non-finite", float("nan")), ("non-finite", pick.choice([1, -1]) * np.inf)]
    if "string" in types and "maxLength" in prop:
        out.append(("too long", "s" * max(10_000, prop["maxLength"] + 1)))
    if "array" in types and "maxItems" in prop:
        out.append(("too many items", [0.0] * (prop["maxItems"] + 1)))
    if "array" in types and "minItems" in prop and prop["minItems"] > 0:
        out.append(("too few items", []))
    if "ndarray" in types:
        spec = prop["x-ndarray"]
        bad_dt = [d for d in WIRE_DTYPES if d not in spec["dtype"]]
        nd = spec["ndim"]
        out += [
            ("wrong dtype", np.zeros([1] * nd, pick.choice(bad_dt))),
            ("wrong ndim", np.zeros([1] * (nd + 1), spec["dtype"][0])),
            (
                "dim past max_dim",
                np.zeros([spec["max_dim"] + 1] + [0] * (nd - 1), spec["dtype"][0]),
            ),
        ]
        if nd > 1:
            out.append(("wrong ndim", np.zeros(2, spec["dtype"][0])))
    return out


def _mutations(
    raw: dict[str, Any], msg: dict[str, Any], pick: random.Random, where: str = ""
) -> list[tuple[str, Any]]:
    """Every single-edit way to break `msg` against the object schema `raw`, as callables."""
    props = raw.get("properties", {})
    out: list[tuple[str, Any]] = []
    for f in raw.get("required", []):
        if f in msg:
            out.append((f"{where}{f}: required field dropped", lambda m, f=f: m.pop(f)))
    if raw.get("additionalProperties") is False:
        for extra in ("zz_extra", "Stamp_ns", "x" * 300):
            out.append((f"{where}extra field", lambda m, e=extra: m.__setitem__(e, 1)))
    for f, prop in props.items():
        for why, v in _breaks(prop, pick):
            out.append((f"{where}{f}: {why}", lambda m, f=f, v=v: m.__setitem__(f, v)))
        if prop.get("type") == "object" and isinstance(msg.get(f), dict):  # one level down
            for why, edit in _mutations(prop, msg[f], pick, f"{where}{f}."):
                out.append((why, lambda m, f=f, e=edit: e(m[f])))
    return out


def invalid(name: str, n: int, seed: int = 0) -> list[tuple[str, dict[str, Any]]]:
    """`n` (why, message) pairs, each a valid message with one edit that breaks the schema."""
    sch = schemas.get(name)
    pick = random.Random(seed + 1)
    bases = valid(name, max(4, n // 8), seed)
    out: list[tuple[str, dict[str, Any]]] = []
    edits = [(b, e) for b in bases[:1] for e in _mutations(sch.raw, b, pick)]
    pick.shuffle(edits)
    while len(out) < n:
        base = pick.choice(bases)
        muts = _mutations(sch.raw, base, pick)
        if not muts:
            break
        # every kind of edit once on the first base, then random ones on random bases
        b, (why, edit) = edits.pop() if edits else (base, pick.choice(muts))
        msg = copy.deepcopy(b)
        edit(msg)
        out.append((why, msg))
    return out


def random_bytes(n: int, seed: int = 0) -> list[bytes]:
    """Random payloads 0 B to 4 kB, some starting like a msgpack map."""
    pick = random.Random(seed + 2)
    out = []
    for _ in range(n):
        data = pick.randbytes(pick.choice([0, 1, 2, 7, 64, 300, 4096]))
        out.append(pick.choice([b"", b"\x81", b"\xde\xff\xff", b"\xdf\xff\xff\xff\xff"]) + data)
    return out


def truncated(name: str, n: int, seed: int = 0) -> list[bytes]:
    """Valid messages' msgpack cut at a random byte (never empty: empty means no payload)."""
    pick = random.Random(seed + 3)
    wires = [w for w in map(codec.encode, valid(name, max(4, n // 4), seed)) if len(w) > 1]
    out = []
    for _ in range(n if wires else 0):
        data = pick.choice(wires)
        out.append(data[: pick.randint(1, len(data) - 1)])
    return out


def packed(name: str, n: int, seed: int = 0) -> list[bytes]:
    """Valid messages whose uint16 image `depth_mm` is stored compressed (msgpack ext type 2,
    as the recorder stores depth and replay publishes it), one byte of it flipped."""
    pick = random.Random(seed + 4)
    out = []
    for m in valid(name, max(4, n // 4), seed):
        a = m.get("depth_mm")
        if not isinstance(a, np.ndarray) or a.dtype != np.uint16 or a.ndim != 2 or not a.size:
            continue
        data = bytearray(codec._pack_depth_array(a))  # forced, whatever its size
        data[pick.randrange(len(data))] ^= 1 << pick.randrange(8)
        out.append(codec.encode({**m, "depth_mm": msgpack.ExtType(codec.EXT_PACKED, bytes(data))}))
    return out


def corpus(name: str, n: int, seed: int = 0) -> dict[str, list[bytes]]:
    """Encoded payloads of every kind, about `n` of each (fewer valid ones if the schema has few)."""
    return {
        "valid": [codec.encode(m) for m in valid(name, n, seed)],
        "invalid": [codec.encode(m) for _why, m in invalid(name, n, seed)],
        "random": random_bytes(n, seed),
        "truncated": truncated(name, n, seed) + packed(name, n, seed),
    }
