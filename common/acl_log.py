"""A router's log of what its access control refused: one line per refused message.

zenoh logs each access-control decision at trace level, allowed and refused alike, and when it
caches the permissions of a key expression it evaluates all nine message kinds at once (those
are no messages, only a table). `RefusalLog` takes zenoh's log (it writes to stdout), keeps
every line that is not an access-control trace, and turns each real refusal into

    access control refused Put (ingress) on kinbot/r1/pose for depth_capture (zid 77049f...)

so that a router's log says who tried what. Logging every decision costs a formatted line per
message in zenoh and a read here: small next to the message itself.
"""

from __future__ import annotations

import os
import re
import threading
from typing import BinaryIO

# zenoh's log filter: warnings, and every access-control decision (the refusals are traces)
TRACE_FILTER = "warn,zenoh::net::routing::interceptor::access_control=trace"
TARGET = b"zenoh::net::routing::interceptor::access_control"
CACHED_KINDS = 9  # decisions logged when a key expression's permissions are cached

_ANSI = re.compile(rb"\x1b\[[0-9;]*m")
_THREAD = re.compile(rb"ThreadId\((\d+)\)")
_REFUSED = re.compile(
    rb"(?:Using cached result: )?(?P<zid>[0-9a-f]+) on (?P<subject>\S+) is unauthorized to "
    rb"(?P<what>.+?) on (?P<key>\S+)\s*$"
)
_CN = re.compile(rb"CertCommonName\(([^)]*)\)")


class RefusalFilter:
    """Feed it zenoh's log lines; it returns what to print (or None)."""

    def __init__(self) -> None:
        self._skip: dict[bytes, int] = {}  # thread -> cache-table lines still to skip

    def line(self, raw: bytes) -> bytes | None:
        text = _ANSI.sub(b"", raw)
        if TARGET not in text:
            return raw
        m = _THREAD.search(text)
        thread = m.group(1) if m else b""
        if b"caching permissions for" in text:
            self._skip[thread] = CACHED_KINDS
            return None
        if self._skip.get(thread, 0) > 0:
            self._skip[thread] -= 1
            return None
        if b"is unauthorized to" in text:
            r = _REFUSED.search(text)
            if r is None:
                return text
            cn = _CN.search(r["subject"])
            who = cn.group(1) if cn else b"an unknown subject"
            return (
                b"access control refused "
                + r["what"]
                + b" on "
                + r["key"]
                + b" for "
                + who
                + b" (zid "
                + r["zid"]
                + b")\n"
            )
        if b"is authorized to" in text:
            return None
        return text  # access control's own warnings and notes (a session matching no subject)


class RefusalLog:
    """Route this process's stdout (fd 1, where zenoh logs) through a `RefusalFilter` to
    `out` (the original stdout). `start()` before zenoh logs anything."""

    def __init__(self) -> None:
        self._filter = RefusalFilter()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        r, w = os.pipe()
        self._out = os.fdopen(os.dup(1), "wb", buffering=0)
        os.dup2(w, 1)
        os.close(w)
        self._thread = threading.Thread(target=self._pump, args=(os.fdopen(r, "rb"),), daemon=True)
        self._thread.start()

    def _pump(self, src: BinaryIO) -> None:
        for raw in src:
            out = self._filter.line(raw)
            if out is not None:
                self._out.write(out)

    def stop(self) -> None:
        """Hand stdout back and let the reader write what is left."""
        if self._thread is None:
            return
        os.dup2(self._out.fileno(), 1)  # closes the pipe's last writer: the reader ends
        self._thread.join(timeout=2.0)
        self._thread = None
