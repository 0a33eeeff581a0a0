"""Depth frames stored compressed (common.depthpack as msgpack ext type 2): every reader gets
the frame back bit-exact, and no payload makes decoding allocate or loop beyond its header's
limits."""

from __future__ import annotations

import itertools
import math
import struct

import msgpack
import numpy as np
import pytest

from common import codec, depthpack
from common.errors import CodecError
from services.sim.kinect import Intrinsics, VirtualKinect
from services.sim.world import load_world


@pytest.fixture(scope="module")
def sim_frames() -> list[dict]:
    world = load_world("worlds/default_mission.yaml")
    kinect = VirtualKinect(world, Intrinsics.kinect(320), seed=3)
    x, y, th = world.start_pose or (0.0, 0.0, 0.0)
    return [
        kinect.render(x + 0.05 * i * math.cos(th), y, th + 0.2 * i, i / 30.0, seq=i)
        for i in range(6)
    ]


def test_simulated_frames_come_back_bit_exact_and_smaller(sim_frames):
    for frame in sim_frames:
        raw = codec.encode(frame)
        packed = codec.pack_depth(raw)
        assert len(packed) < 0.75 * len(raw), (len(packed), len(raw))
        assert codec.unpack_depth(packed) == raw  # what replay publishes: what was on the bus
        out = codec.decode(packed)
        assert out["depth_mm"].dtype == np.uint16 and out["depth_mm"].shape == (240, 320)
        assert np.array_equal(out["depth_mm"], frame["depth_mm"])
        assert not out["depth_mm"].flags.writeable  # as an uncompressed array decodes
        assert {k: v for k, v in out.items() if k != "depth_mm"} == {
            k: v for k, v in codec.decode(raw).items() if k != "depth_mm"
        }


@pytest.mark.parametrize(
    "depth",
    [
        np.zeros((4, 5), np.uint16),  # no return anywhere
        np.full((3, 3), 65535, np.uint16),
        np.array([[1234]], np.uint16),  # one pixel
        np.arange(1, 301, dtype=np.uint16).reshape(1, 300),  # one row
        np.arange(1, 301, dtype=np.uint16).reshape(300, 1),  # one column
        np.random.default_rng(1).integers(0, 65536, (64, 80), dtype=np.uint16),  # escapes
        (np.add.outer(np.arange(50) * 900, np.arange(40) * 3) % 65536).astype(np.uint16),
        # every value once, shuffled: the largest palette and residuals beyond 16 bits
        np.random.default_rng(3)
        .permutation(np.arange(1, 65537) % 65536)
        .astype(np.uint16)
        .reshape(256, 256),
    ],
    ids=["zeros", "max", "1x1", "row", "column", "random", "steep", "full palette"],
)
def test_any_uint16_image_round_trips(depth):
    body = depthpack.encode(depth)
    assert np.array_equal(depthpack.decode(body, depth.shape), depth)


def test_other_payloads_are_stored_as_they_came():
    floats = codec.encode({"depth_mm": np.zeros((4, 4), np.float32)})
    flat = codec.encode({"depth_mm": np.arange(16, dtype=np.uint16)})
    noise = codec.encode(
        {"depth_mm": np.random.default_rng(2).integers(0, 65536, (48, 64), dtype=np.uint16)}
    )
    for p in [b"", b"\xc1garbage", codec.encode({"seq": 1}), floats, flat, noise]:
        assert codec.pack_depth(p) == p  # noise: compressed it would not be smaller
        assert codec.unpack_depth(p) == p


def _ext(data: bytes) -> bytes:
    return codec.encode({"depth_mm": msgpack.ExtType(codec.EXT_PACKED, data)})


def _packed_data(depth: np.ndarray) -> bytes:
    return codec._pack_depth_array(depth)


def _head(shape: tuple[int, ...], dt: str = "<u2") -> bytes:
    return codec._array_header(dt, shape)


def test_hostile_compressed_arrays_are_refused(sim_frames):
    depth = np.ascontiguousarray(sim_frames[0]["depth_mm"])
    good = _packed_data(depth)
    body = good[len(_head(depth.shape)) + 1 :]
    cases = {
        "truncated header": b"\x03<u",
        "no codec id": _head((240, 320)),
        "unknown codec": _head((240, 320)) + b"\x09" + body,
        "another dtype": _head((240, 320), "<f4") + b"\x01" + body,
        "three dimensions": _head((1, 240, 320)) + b"\x01" + body,
        "too many rows": _head((8192, 2)) + b"\x01" + body,
        "oversize": _head((60000, 60000)) + b"\x01" + body,
        "lying shape": _head((120, 320)) + b"\x01" + body,
        "bigger shape": _head((240, 640)) + b"\x01" + body,
        "truncated body": good[:-100],
        "empty body": _head((240, 320)) + b"\x01",
        "torn body": good[: len(good) // 2] + bytes(len(good) // 2),
    }
    for why, data in cases.items():
        with pytest.raises(CodecError):
            codec.decode(_ext(data))
            pytest.fail(why)


def test_every_flipped_byte_is_refused_or_decodes_to_the_right_shape(sim_frames):
    """No corruption crashes or hangs the decoder: a flipped byte either fails with
    CodecError or gives an image of the declared shape (the palette is not checksummed)."""
    depth = np.ascontiguousarray(sim_frames[1]["depth_mm"][:48, :64])
    good = _packed_data(depth)
    rng = np.random.default_rng(5)
    for i in rng.choice(len(good), size=min(len(good), 300), replace=False):
        bad = bytearray(good)
        bad[i] ^= 0xFF
        try:
            out = codec.decode(_ext(bytes(bad)))
        except CodecError:
            continue
        assert out["depth_mm"].shape == (48, 64) and out["depth_mm"].dtype == np.uint16


def test_a_decompression_bomb_is_refused_without_allocating_it():
    import zstandard

    head = _head((2, 2)) + b"\x01"
    bomb = zstandard.ZstdCompressor().compress(bytes(16 << 20))  # 16 MB of zeros
    # a palette of 4 values whose zstd frame holds 16 MB
    body = struct.pack("<5I", 4, 0, len(bomb), 0, 0) + bomb
    with pytest.raises(CodecError):
        codec.decode(_ext(head + body))


def _parts(body: bytes) -> list[bytes]:
    """The four decompressed streams of an encoded body (zstd's own bytes may change with its
    version; what they hold may not)."""
    import zstandard

    head = depthpack._HEAD
    sizes = head.unpack_from(body)[2:]
    ends = np.cumsum([head.size, *sizes, len(body) - head.size - sum(sizes)])
    d = zstandard.ZstdDecompressor()
    return [d.decompressobj().decompress(body[a:b]) for a, b in itertools.pairwise(ends)]


def test_the_stored_format_does_not_change_recordings_made_earlier_decode_bit_exact():
    import cv2

    from common.paths import ROOT

    data = ROOT / "tests" / "data"
    frame = cv2.imread(str(data / "tum_pair" / "1_depth.png"), cv2.IMREAD_UNCHANGED)[::2, ::2]
    stored = (data / "depthpack" / "tum_1_qvga.bin").read_bytes()
    assert np.array_equal(depthpack.decode(stored, frame.shape), frame)
    now = depthpack.encode(np.ascontiguousarray(frame))
    assert stored[:8] == now[:8]  # palette and escape counts
    assert _parts(stored) == _parts(now)


def test_the_predicted_change_per_row_is_the_rounded_gradient_for_every_allowed_gradient():
    """The prediction extrapolates round(g / SPAN) ranks per row (ties up), for each gradient
    g the encoder allows; a steeper one is an edge and gets none."""
    lim = depthpack.MAX_GRADIENT * depthpack.SPAN
    g = np.arange(-lim - 5, lim + 6, dtype=np.int32)
    m2 = np.full(g.shape, 1000, dtype=np.int32)
    yes = np.ones(g.shape, dtype=bool)
    got = depthpack._predict(m2 + g, yes, m2, yes) - (m2 + g)
    want = [math.floor(x / depthpack.SPAN + 0.5) if abs(x) <= lim else 0 for x in g.tolist()]
    assert got.tolist() == want
    assert (depthpack._predict(m2 + g, yes, m2, ~yes) == m2 + g).all()  # no valid pixel SPAN up
