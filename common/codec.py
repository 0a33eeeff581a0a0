"""msgpack wire format with numpy arrays as an ext type.

A message is a msgpack map with string keys. A numpy array is ext type 1 whose data is:

    u8 len(dtype) | dtype str (numpy `.str`, e.g. "<u2") | u8 ndim | ndim x u32 LE shape | raw bytes

Decoding returns a read-only array viewing the ext bytes (no copy beyond msgpack's own).
Only little-endian bool/int/uint/float dtypes are accepted; anything else, a length that does not
match the shape, truncated data or a payload over the limits raises `CodecError`.
"""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import numpy as np

from common.errors import CodecError

EXT_NDARRAY = 1
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
MAX_ARRAY_BYTES = 32 * 1024 * 1024
MAX_NDIM = 4
_DTYPES = {
    "|b1",
    "|i1",
    "|u1",
    "<i2",
    "<u2",
    "<i4",
    "<u4",
    "<i8",
    "<u8",
    "<f2",
    "<f4",
    "<f8",
}


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(EXT_NDARRAY, _pack_array(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _pack_array(a: np.ndarray) -> bytes:
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    dt = a.dtype.str
    if dt not in _DTYPES:
        raise TypeError(f"array dtype {dt} is not supported on the wire")
    if a.ndim > MAX_NDIM:
        raise TypeError(f"array has {a.ndim} dimensions, at most {MAX_NDIM} allowed")
    head = bytes([len(dt)]) + dt.encode() + bytes([a.ndim]) + struct.pack(f"<{a.ndim}I", *a.shape)
    return head + np.ascontiguousarray(a).tobytes()


def _unpack_array(data: bytes) -> np.ndarray:
    try:
        n = data[0]
        dt = data[1 : 1 + n].decode()
        ndim = data[1 + n]
        off = 2 + n
        shape = struct.unpack_from(f"<{ndim}I", data, off)
    except (IndexError, struct.error, UnicodeDecodeError):
        raise CodecError("truncated array header") from None
    if dt not in _DTYPES:
        raise CodecError(f"unsupported array dtype {dt!r}")
    if ndim > MAX_NDIM:
        raise CodecError(f"array has {ndim} dimensions, at most {MAX_NDIM} allowed")
    off += 4 * ndim
    dtype = np.dtype(dt)
    want = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if want > MAX_ARRAY_BYTES:
        raise CodecError(f"array of {want} bytes exceeds the {MAX_ARRAY_BYTES}-byte limit")
    if len(data) - off != want:
        raise CodecError(f"array shape {shape} {dt} needs {want} bytes, got {len(data) - off}")
    return np.frombuffer(data, dtype=dtype, offset=off).reshape(shape)


def _ext_hook(code: int, data: bytes) -> Any:
    if code == EXT_NDARRAY:
        return _unpack_array(data)
    raise CodecError(f"unknown msgpack ext type {code}")


def encode(msg: dict[str, Any]) -> bytes:
    """Pack a message (a dict with str keys; numpy arrays allowed anywhere)."""
    try:
        return msgpack.packb(msg, default=_default, use_bin_type=True)  # type: ignore[no-any-return]
    except (TypeError, ValueError, OverflowError) as e:
        raise CodecError(f"cannot encode message: {e}") from None


def decode(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Unpack one message; raises CodecError on anything that is not exactly one valid map."""
    if len(data) > MAX_PAYLOAD_BYTES:
        raise CodecError(f"payload of {len(data)} bytes exceeds the {MAX_PAYLOAD_BYTES}-byte limit")
    try:
        msg = msgpack.unpackb(
            data,
            ext_hook=_ext_hook,
            raw=False,
            strict_map_key=True,
            max_bin_len=MAX_ARRAY_BYTES,
            max_ext_len=MAX_ARRAY_BYTES + 64,
        )
    except CodecError:
        raise
    except msgpack.ExtraData:
        raise CodecError("trailing bytes after the message") from None
    except (ValueError, msgpack.UnpackException, TypeError) as e:
        # msgpack reports truncation as "Unpack failed: incomplete input"
        reason = "truncated msgpack" if "incomplete" in str(e) else f"invalid msgpack ({e})"
        raise CodecError(reason) from None
    if not isinstance(msg, dict):
        raise CodecError(f"a message must be a map, got {type(msg).__name__}")
    return msg


def peek_stamp_ns(data: bytes | bytearray | memoryview) -> int | None:
    """`stamp_ns` of an encoded message without decoding its arrays; None if absent/invalid."""
    try:
        up = msgpack.Unpacker(raw=False, max_buffer_size=len(data) + 1)
        up.feed(data)
        for _ in range(up.read_map_header()):
            key = up.unpack()
            if key == "stamp_ns":
                v = up.unpack()
                return v if isinstance(v, int) else None
            up.skip()
    except Exception:  # noqa: BLE001 - a malformed payload simply has no stamp
        return None
    return None
