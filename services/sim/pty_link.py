"""The firmware UART as a pseudo-terminal, with 9600-baud byte timing both ways.

The host side (the motor gateway) opens `path` with pyserial exactly as it would open
`/dev/ttyUSB0`. `path` is a stable symlink to the current pty slave, so an unplug
(`close()`) followed by a replug (`open()`) looks like a USB adapter disappearing and
coming back under the same name.

Timing model: 8N1 framing, 10 bits per byte. A byte the host writes arrives at the
firmware one byte time after the line is free; the firmware's bytes reach the host the
same way. All times are in the caller's clock (seconds of simulation time).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
import termios
import tty
from collections import deque
from pathlib import Path


class PtyLink:
    def __init__(self, baud: int = 9600, path: str | Path | None = None) -> None:
        if baud <= 0:
            raise ValueError(f"baud must be > 0, got {baud}")
        self.byte_s = 10.0 / baud
        if path is None:
            self._tmpdir: tempfile.TemporaryDirectory[str] | None = tempfile.TemporaryDirectory(
                prefix="kinbot-pty-"
            )
            path = Path(self._tmpdir.name) / "ttyKINBOT0"
        else:
            self._tmpdir = None
        self.path = str(path)
        self.master: int | None = None
        self._slave: int | None = None
        self.slave_name = ""
        self._to_fw: deque[tuple[float, int]] = deque()  # (arrival time, byte)
        self._to_host: deque[tuple[float, int]] = deque()  # (time fully sent, byte)
        self._rx_free_at = 0.0  # when the host->firmware line is idle again
        self._tx_free_at = 0.0
        self.bytes_to_fw = 0
        self.bytes_to_host = 0

    @property
    def connected(self) -> bool:
        return self.master is not None

    def open(self) -> str:
        """Create the pty pair (raw, non-blocking master) and point `path` at it."""
        if self.master is not None:
            return self.path
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        os.set_blocking(master, False)
        self.master, self._slave = master, slave  # keeping the slave open keeps it raw
        self.slave_name = os.ttyname(slave)
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(self.slave_name, tmp)
        os.replace(tmp, self.path)
        self._to_fw.clear()
        self._to_host.clear()
        return self.path

    def close(self) -> None:
        """Unplug: remove the device name and hang up the host's open handle."""
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        for fd in (self.master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self._slave = None
        self._to_fw.clear()
        self._to_host.clear()

    def shutdown(self) -> None:
        self.close()
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def poll_host(self, now: float) -> int:
        """Read what the host has written and schedule its arrival. Returns bytes read."""
        if self.master is None:
            return 0
        total = 0
        while True:
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break  # EIO: no host has the slave open
                raise
            if not data:
                break
            for b in data:
                self._rx_free_at = max(now, self._rx_free_at) + self.byte_s
                self._to_fw.append((self._rx_free_at, b))
            total += len(data)
        return total

    def arrived(self, now: float) -> bytes:
        """Bytes that have reached the firmware UART by `now`."""
        out = bytearray()
        while self._to_fw and self._to_fw[0][0] <= now:
            out.append(self._to_fw.popleft()[1])
        self.bytes_to_fw += len(out)
        return bytes(out)

    def send(self, data: bytes, now: float) -> None:
        """Queue firmware bytes for the host, starting at `now`."""
        for b in data:
            self._tx_free_at = max(now, self._tx_free_at) + self.byte_s
            self._to_host.append((self._tx_free_at, b))

    def flush(self, now: float) -> int:
        """Write to the host the bytes whose last bit has been sent by `now`."""
        out = bytearray()
        while self._to_host and self._to_host[0][0] <= now:
            out.append(self._to_host.popleft()[1])
        if out and self.master is not None:
            try:
                os.write(self.master, bytes(out))
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.EAGAIN):
                    raise
                # nobody listening or the buffer is full: the bytes are lost, as on a wire
        self.bytes_to_host += len(out)
        return len(out)

    def next_event(self) -> float | None:
        """Time of the next scheduled delivery in either direction, if any."""
        times = [q[0][0] for q in (self._to_fw, self._to_host) if q]
        return min(times) if times else None
