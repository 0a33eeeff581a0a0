"""Regenerate protocol.txt from the case list below (run from the repository root:
`.venv/bin/python firmware/vectors/gen_vectors.py`). The file is the reference: the C
parser and the Python parser must both reproduce every expected line."""

from pathlib import Path

from services.motor_gateway.protocol import (
    Frame,
    FrameType,
    Mode,
    Parser,
    Status,
    commit_for,
    crc8,
    describe,
    encode,
)

OUT = Path(__file__).with_name("protocol.txt")


def hexs(b: bytes) -> str:
    return " ".join(f"{x:02x}" for x in b)


def line(kind: str, mode: Mode, data: bytes, note: str) -> str:
    p = Parser(mode)
    frames = p.feed(data)
    exp = " ; ".join(describe(f, mode) for f in frames) or "-"
    return f"{kind} {mode.name.lower()} | {hexs(data)} | {exp} | rejects={p.rejects}  # {note}"


def main() -> None:
    S, E = Mode.SAFE, Mode.THESIS
    fwd = Frame(FrameType.FORWARD, 1, 100)
    rows = [
        "# Golden vectors of the kinbot wheel protocol (see ../PROTOCOL.md).",
        "# kind mode | bytes (hex) | frames decoded from a fresh parser (' ; ' separated, '-' none) | rejects=N",
        "# kind: enc = the bytes are exactly the encoding of the single frame (both directions tested)",
        "#       dec = decode only (noise, corruption, truncation, resynchronisation)",
        "#       crc = CRC-8/SMBUS of the bytes, hex",
        "# Anything after '#' on a line is a comment.",
        f"crc | {hexs(b'123456789')} | {crc8(b'123456789'):02x}  # standard check value",
        f"crc | {hexs(b'')} | {crc8(b''):02x}  # empty input",
    ]
    enc_safe = [
        (fwd, "forward 100 cm"),
        (Frame(FrameType.LEFT, 2, 90), "left turn 90 deg"),
        (Frame(FrameType.RIGHT, 3, 45), "right turn 45 deg"),
        (Frame(FrameType.FORWARD, 255, 65535), "largest magnitude, last seq"),
        (Frame(FrameType.FORWARD, 0, 0x2020), "start bytes inside the payload"),
        (Frame(FrameType.RESUME, 4, 0), "resume (needs a commit)"),
        (commit_for(fwd), "commit of 'forward 100 cm seq 1'"),
        (commit_for(Frame(FrameType.LEFT, 2, 90)), "commit of 'left 90 seq 2'"),
        (Frame(FrameType.PAUSE, 5, 0), "pause"),
        (Frame(FrameType.STOP, 6, 0), "stop"),
        (Frame(FrameType.STATUS_REQ, 7, 0), "status request"),
        (Frame(FrameType.HEARTBEAT, 8, 0), "heartbeat"),
        (Frame(FrameType.NAK, 9, 1), "nak: no pending motion"),
        (Frame(FrameType.NAK, 10, 2), "nak: commit does not match"),
        (Status(7, 1, 1, 6, 42, 36, 37), "status: moving 42 cm"),
        (Status(11, 2, 3, 1, 90, 0xFFE8, 24), "status: left turn done, left wheel -24"),
        (Status(12, 2, 4, 2, 13, 0, 0), "status: watchdog fault"),
    ]
    for f, note in enc_safe:
        rows.append(line("enc", S, encode(f), note))
    fb = encode(fwd)
    pb = encode(Frame(FrameType.PAUSE, 5, 0))
    sb = encode(Frame(FrameType.STATUS_REQ, 7, 0))
    hb = encode(Frame(FrameType.HEARTBEAT, 8, 0))
    st = encode(Status(7, 1, 1, 6, 42, 36, 37))
    dec_safe = [
        (bytes.fromhex("ff0013") + fb, "noise before a frame"),
        (fb[:5] + bytes(((fb[5] + 1) & 0xFF,)), "bad crc"),
        (fb[:4], "truncated: nothing yet"),
        (fb[:3] + pb, "truncated frame then pause: pause recovered"),
        (b"\x20" + fb, "inserted start byte before a frame"),
        (fb[:2] + b"\x20" + fb[2:] + hb, "inserted start byte inside a frame, then heartbeat"),
        (fb[:2] + b"\x55" + fb[2:] + hb, "inserted byte inside a frame, then heartbeat"),
        (
            fb[:3] + fb[4:] + hb,
            "dropped byte: crc passes by chance (1/256); the echo check and commit stop it",
        ),
        (fb[1:] + hb, "dropped start byte, then heartbeat"),
        (pb + sb, "two frames back to back"),
        (st[:12] + bytes(((st[12] ^ 0x01),)) + hb, "status with bad crc, then heartbeat"),
        (st[:6] + pb, "truncated status then pause"),
        (bytes.fromhex("205a000000") + pb, "unknown type then pause"),
        (bytes(range(0x21, 0x40)) + fb, "long noise then frame"),
    ]
    for i in range(6):
        for flip in (0x01, 0x80):
            b = bytearray(fb)
            b[i] ^= flip
            dec_safe.append((bytes(b), f"forward frame, byte {i} xor {flip:#04x}"))
    for data, note in dec_safe:
        rows.append(line("dec", S, data, note))
    enc_thesis = [
        (Frame(FrameType.FORWARD, 0, 100), "thesis forward 100 cm"),
        (Frame(FrameType.LEFT, 0, 90), "thesis left 90 deg"),
        (Frame(FrameType.RIGHT, 0, 300), "thesis right 300 deg"),
        (Frame(FrameType.PAUSE, 0, 0), "thesis pause"),
        (Frame(FrameType.RESUME, 0, 0), "thesis resume"),
        (Frame(FrameType.STATUS_REQ, 0, 0), "thesis status request"),
        (Status(travelled=57), "thesis status: travelled 57"),
    ]
    for f, note in enc_thesis:
        rows.append(line("enc", E, encode(f, E), note))
    sf = encode(Frame(FrameType.FORWARD, 0, 100), E)
    dec_thesis = [
        (
            bytes.fromhex("20466500"),
            "thesis: corrupted magnitude is accepted (why safe mode exists)",
        ),
        (bytes.fromhex("205a0000") + sf, "thesis: unknown type then forward"),
        (bytes.fromhex("0102") + sf, "thesis: noise then forward"),
    ]
    for data, note in dec_thesis:
        rows.append(line("dec", E, data, note))
    OUT.write_text("\n".join(rows) + "\n")
    print(f"wrote {len(rows)} lines to {OUT}")


if __name__ == "__main__":
    main()
