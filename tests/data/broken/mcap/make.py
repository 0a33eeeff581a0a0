"""Write the broken MCAP corpus beside this script: `python tests/data/broken/mcap/make.py`.

Every file is built from one small recording (goals and odometry of robot r1, three chunks of
four messages, uncompressed so a flipped byte is a CRC error and not a decoder error) and is
byte-for-byte the same on every run. What each reader must do with each file is in
`tests/integration/test_broken_mcap_corpus.py`."""

from __future__ import annotations

import io
import struct
import sys
from pathlib import Path

import msgpack
from mcap.writer import CompressionType, Writer

HERE = Path(__file__).resolve().parent
T0 = 1_700_000_000_000_000_000
PER_CHUNK = 4


def _recording(
    garbage_odom: bool = False, compression: CompressionType = CompressionType.NONE
) -> tuple[bytes, list[int]]:
    """The base file and the offset where each chunk starts."""
    f = io.BytesIO()
    w = Writer(f, chunk_size=1 << 30, compression=compression)
    w.start(profile="", library="kinbot corpus")
    goal = w.register_channel("kinbot/r1/goal", "msgpack", 0)
    odom = w.register_channel("kinbot/r1/odom", "msgpack", 0)
    w.flush()
    starts = []
    for i in range(3 * PER_CHUNK):
        if i % PER_CHUNK == 0:
            starts.append(f.tell())
        t = T0 + i * 50_000_000
        if i % 2:
            data = msgpack.packb({"stamp_ns": t, "x": float(i), "y": 1.0})
            w.add_message(goal, log_time=t, data=data, publish_time=t, sequence=i)
        else:
            data = (
                bytes((i * 37 + k * 11) % 256 for k in range(40))
                if garbage_odom
                else (
                    msgpack.packb(
                        {
                            "stamp_ns": t,
                            "seq": i,
                            "x": 0.1 * i,
                            "y": 0.0,
                            "theta": 0.0,
                            "left_m": 0.0,
                            "right_m": 0.0,
                            "moving": False,
                        }
                    )
                )
            )
            w.add_message(odom, log_time=t, data=data, publish_time=t, sequence=i)
        if i % PER_CHUNK == PER_CHUNK - 1:
            w.flush()
    w.finish()
    return f.getvalue(), starts


def corpus() -> dict[str, bytes]:
    base, starts = _recording()
    second = starts[1]
    flipped = bytearray(base)
    flipped[second + 9 + 40 + 30] ^= 0xFF  # inside the records of the second chunk
    huge = bytearray(base[: starts[2]])  # unfinished: two chunks, the second claims ~1 TB
    huge[second + 1 : second + 9] = struct.pack("<Q", 1 << 40)
    zbase, zstarts = _recording(compression=CompressionType.ZSTD)
    inflated = bytearray(zbase[: zstarts[2]])  # unfinished: its second chunk claims 1 TB
    inflated[zstarts[1] + 9 + 16 : zstarts[1] + 9 + 24] = struct.pack("<Q", 1 << 40)
    garbage, _ = _recording(garbage_odom=True)
    return {
        "empty.mcap": b"",
        "not-mcap.mcap": b"# a text file renamed to .mcap\n",
        "truncated-header.mcap": base[:12],
        "truncated-in-chunk.mcap": base[: second + (starts[2] - second) // 2],
        "bad-crc.mcap": bytes(flipped),
        "huge-chunk.mcap": bytes(huge),
        "huge-uncompressed-chunk.mcap": bytes(inflated),
        "garbage-payloads.mcap": garbage,
    }


def main() -> int:
    for name, data in corpus().items():
        (HERE / name).write_bytes(data)
        print(f"{name}: {len(data)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
