"""Lossless compression of 16-bit depth images (uint16 [H, W], 0 = no return).

A Kinect-like depth image is a sparse set of values (one per disparity step) with noise of
about half a step on every pixel and holes where nothing came back; general-purpose
compressors see 16-bit noise and keep ~3.7 bits per pixel. Here:

- the holes go as a bit mask (zstd);
- the other pixels' values are mapped to their rank in the image's sorted palette of values,
  so a step of the sensor is a step of 1 whatever the depth;
- each row's ranks are predicted from rows already decoded: the 9-pixel mean of the valid
  pixels of the row above, plus the change per row from the same mean SPAN rows higher
  (planes, floors and walls are linear in disparity); the residuals are zstd-coded as bytes
  (larger ones escaped to 32 bits).

Everything is integer arithmetic, so encoder and decoder predict the same values on every
machine; decoding walks the rows (each needs the rows above it): ~9 ms a QVGA frame against
~2 ms to encode.

    body = encode(depth_mm)          # bytes
    depth_mm == decode(body, shape)  # bit-exact; CodecError on anything malformed

Layout of `body`: u32 LE values in the palette | u32 LE escaped residuals | u32 LE sizes of the
next three parts | zstd(palette u16 LE) | zstd(packed mask) | zstd(residual bytes) |
zstd(escapes u32 LE). Every decompressed size follows from the shape and the header, and is
checked before anything is used.
"""

from __future__ import annotations

import struct

import numpy as np
import zstandard

from common.errors import CodecError

WINDOW = 9  # pixels averaged along a row for the prediction (_window_sums is built for 9)
SPAN = 3  # rows between the two rows the column's gradient is taken from
MAX_GRADIENT = 20  # ranks per row; steeper is an edge: no extrapolation
ESCAPE = 255  # residual byte meaning "the zigzag residual is in the escape stream"
LEVEL = 1  # zstd level of the parts: higher levels gain nothing on these residuals
_HEAD = struct.Struct("<5I")


def _window_sums(x: np.ndarray, dtype: type = np.int32) -> np.ndarray:
    """Sum over a WINDOW centred on each element of the last axis (zeros beyond the ends), as
    sums of 3 of sums of 3 (int32: a row of ranks sums to at most 65535 x its width; a mask's
    counts fit int16, which is ~10x faster to add)."""
    h = WINDOW // 2
    pad = np.zeros((*x.shape[:-1], x.shape[-1] + 2 * h), dtype=dtype)
    pad[..., h:-h] = x
    s3 = pad[..., :-2] + pad[..., 1:-1]
    s3 += pad[..., 2:]
    out = s3[..., :-6] + s3[..., 3:-3]
    out += s3[..., 6:]
    return out


def _row_means(ranks: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rounded mean rank of the valid pixels in a WINDOW around each pixel (along the last
    axis), and whether the window holds any valid pixel. Integers: exact. `ranks` is 0
    wherever `valid` is not."""
    s = _window_sums(ranks)
    n = _window_sums(valid, np.int16)
    return (s + n // 2) // np.maximum(n, 1), n > 0  # 0 where n is (s is 0 there too)


def _predict(m1: np.ndarray, h1: np.ndarray, m2: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """The prediction of a row from the means of the row above (m1) and SPAN rows above it."""
    g = m1 - m2
    ok = h1 & h2 & (np.abs(g) <= MAX_GRADIENT * SPAN)
    # the change per row, round(g / SPAN) = floor((2g + 3) / 6), without integer division
    # (~10 ns a pixel): shifted to a non-negative numerator, then x // 6 = (x * 10923) >> 16,
    # exact for every |g| <= 60 (tests/unit/test_depthpack.py); where the row above has no
    # valid pixel near, m1 is 0 and so is the prediction
    step = (((2 * g + SPAN + 126) * 10923) >> 16) - 21
    return m1 + np.where(ok, step, np.int32(0))


def _predictions(ranks: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Every row's prediction (the encoder knows all rows; the decoder goes row by row)."""
    rows, cols = ranks.shape
    m = np.zeros((rows + SPAN + 1, cols), dtype=np.int32)  # SPAN + 1 empty rows above row 0
    has = np.zeros((rows + SPAN + 1, cols), dtype=bool)
    m[SPAN + 1 :], has[SPAN + 1 :] = _row_means(ranks, valid)
    return _predict(m[SPAN:-1], has[SPAN:-1], m[:rows], has[:rows])


def encode(depth: np.ndarray, level: int = LEVEL) -> bytes:
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise ValueError(f"depth must be uint16 [H, W], got {depth.dtype} {depth.shape}")
    valid = depth != 0
    present = np.zeros(1 << 16, dtype=bool)
    present[depth] = True
    present[0] = False
    palette = np.flatnonzero(present)
    rank_of = np.zeros(1 << 16, dtype=np.int32)  # a table: no sort of the pixels
    rank_of[palette] = np.arange(len(palette), dtype=np.int32)
    ranks = rank_of[depth]  # 0 at the holes (rank_of[0] is never set)
    res = (ranks - _predictions(ranks, valid))[valid]
    zz = (res << 1) ^ (res >> 31)  # zigzag: small magnitudes are small numbers
    big = zz >= ESCAPE
    small = np.minimum(zz, ESCAPE).astype(np.uint8)  # zz >= 0
    escapes = zz[big].astype("<u4")  # |residual| can exceed 65535 (pred up to 65535 + 20)
    c = zstandard.ZstdCompressor(level=level)
    parts = [
        c.compress(palette.astype("<u2").tobytes()),
        c.compress(np.packbits(valid).tobytes()),
        c.compress(small.tobytes()),
        c.compress(escapes.tobytes()),
    ]
    head = _HEAD.pack(len(palette), len(escapes), *(len(p) for p in parts[:3]))
    return head + b"".join(parts)


def _unzstd(data: bytes, size: int, what: str) -> bytes:
    try:
        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    except zstandard.ZstdError as e:
        raise CodecError(f"depth {what}: {e}") from None
    if len(out) != size:
        raise CodecError(f"depth {what}: {len(out)} bytes, the shape needs {size}")
    return out


def decode(body: bytes | memoryview, shape: tuple[int, ...]) -> np.ndarray:
    """The uint16 image of `shape` that `encode` compressed; CodecError when the body does not
    decompress to exactly what the shape needs (nothing larger is ever allocated)."""
    if len(shape) != 2:
        raise CodecError(f"depth image must have 2 dimensions, got {len(shape)}")
    rows, cols = shape
    body = memoryview(body)
    try:
        n_values, n_esc, *sizes = _HEAD.unpack_from(body)
    except struct.error:
        raise CodecError("truncated depth header") from None
    ends = np.cumsum([_HEAD.size, *sizes])
    if ends[-1] > len(body):
        raise CodecError("depth body is shorter than its header says")
    if n_values > 65536 or n_esc > rows * cols:
        raise CodecError(f"depth header claims {n_values} values and {n_esc} escapes")
    mask_bytes = _unzstd(bytes(body[ends[1] : ends[2]]), (rows * cols + 7) // 8, "mask")
    bits = np.unpackbits(np.frombuffer(mask_bytes, np.uint8), count=rows * cols)
    valid = bits.astype(bool).reshape(rows, cols)
    count = int(valid.sum())
    small = np.frombuffer(_unzstd(bytes(body[ends[2] : ends[3]]), count, "residuals"), np.uint8)
    big = small == ESCAPE
    if int(big.sum()) != n_esc:
        raise CodecError(f"depth: {int(big.sum())} escaped residuals, header says {n_esc}")
    esc = np.frombuffer(_unzstd(bytes(body[ends[3] :]), 4 * n_esc, "escapes"), "<u4")
    zz = small.astype(np.int32)
    zz[big] = esc
    res = (zz >> 1) ^ -(zz & 1)
    palette = np.frombuffer(_unzstd(bytes(body[ends[0] : ends[1]]), 2 * n_values, "palette"), "<u2")
    ranks = _decode_ranks(valid, res)
    if count and (ranks[valid].min() < 0 or ranks[valid].max() >= len(palette)):
        raise CodecError("depth: a rank outside the palette")
    out = np.zeros(shape, dtype=np.uint16)
    out[valid] = palette[ranks[valid]]
    return out


def _decode_ranks(valid: np.ndarray, res: np.ndarray) -> np.ndarray:
    """The ranks row by row (each row's prediction needs the rows above it decoded); what
    depends on the mask alone (the windows' counts) is computed for all rows first."""
    rows, cols = valid.shape
    ranks = np.zeros((rows, cols), dtype=np.int32)
    n = _window_sums(valid, np.int16)
    half, den = n // 2, np.maximum(n, 1)  # as in _row_means
    m = np.zeros((rows + SPAN + 1, cols), dtype=np.int32)  # as in _predictions
    has = np.zeros((rows + SPAN + 1, cols), dtype=bool)
    has[SPAN + 1 :] = n > 0
    starts = np.concatenate([[0], np.cumsum(valid.sum(axis=1))])
    for y in range(rows):
        v = valid[y]
        pred = _predict(m[y + SPAN], has[y + SPAN], m[y], has[y])
        ranks[y, v] = pred[v] + res[starts[y] : starts[y + 1]]
        m[y + SPAN + 1] = (_window_sums(ranks[y]) + half[y]) // den[y]
    return ranks
