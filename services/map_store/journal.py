"""Append-only journal and atomic snapshots for the patch store.

Journal file: 8-byte magic, then records. A record is `>II` (payload length, CRC32 of payload)
followed by a msgpack payload; each append is one write followed by fsync. The first record is a
header naming the base map (digest) and the version the journal starts after.

Reading tolerates exactly one kind of damage, the one a killed writer leaves: a torn last record
(its bytes run past the end of the file, or it is the final record and its CRC fails). That tail
is copied to `<journal>.torn-<offset>` and then truncated away. Anything else (bad magic, a bad
record followed by more data, a length beyond `MAX_RECORD`) raises `JournalCorrupt` and the file
is left exactly as it was.

Snapshot file: 8-byte magic + one record, written to a temporary file, fsync'd, renamed over the
old one, and the directory fsync'd.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Any

import msgpack

from common.files import write_atomic

JOURNAL_MAGIC = b"KBMJRNL1"
SNAPSHOT_MAGIC = b"KBMSNAP1"
_HEAD = struct.Struct(">II")
MAX_RECORD = 64 << 20  # a single patch record is far smaller; larger lengths are corruption


class JournalCorrupt(ValueError):
    """A journal or snapshot damaged in a way that cannot be a torn final write."""


def _pack(obj: dict[str, Any]) -> bytes:
    payload = msgpack.packb(obj, use_bin_type=True)
    return _HEAD.pack(len(payload), zlib.crc32(payload)) + payload


def read_records(path: Path) -> tuple[list[dict[str, Any]], int, int]:
    """(records, good_length, file_length) of a journal; raises JournalCorrupt."""
    data = path.read_bytes()
    if data[: len(JOURNAL_MAGIC)] != JOURNAL_MAGIC:
        if len(data) < len(JOURNAL_MAGIC) and JOURNAL_MAGIC.startswith(data):
            return [], 0, len(data)  # killed while creating the file
        raise JournalCorrupt(f"{path}: not a map journal (bad magic)")
    off = len(JOURNAL_MAGIC)
    records: list[dict[str, Any]] = []
    while off < len(data):
        if len(data) - off < _HEAD.size:
            break  # torn header
        length, crc = _HEAD.unpack_from(data, off)
        if length > MAX_RECORD:
            raise JournalCorrupt(f"{path}: record at byte {off} claims {length} bytes (corrupt)")
        end = off + _HEAD.size + length
        if end > len(data):
            break  # torn payload
        payload = data[off + _HEAD.size : end]
        if zlib.crc32(payload) != crc:
            if end == len(data):
                break  # the final record, not fully on disk
            raise JournalCorrupt(
                f"{path}: record at byte {off} fails its CRC and is followed by more records"
            )
        try:
            rec = msgpack.unpackb(payload, raw=False)
        except (ValueError, msgpack.UnpackException) as e:
            raise JournalCorrupt(f"{path}: record at byte {off} does not decode: {e}") from None
        if not isinstance(rec, dict):
            raise JournalCorrupt(f"{path}: record at byte {off} is not a mapping")
        records.append(rec)
        off = end
    return records, off, len(data)


class Journal:
    """An open journal for appending; one writer (the store holds the lock)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    @staticmethod
    def create(path: Path, header: dict[str, Any]) -> None:
        write_atomic(path, JOURNAL_MAGIC + _pack(header))

    @staticmethod
    def truncate_torn(path: Path, good_length: int, file_length: int) -> Path | None:
        """Keep a copy of the torn tail beside the journal, then cut it off."""
        if good_length >= file_length:
            return None
        with open(path, "rb") as f:
            f.seek(good_length)
            tail = f.read()
        keep = path.with_name(f"{path.name}.torn-{good_length}")
        write_atomic(keep, tail)
        with open(path, "r+b") as f:
            f.truncate(good_length)
            f.flush()
            os.fsync(f.fileno())
        return keep

    def append(self, record: dict[str, Any]) -> None:
        """Write one record and return once it is on disk."""
        buf = _pack(record)
        n = os.write(self._fd, buf)
        if n != len(buf):  # a short write on a regular file means the disk is full
            raise OSError(f"{self.path}: short write ({n} of {len(buf)} bytes)")
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def write_snapshot(path: Path, snap: dict[str, Any]) -> None:
    write_atomic(path, SNAPSHOT_MAGIC + _pack(snap))


def read_snapshot(path: Path) -> dict[str, Any]:
    data = path.read_bytes()
    m = len(SNAPSHOT_MAGIC)
    if data[:m] != SNAPSHOT_MAGIC or len(data) < m + _HEAD.size:
        raise JournalCorrupt(f"{path}: not a map snapshot (bad magic or too short)")
    length, crc = _HEAD.unpack_from(data, m)
    payload = data[m + _HEAD.size :]
    if len(payload) != length or zlib.crc32(payload) != crc:
        raise JournalCorrupt(f"{path}: snapshot fails its length/CRC check")
    snap = msgpack.unpackb(payload, raw=False)
    if not isinstance(snap, dict):
        raise JournalCorrupt(f"{path}: snapshot is not a mapping")
    return snap
