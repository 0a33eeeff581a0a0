"""Serial protocol of the wheel firmware: frame encoding and a resynchronising parser.

Mirrors `firmware/core/proto.c` byte for byte; `firmware/PROTOCOL.md` is the reference
and `firmware/vectors/protocol.txt` holds the golden vectors both sides are tested on.

Safe mode (default): every frame is ``0x20 type seq arg_lo arg_hi crc8`` (6 bytes), the
status reply is 13 bytes, CRC-8/SMBUS over all bytes before it. Thesis mode: the thesis'
4-byte frames ``0x20 type lo hi`` with no CRC.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

START = 0x20
SAFE_LEN = 6
STATUS_LEN = 13
THESIS_LEN = 4
MAX_FRAME = STATUS_LEN


class Mode(IntEnum):
    SAFE = 0
    THESIS = 1


class FrameType(IntEnum):
    """Frame types (the second byte)."""

    FORWARD = ord("F")
    LEFT = ord("L")
    RIGHT = ord("R")
    RESUME = ord("G")
    COMMIT = ord("C")
    PAUSE = ord("P")
    STOP = ord("X")
    STATUS_REQ = ord("S")
    HEARTBEAT = ord("H")
    NAK = ord("N")
    STATUS = ord("T")


MOTION_TYPES = frozenset({FrameType.FORWARD, FrameType.LEFT, FrameType.RIGHT, FrameType.RESUME})
SAFE_TYPES = frozenset(FrameType)
THESIS_TYPES = MOTION_TYPES | {FrameType.PAUSE, FrameType.STATUS_REQ, FrameType.STATUS}


class Nak(IntEnum):
    NO_PENDING = 1
    MISMATCH = 2
    NOT_PAUSED = 3


class State(IntEnum):
    """Firmware run state, as in the status frame (names match MotorState.state)."""

    IDLE = 0
    MOVING = 1
    PAUSED = 2
    DONE = 3
    FAULT = 4
    STOPPED = 5


class Reason(IntEnum):
    NONE = 0
    REACHED = 1
    WATCHDOG = 2
    STOP = 3
    STALL = 4
    PAUSE = 5
    STARTED = 6
    RESUMED = 7


def crc8(data: bytes | bytearray) -> int:
    """CRC-8/SMBUS (poly 0x07, init 0): check value of b"123456789" is 0xF4."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


@dataclass(frozen=True)
class Frame:
    """A 6-byte safe-mode frame or a 4-byte thesis frame (seq is 0 in thesis mode)."""

    type: int
    seq: int = 0
    arg: int = 0


@dataclass(frozen=True)
class Status:
    """Status reply. travelled: cm or degrees of the current motion; left/right:
    cumulative signed wheel counts modulo 2**16 (thesis mode carries travelled only)."""

    req: int = 0
    cmd: int = 0
    state: int = 0
    reason: int = 0
    travelled: int = 0
    left: int = 0
    right: int = 0
    type: int = field(default=FrameType.STATUS, init=False)


AnyFrame = Frame | Status


def frame_len(mode: Mode, type_: int) -> int:
    """Length in bytes of a frame of this type, 0 if the type is unknown in `mode`."""
    if mode == Mode.THESIS:
        return THESIS_LEN if type_ in THESIS_TYPES else 0
    if type_ == FrameType.STATUS:
        return STATUS_LEN
    return SAFE_LEN if type_ in SAFE_TYPES else 0


def _u16(v: int, name: str) -> bytes:
    if not 0 <= v <= 0xFFFF:
        raise ValueError(f"{name}={v} does not fit in 16 bits")
    return bytes((v & 0xFF, v >> 8))


def _u8(v: int, name: str) -> int:
    if not 0 <= v <= 0xFF:
        raise ValueError(f"{name}={v} does not fit in 8 bits")
    return v


def encode(frame: AnyFrame, mode: Mode = Mode.SAFE) -> bytes:
    """Bytes of `frame` on the wire."""
    if frame_len(mode, frame.type) == 0:
        raise ValueError(f"frame type {frame.type!r} is not defined in {mode.name} mode")
    head = bytes((START, frame.type))
    if mode == Mode.THESIS:
        value = frame.travelled if isinstance(frame, Status) else frame.arg
        return head + _u16(value, "travelled" if isinstance(frame, Status) else "arg")
    if isinstance(frame, Status):
        body = head + bytes(
            (
                _u8(frame.req, "req"),
                _u8(frame.cmd, "cmd"),
                _u8(frame.state, "state"),
                _u8(frame.reason, "reason"),
            )
        )
        body += _u16(frame.travelled, "travelled")
        body += _u16(frame.left, "left") + _u16(frame.right, "right")
    else:
        body = head + bytes((_u8(frame.seq, "seq"),)) + _u16(frame.arg, "arg")
    return body + bytes((crc8(body),))


def _decode(mode: Mode, b: bytes) -> AnyFrame:
    t = b[1]
    if mode == Mode.THESIS:
        v = b[2] | b[3] << 8
        return Status(travelled=v) if t == FrameType.STATUS else Frame(t, 0, v)
    if t == FrameType.STATUS:
        return Status(
            req=b[2],
            cmd=b[3],
            state=b[4],
            reason=b[5],
            travelled=b[6] | b[7] << 8,
            left=b[8] | b[9] << 8,
            right=b[10] | b[11] << 8,
        )
    return Frame(t, b[2], b[3] | b[4] << 8)


class Parser:
    """Byte-stream parser with the same states and resynchronisation as the C one.

    A frame with an unknown type or a bad CRC is dropped one byte at a time: the real
    frame may start at a later start byte inside the rejected bytes.
    """

    def __init__(self, mode: Mode = Mode.SAFE) -> None:
        self.mode = mode
        self.buf = bytearray()
        self.rejects = 0
        self.noise = 0

    def reset(self) -> None:
        """Drop a partial frame (e.g. after an inter-byte gap)."""
        if self.buf:
            self.rejects += 1
        self.buf.clear()

    @property
    def partial(self) -> bool:
        return bool(self.buf)

    def _shift(self, n: int) -> None:
        i = n
        while i < len(self.buf) and self.buf[i] != START:
            i += 1
            self.noise += 1
        del self.buf[:i]

    def _pending(self) -> list[AnyFrame]:
        out: list[AnyFrame] = []
        while len(self.buf) >= 2:
            need = frame_len(self.mode, self.buf[1])
            if need == 0:
                self.rejects += 1
                self._shift(1)
                continue
            if len(self.buf) < need:
                break
            if self.mode == Mode.SAFE and crc8(self.buf[: need - 1]) != self.buf[need - 1]:
                self.rejects += 1
                self._shift(1)
                continue
            out.append(_decode(self.mode, bytes(self.buf[:need])))
            self._shift(need)
        return out

    def feed(self, data: bytes) -> list[AnyFrame]:
        """Feed received bytes; returns the valid frames completed by them, in order."""
        out: list[AnyFrame] = []
        for b in data:
            if not self.buf and b != START:
                self.noise += 1
                continue
            self.buf.append(b)
            out.extend(self._pending())
        return out


def describe(frame: AnyFrame, mode: Mode = Mode.SAFE) -> str:
    """Canonical text of a frame, as written in the golden vector file."""
    name = chr(frame.type)
    if isinstance(frame, Status):
        if mode == Mode.THESIS:
            return f"{name} travelled={frame.travelled}"
        return (
            f"{name} req={frame.req} cmd={frame.cmd} state={frame.state} "
            f"reason={frame.reason} travelled={frame.travelled} "
            f"left={frame.left} right={frame.right}"
        )
    if mode == Mode.THESIS:
        return f"{name} arg={frame.arg}"
    return f"{name} seq={frame.seq} arg={frame.arg}"


def commit_for(motion: Frame) -> Frame:
    """The COMMIT that starts `motion` (safe mode): it names the motion's type and CRC."""
    if motion.type not in MOTION_TYPES:
        raise ValueError(f"{chr(motion.type)!r} frames do not need a commit")
    crc = encode(motion)[-1]
    return Frame(FrameType.COMMIT, motion.seq, motion.type | crc << 8)


@dataclass(frozen=True)
class Vector:
    """One line of the golden vector file."""

    line: int
    kind: str  # "crc" or "enc" (exact encoding of one frame) or "dec" (decode only)
    mode: Mode
    data: bytes
    expect: tuple[str, ...]
    rejects: int


def load_vectors(path: Path) -> list[Vector]:
    """Parse `firmware/vectors/protocol.txt`; a malformed line raises with its number."""
    out: list[Vector] = []
    for n, raw in enumerate(path.read_text().splitlines(), start=1):
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        parts = [p.strip() for p in text.split("|")]
        try:
            head = parts[0].split()
            kind = head[0]
            if kind == "crc":
                data = bytes.fromhex(parts[1])
                out.append(Vector(n, kind, Mode.SAFE, data, (parts[2],), 0))
                continue
            mode = Mode[head[1].upper()]
            data = bytes.fromhex(parts[1])
            expect = tuple(s.strip() for s in parts[2].split(";")) if parts[2] != "-" else ()
            rejects = int(parts[3].removeprefix("rejects="))
            if kind not in ("enc", "dec"):
                raise ValueError(f"unknown kind {kind!r}")
        except (IndexError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}:{n}: malformed vector line: {exc}") from exc
        out.append(Vector(n, kind, mode, data, expect, rejects))
    return out
