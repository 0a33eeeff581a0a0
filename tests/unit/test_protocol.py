"""Wire protocol: golden vectors (shared with the C tests), round trips, and the
safety property that no single corrupted, dropped or inserted byte starts a motion."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.paths import ROOT
from services.motor_gateway.protocol import (
    AnyFrame,
    Frame,
    FrameType,
    Mode,
    Nak,
    Parser,
    State,
    Status,
    commit_for,
    crc8,
    describe,
    encode,
    load_vectors,
)
from services.sim.firmware_lib import Firmware

VECTORS = ROOT / "firmware" / "vectors" / "protocol.txt"


def test_golden_vectors_python() -> None:
    vectors = load_vectors(VECTORS)
    assert len(vectors) > 40
    kinds = {v.kind for v in vectors}
    assert kinds == {"crc", "enc", "dec"}
    for v in vectors:
        if v.kind == "crc":
            assert f"{crc8(v.data):02x}" == v.expect[0], f"line {v.line}"
            continue
        parser = Parser(v.mode)
        frames = parser.feed(v.data)
        got = tuple(describe(f, v.mode) for f in frames)
        assert got == v.expect, f"{VECTORS.name}:{v.line}"
        assert parser.rejects == v.rejects, f"{VECTORS.name}:{v.line}"
        if v.kind == "enc":
            assert len(frames) == 1
            assert encode(frames[0], v.mode) == v.data, f"{VECTORS.name}:{v.line}"


@pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and a C compiler"
)
def test_golden_vectors_and_host_tests_c() -> None:
    proc = subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), "test"], capture_output=True, text=True, check=False
    )
    out = proc.stdout + proc.stderr
    m = re.search(r"^(\d+) passed, (\d+) failed$", proc.stdout, re.MULTILINE)
    assert m is not None, out[-3000:]
    assert int(m.group(2)) == 0 and proc.returncode == 0, out[-3000:]
    assert int(m.group(1)) >= 20


def test_malformed_vector_line_names_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "v.txt"
    bad.write_text("# ok\nenc safe | 20 46 zz | F seq=1 arg=1 | rejects=0\n")
    with pytest.raises(ValueError, match=r"v\.txt:2"):
        load_vectors(bad)


def test_encode_rejects_out_of_range_fields() -> None:
    with pytest.raises(ValueError, match="arg=70000"):
        encode(Frame(FrameType.FORWARD, 1, 70000))
    with pytest.raises(ValueError, match="seq=256"):
        encode(Frame(FrameType.FORWARD, 256, 1))
    with pytest.raises(ValueError, match="not defined in THESIS"):
        encode(Frame(FrameType.COMMIT, 0, 0), Mode.THESIS)


frames = st.builds(
    Frame,
    st.sampled_from([t for t in FrameType if t != FrameType.STATUS]),
    st.integers(0, 255),
    st.integers(0, 0xFFFF),
)
statuses = st.builds(
    Status,
    *(st.integers(0, 255) for _ in range(4)),
    *(st.integers(0, 0xFFFF) for _ in range(3)),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(frames, statuses), min_size=1, max_size=8), st.binary(max_size=20))
def test_stream_roundtrip_after_noise(seq: list[AnyFrame], noise: bytes) -> None:
    """Frames after arbitrary noise and a gap always come out intact and in order."""
    p = Parser()
    p.feed(noise)
    p.reset()  # the inter-byte gap
    data = b"".join(encode(f) for f in seq)
    assert p.feed(data) == seq


def _fw_after(data: bytes) -> tuple[Firmware, bytes]:
    fw = Firmware(watchdog_ms=0)
    fw.rx(data, 0)
    return fw, fw.tx()


def _variants(frame: bytes) -> list[bytes]:
    out = []
    for i in range(len(frame)):
        for v in range(256):
            if v != frame[i]:
                out.append(frame[:i] + bytes((v,)) + frame[i + 1 :])
        out.append(frame[:i] + frame[i + 1 :])
    for i in range(len(frame) + 1):
        for v in (0x00, 0x20, 0x41, 0xFF, frame[min(i, len(frame) - 1)]):
            out.append(frame[:i] + bytes((v,)) + frame[i:])
    return out


@pytest.mark.parametrize(
    "motion", [Frame(FrameType.FORWARD, 1, 100), Frame(FrameType.LEFT, 200, 90)]
)
def test_no_single_byte_fault_starts_a_motion(motion: Frame) -> None:
    """The real firmware, fed a motion frame with one byte corrupted, dropped or inserted,
    then the commit the host would send for the intended frame, never moves differently
    from the intended command (and the host never sends that commit, as the echo
    differs, checked here too)."""
    good = encode(motion)
    commit = encode(commit_for(motion))
    started_wrong = 0
    for bad in _variants(good):
        fw, echo = _fw_after(bad)
        assert fw.state == State.IDLE and fw.duty(0) == 0.0, bad.hex()
        if echo == good:
            continue  # the fault was invisible (e.g. a noise byte before the frame)
        # the host would not commit; even if a commit were sent, nothing may start
        fw.rx(commit, 1)
        if fw.state == State.MOVING:
            started_wrong += 1
        fw.close()
    assert started_wrong == 0


def test_commit_is_bound_to_the_frame() -> None:
    fw = Firmware(watchdog_ms=0)
    m = Frame(FrameType.FORWARD, 5, 100)
    fw.rx(encode(m), 0)
    assert Parser().feed(fw.tx()) == [m]
    # a commit for another magnitude (other crc) is refused
    fw.rx(encode(commit_for(Frame(FrameType.FORWARD, 5, 101))), 1)
    nak = Parser().feed(fw.tx())
    assert nak == [Frame(FrameType.NAK, 5, Nak.MISMATCH)]
    assert fw.state == State.IDLE
    fw.rx(encode(m), 2)
    fw.tx()
    fw.rx(encode(commit_for(m)), 3)
    assert Parser().feed(fw.tx()) == [commit_for(m)]
    assert fw.state == State.MOVING
