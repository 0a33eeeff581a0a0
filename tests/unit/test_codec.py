import msgpack
import numpy as np
import pytest

from common import codec
from common.errors import CodecError


def test_arrays_round_trip_without_copy():
    a = np.arange(480 * 640, dtype=np.uint16).reshape(480, 640)
    msg = {"stamp_ns": 5, "depth_mm": a, "nested": {"r": np.linspace(0, 1, 7, dtype=np.float32)}}
    out = codec.decode(codec.encode(msg))
    assert out["stamp_ns"] == 5
    np.testing.assert_array_equal(out["depth_mm"], a)
    assert out["depth_mm"].dtype == np.uint16 and not out["depth_mm"].flags.owndata
    np.testing.assert_array_equal(out["nested"]["r"], msg["nested"]["r"])


@pytest.mark.parametrize(
    "dtype", ["bool", "int8", "uint8", "int16", "int32", "int64", "float32", "float64"]
)
def test_every_wire_dtype(dtype):
    a = (np.arange(12) % 3).astype(dtype).reshape(3, 4)
    np.testing.assert_array_equal(codec.decode(codec.encode({"a": a}))["a"], a)


def test_big_endian_is_sent_little_endian():
    a = np.arange(5, dtype=">i4")
    out = codec.decode(codec.encode({"a": a}))["a"]
    assert out.dtype == np.dtype("<i4") and list(out) == [0, 1, 2, 3, 4]


def test_numpy_scalars_and_tuples_encode():
    out = codec.decode(codec.encode({"x": np.float64(1.5), "n": np.int32(3), "t": (1, 2)}))
    assert out == {"x": 1.5, "n": 3, "t": [1, 2]}


@pytest.mark.parametrize(
    "payload, why",
    [
        (b"", "truncated"),
        (codec.encode({"a": np.zeros(100, np.uint16)})[:-7], "truncated"),
        (codec.encode({"a": 1}) + b"\x00", "trailing"),
        (msgpack.packb([1, 2, 3]), "must be a map"),
        (msgpack.packb({1: 2}), "invalid"),
        (msgpack.packb({"a": msgpack.ExtType(9, b"x")}), "unknown msgpack ext"),
        (msgpack.packb({"a": msgpack.ExtType(1, b"\x03<c8\x01\x01\x00\x00\x00abcdefgh")}), "dtype"),
        (
            msgpack.packb({"a": msgpack.ExtType(1, b"\x03<u2\x01\x05\x00\x00\x00ab")}),
            "needs 10 bytes",
        ),
    ],
)
def test_bad_payloads_get_a_clear_error(payload, why):
    with pytest.raises(CodecError, match=why):
        codec.decode(payload)


def test_oversized_array_is_refused_before_allocation():
    huge = b"\x03<u2\x02" + (100000).to_bytes(4, "little") + (100000).to_bytes(4, "little")
    with pytest.raises(CodecError, match="exceeds"):
        codec.decode(msgpack.packb({"a": msgpack.ExtType(1, huge)}))


def test_unsupported_objects_are_refused():
    with pytest.raises(CodecError, match="cannot encode"):
        codec.encode({"a": object()})
    with pytest.raises(CodecError):
        codec.encode({"a": np.zeros(2, np.complex64)})


def test_peek_stamp_without_decoding():
    data = codec.encode({"depth_mm": np.zeros((10, 10), np.uint16), "stamp_ns": 42})
    assert codec.peek_stamp_ns(data) == 42
    assert codec.peek_stamp_ns(codec.encode({"x": 1})) is None
    assert codec.peek_stamp_ns(b"\xc1garbage") is None
