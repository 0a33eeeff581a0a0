"""The fuzz generator over every message schema, in-process: what it calls valid passes the
schema and survives the wire, what it calls invalid is refused as a bad message and nothing
else (a validator that raised anything but ValidationError / CodecError would crash the bus)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from common import codec, schemas
from common.errors import CodecError, ValidationError
from tests import fuzz

MESSAGES = [
    n
    for n in schemas.names()
    if schemas.get(n).raw.get("x-keys") or schemas.get(n).raw.get("x-query-keys")
]
N = 25


def same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, True)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("name", MESSAGES)
def test_valid_messages_pass_and_round_trip(name):
    msgs = fuzz.valid(name, N, seed=0)
    assert len(msgs) >= min(N, 5)
    for msg in msgs:
        wire = codec.decode(codec.encode(msg))
        assert same(wire, msg), (msg, wire)
        schemas.get(name).validate(copy.deepcopy(wire))


@pytest.mark.parametrize("name", MESSAGES)
def test_invalid_messages_are_refused_as_bad_messages(name):
    cases = fuzz.invalid(name, N, seed=0)
    assert len(cases) == N
    for why, msg in cases:
        with pytest.raises((ValidationError, CodecError)):
            schemas.get(name).validate(codec.decode(codec.encode(msg)))
        with pytest.raises((ValidationError, CodecError)):  # and before the wire too
            schemas.get(name).validate(copy.deepcopy(msg))
        assert why


@pytest.mark.parametrize("name", MESSAGES)
def test_random_and_truncated_payloads_are_refused(name):
    for data in fuzz.random_bytes(N, seed=0) + fuzz.truncated(name, N, seed=0):
        with pytest.raises((ValidationError, CodecError)):
            schemas.get(name).validate(codec.decode(data))


def test_the_same_seed_gives_the_same_messages():
    a, b = fuzz.corpus("DepthFrame", 10, seed=3), fuzz.corpus("DepthFrame", 10, seed=3)
    assert a == b
    assert fuzz.corpus("DepthFrame", 10, seed=4)["valid"] != a["valid"]
