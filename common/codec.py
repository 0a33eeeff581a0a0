"""msgpack wire format with numpy arrays as an ext type.

A message is a msgpack map with string keys. A numpy array is ext type 1 whose data is:

    u8 len(dtype) | dtype str (numpy `.str`, e.g. "<u2") | u8 ndim | ndim x u32 LE shape | raw bytes

Decoding returns a read-only array viewing the ext bytes (no copy beyond msgpack's own).
Only little-endian bool/int/uint/float dtypes are accepted; anything else, a length that does not
match the shape, truncated data or a payload over the limits raises `CodecError`.

A compressed array is ext type 2: the same header, then u8 codec id, then the compressed body.
Codec 1 is `common.depthpack` (lossless, uint16 2-D depth images only). `decode` returns the
array itself (read-only, bit-exact); the shape in the header bounds what decompression may
produce, so a lying or hostile body raises `CodecError` without allocating beyond it. The
recorder stores depth frames this way (`pack_depth`); replay restores them (`unpack_depth`).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from common.errors import CodecError

EXT_NDARRAY = 1
EXT_PACKED = 2
CODEC_DEPTH = 1  # common.depthpack
MAX_DEPTH_ROWS = 4096  # its decoder walks the rows: a bound on the work a header can ask for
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
    return _array_header(dt, a.shape) + np.ascontiguousarray(a).tobytes()


def _array_header(dt: str, shape: tuple[int, ...]) -> bytes:
    return (
        bytes([len(dt)])
        + dt.encode()
        + bytes([len(shape)])
        + struct.pack(f"<{len(shape)}I", *shape)
    )


def _header(data: bytes) -> tuple[np.dtype[Any], tuple[int, ...], int, int]:
    """dtype, shape, length of an array header (both ext types) and the array's size in
    bytes, checked against the limits."""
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
    return dtype, shape, off, want


def _unpack_array(data: bytes) -> np.ndarray:
    dtype, shape, off, want = _header(data)
    if len(data) - off != want:
        raise CodecError(
            f"array shape {shape} {dtype.str} needs {want} bytes, got {len(data) - off}"
        )
    return np.frombuffer(data, dtype=dtype, offset=off).reshape(shape)


def _pack_depth_array(a: np.ndarray) -> bytes:
    """Ext type 2 data of a uint16 2-D depth image."""
    from common import depthpack  # numpy + zstandard: only readers of recordings need it

    return _array_header("<u2", a.shape) + bytes([CODEC_DEPTH]) + depthpack.encode(a)


def _unpack_packed(data: bytes) -> np.ndarray:
    from common import depthpack

    dtype, shape, off, _ = _header(data)
    if off >= len(data):
        raise CodecError("compressed array without a codec id")
    codec_id = data[off]
    if codec_id != CODEC_DEPTH:
        raise CodecError(f"unknown array codec {codec_id}")
    if dtype != np.dtype("<u2") or len(shape) != 2 or shape[0] > MAX_DEPTH_ROWS:
        raise CodecError(
            f"depth codec takes uint16 images of at most {MAX_DEPTH_ROWS} rows, got "
            f"{dtype.str} {shape}"
        )
    a = depthpack.decode(memoryview(data)[off + 1 :], shape)
    a.flags.writeable = False  # as an uncompressed array decodes
    return a


def _top_field(payload: bytes | bytearray | memoryview, name: str) -> tuple[int, int, Any] | None:
    """Where the top-level field `name` of an encoded map lies and its value, the others
    skipped undecoded (arrays are not copied): (start, end, value); None when the payload has
    no such field or is not a map (garbage included)."""
    try:
        up = msgpack.Unpacker(raw=False, max_buffer_size=len(payload) + 1)
        up.feed(payload)
        for _ in range(up.read_map_header()):
            key = up.unpack()
            start = up.tell()
            if key != name:
                up.skip()
                continue
            value = up.unpack()
            return start, up.tell(), value
    except Exception:  # noqa: BLE001 - malformed: no such field
        return None
    return None


def _depth_field(payload: bytes) -> tuple[int, int, msgpack.ExtType] | None:
    """Where the top-level `depth_mm` of a payload lies, if it is an ext value: (start, end,
    value); None for any other payload (garbage included)."""
    at = _top_field(payload, "depth_mm")
    return at if at is not None and isinstance(at[2], msgpack.ExtType) else None


def _swap_depth(
    payload: bytes, code: int, convert: Callable[[bytes], bytes | None], only_smaller: bool
) -> bytes:
    """`payload` with its top-level `depth_mm` ext value of type `code` replaced by
    `convert(its data)` (an encoded ext value); unchanged when there is none, `convert`
    gives None or fails, or (`only_smaller`) the result would not be smaller."""
    at = _depth_field(payload)
    if at is None or at[2].code != code:
        return payload
    start, end, value = at
    try:
        new = convert(value.data)
    except CodecError:
        return payload  # garbage is recorded as it came; decoding it names the damage
    if new is None or (only_smaller and len(new) >= end - start):
        return payload
    return payload[:start] + new + payload[end:]


def _packed(data: bytes) -> bytes | None:
    a = _unpack_array(data)
    if a.dtype != np.dtype("<u2") or a.ndim != 2 or not a.size or len(a) > MAX_DEPTH_ROWS:
        return None
    return msgpack.packb(msgpack.ExtType(EXT_PACKED, _pack_depth_array(a)))  # type: ignore[no-any-return]


def _unpacked(data: bytes) -> bytes:
    a = _unpack_packed(data)
    return msgpack.packb(msgpack.ExtType(EXT_NDARRAY, _pack_array(a)))  # type: ignore[no-any-return]


def pack_depth(payload: bytes) -> bytes:
    """`payload` with its top-level `depth_mm` (a uint16 2-D array, ext type 1) stored
    compressed (ext type 2); every other byte is kept. Any other payload (no such field,
    another dtype, garbage) comes back unchanged, as does one the codec would not shrink."""
    return _swap_depth(payload, EXT_NDARRAY, _packed, only_smaller=True)


def unpack_depth(payload: bytes) -> bytes:
    """The payload `pack_depth` was given (byte for byte): a compressed `depth_mm` back as
    ext type 1, so subscribers of a replay get what was on the bus. Any other payload, or
    one whose compressed array does not decode, comes back unchanged."""
    return _swap_depth(payload, EXT_PACKED, _unpacked, only_smaller=False)


def _ext_hook(code: int, data: bytes) -> Any:
    if code == EXT_NDARRAY:
        return _unpack_array(data)
    if code == EXT_PACKED:
        return _unpack_packed(data)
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
    at = _top_field(data, "stamp_ns")
    return at[2] if at is not None and isinstance(at[2], int) else None
