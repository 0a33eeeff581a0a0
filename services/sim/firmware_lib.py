"""ctypes binding to the real firmware core (`firmware/build/libkinbot_fw.so`).

The library is built on demand with `make -C firmware lib` when it is missing or older
than any firmware source. One `Firmware` is one microcontroller: bytes in, ticks,
encoder edges, duties and bytes out. Times are firmware milliseconds (uint32).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import threading
from enum import IntEnum
from pathlib import Path

from common.paths import ROOT

FIRMWARE_DIR = ROOT / "firmware"
LIB_PATH = FIRMWARE_DIR / "build" / "libkinbot_fw.so"

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


class FirmwareBuildError(RuntimeError):
    """The firmware library could not be built or loaded."""


class Mode(IntEnum):
    SAFE = 0
    THESIS = 1


def _sources() -> list[Path]:
    pats = ("core/*.c", "core/*.h", "hal/*.h", "hal/host/*.c", "hal/host/*.h", "Makefile")
    return [p for pat in pats for p in FIRMWARE_DIR.glob(pat)]


def _stale() -> bool:
    if not LIB_PATH.exists():
        return True
    built = LIB_PATH.stat().st_mtime
    return any(p.stat().st_mtime > built for p in _sources())


def build(force: bool = False) -> Path:
    """Build the library if needed; returns its path."""
    if not force and not _stale():
        return LIB_PATH
    if shutil.which("make") is None or not (shutil.which("cc") or shutil.which("gcc")):
        raise FirmwareBuildError(
            f"cannot build {LIB_PATH}: 'make' and a C compiler ('cc' or 'gcc') are required"
        )
    proc = subprocess.run(
        ["make", "-C", str(FIRMWARE_DIR), "lib"], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise FirmwareBuildError(
            f"'make -C {FIRMWARE_DIR} lib' failed ({proc.returncode}):\n{proc.stderr[-2000:]}"
        )
    return LIB_PATH


def load() -> ctypes.CDLL:
    """Load (building first if needed) the shared library, once per process."""
    global _lib
    with _lock:
        if _lib is None:
            path = build()
            try:
                lib = ctypes.CDLL(str(path))
            except OSError as exc:
                raise FirmwareBuildError(f"cannot load {path}: {exc}") from exc
            p, u8, u16, u32, i16, i32 = (
                ctypes.c_void_p,
                ctypes.c_uint8,
                ctypes.c_uint16,
                ctypes.c_uint32,
                ctypes.c_int16,
                ctypes.c_int32,
            )
            sig = {
                "kfw_create": (p, [ctypes.c_int, u32, u32, u32]),
                "kfw_destroy": (None, [p]),
                "kfw_state": (u8, [p]),
                "kfw_reason": (u8, [p]),
                "kfw_count": (i32, [p, u8]),
                "kfw_travelled": (u16, [p]),
                "kfw_rejects": (u32, [p]),
                "kfw_frames": (u32, [p]),
                "fw_rx_byte": (None, [p, u8, u32]),
                "fw_tick": (None, [p, u32]),
                "fw_encoder_edge": (None, [p, u8]),
                "fw_duty": (i16, [p, u8]),
                "fw_tx_pop": (ctypes.c_size_t, [p, ctypes.c_char_p, ctypes.c_size_t]),
            }
            for name, (res, args) in sig.items():
                fn = getattr(lib, name)
                fn.restype = res
                fn.argtypes = args
            _lib = lib
        return _lib


class Firmware:
    """One firmware instance (not thread-safe: drive it from one thread)."""

    LEFT = 0
    RIGHT = 1

    def __init__(
        self,
        mode: Mode = Mode.SAFE,
        watchdog_ms: int | None = None,
        stall_ms: int = 1000,
        now_ms: int = 0,
    ) -> None:
        self._lib = load()
        wd = (500 if mode == Mode.SAFE else 0) if watchdog_ms is None else watchdog_ms
        handle = self._lib.kfw_create(int(mode), wd, stall_ms, now_ms & 0xFFFFFFFF)
        if not handle:
            raise MemoryError("kfw_create failed")
        self._h: int | None = handle
        self._buf = ctypes.create_string_buffer(64)
        self.mode = mode
        self.watchdog_ms = wd

    def close(self) -> None:
        if self._h:
            self._lib.kfw_destroy(self._h)
            self._h = None

    def __del__(self) -> None:
        self.close()

    def rx(self, data: bytes, now_ms: int) -> None:
        for b in data:
            self._lib.fw_rx_byte(self._h, b, now_ms & 0xFFFFFFFF)

    def tick(self, now_ms: int) -> None:
        self._lib.fw_tick(self._h, now_ms & 0xFFFFFFFF)

    def edge(self, side: int) -> None:
        self._lib.fw_encoder_edge(self._h, side)

    def duty(self, side: int) -> float:
        """Signed duty, -1..1."""
        return float(self._lib.fw_duty(self._h, side)) / 1000.0

    def tx(self) -> bytes:
        n = self._lib.fw_tx_pop(self._h, self._buf, len(self._buf))
        return self._buf.raw[:n]

    @property
    def state(self) -> int:
        return int(self._lib.kfw_state(self._h))

    @property
    def reason(self) -> int:
        return int(self._lib.kfw_reason(self._h))

    def count(self, side: int) -> int:
        return int(self._lib.kfw_count(self._h, side))

    @property
    def travelled(self) -> int:
        return int(self._lib.kfw_travelled(self._h))

    @property
    def rejects(self) -> int:
        return int(self._lib.kfw_rejects(self._h))

    @property
    def frames(self) -> int:
        return int(self._lib.kfw_frames(self._h))
