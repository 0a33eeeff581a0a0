"""`replay`: put a recording back on the bus keeping the original spacing of messages.

A recording may come from another version of kinbot: a payload that no longer matches the
current schema of its key (or is not msgpack at all) is not published, only counted per key and
reason (`Checker`), unless the user asks for it (`publish_invalid`)."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

from common import codec, schemas
from common.bus import Bus
from common.errors import MessageError
from common.recording import Recorded, iter_recording, key_matches, log, summarise

ENCODING = "msgpack"


class Checker:
    """Whether a recorded payload fits the current schema of the key it goes out on; counts
    the misfits per (key, reason) and notes once per key what differs about its channel."""

    def __init__(self) -> None:
        self.refused: dict[tuple[str, str], int] = {}
        self.example: dict[str, str] = {}  # key -> the first refusal's message
        self.checked = 0
        self._schema: dict[str, schemas.Schema | None] = {}
        self._noted: set[str] = set()

    def prepare(self, keys: list[str]) -> None:
        """Compile the schemas of `keys` now: compiling one mid-replay would delay a message."""
        for key in keys:
            if key not in self._schema:
                self._schema[key] = schemas.for_key(key)

    def _note_once(self, key: str, text: str) -> None:
        if key not in self._noted:
            self._noted.add(key)
            log.warning("%s", text)

    def reason(self, key: str, m: Recorded) -> str | None:
        """Why `m` must not go out on `key` today (a short kind), or None if it may."""
        self.checked += 1
        if m.encoding != ENCODING:
            self._note_once(
                key,
                f"{key}: message encoding {m.encoding!r} is not {ENCODING!r}: "
                "not a kinbot message, not replayed",
            )
            return self._refuse(key, f"encoding {m.encoding}"[:40], f"encoding {m.encoding!r}")
        if key not in self._schema:
            self._schema[key] = schemas.for_key(key)
        sch = self._schema[key]
        if sch is None:
            return None  # a key without a schema carries anything
        if m.schema and m.schema != sch.name:
            self._note_once(
                key,
                f"{key}: recorded as {m.schema}, the key now carries "
                f"{sch.name}: each message is checked against {sch.name}",
            )
        try:
            sch.validate(codec.decode(m.payload))
        except MessageError as e:
            return self._refuse(key, getattr(e, "reason", "message"), str(e))
        except Exception as e:  # noqa: BLE001 - a payload this strange is a misfit like any other
            return self._refuse(key, "codec", f"{type(e).__name__}: {e}")
        return None

    def _refuse(self, key: str, reason: str, detail: str) -> str:
        self.refused[(key, reason)] = self.refused.get((key, reason), 0) + 1
        self.example.setdefault(key, detail[:200])
        return reason

    def summary(self, published: bool) -> str:
        """One line on what did not fit ("" when everything did)."""
        n = sum(self.refused.values())
        if not n:
            return ""
        per_key: dict[str, list[str]] = {}
        for (key, reason), k in sorted(self.refused.items()):
            per_key.setdefault(key, []).append(f"{k} {reason}")
        what = "published anyway" if published else "not published (--publish-invalid sends them)"
        keys = "; ".join(
            f"{key}: {', '.join(r)} (first: {self.example[key]})" for key, r in per_key.items()
        )
        return (
            f"{n} of {self.checked} messages do not match the current schema of their key, "
            f"{what}: {keys}"
        )


def remap(key: str, rules: list[tuple[str, str]]) -> str:
    """Replace a leading key prefix (whole chunks): ("kinbot/r1", "kinbot/r2")."""
    for old, new in rules:
        if key == old or key.startswith(old.rstrip("/") + "/"):
            return new.rstrip("/") + key[len(old.rstrip("/")) :]
    return key


def replay(
    bus: Bus,
    path: Path,
    stop: threading.Event,
    rate: float = 1.0,
    loop: bool = False,
    start_s: float = 0.0,
    keys: str | None = None,
    rules: list[tuple[str, str]] | None = None,
    settle_s: float = 0.5,
    match_wait_s: float = 2.0,
    checker: Checker | None = None,
    publish_invalid: bool = False,
) -> int:
    """Publish the recording's payloads unchanged; returns the number of messages sent. With a
    `checker`, a payload that does not fit the current schema of its key is counted there and
    only published with `publish_invalid`.

    Waits `settle_s` first: a fresh session's first puts would otherwise race its connection
    set-up and arrive bunched together; then, up to `match_wait_s`, until the session knows a
    subscriber of every key it will publish (before that, its puts reach none of them).
    """
    if rate <= 0:
        raise ValueError("rate must be > 0")
    if stop.wait(settle_s):
        return 0
    recorded = [c["key"] for c in summarise(path)["channels"]]
    out_keys = {remap(k, rules or []) for k in recorded if keys is None or key_matches(keys, k)}
    if out_keys and not bus.transport.matched(sorted(out_keys), match_wait_s):
        log.info("replay: some of %s have no subscriber yet; publishing anyway", sorted(out_keys))
    sent = 0
    noted: set[str] = set()

    def note_once(note: str) -> None:  # a looping replay reads the same damage every pass
        if note not in noted:
            noted.add(note)
            log.warning("%s", note)

    while not stop.is_set():
        t0_rec: int | None = None
        t0_wall = 0.0
        first = None
        for m in iter_recording(path, keys, note_once):
            if first is None:
                first = m.log_time_ns
            if m.log_time_ns - first < start_s * 1e9:
                continue
            key = remap(m.key, rules or [])
            m = dataclasses.replace(m, payload=codec.unpack_depth(m.payload))  # as on the bus
            if checker is not None and checker.reason(key, m) and not publish_invalid:
                continue  # checked before the wait: its cost does not shift the spacing
            if t0_rec is None:
                t0_rec, t0_wall = m.log_time_ns, time.perf_counter()
            due = t0_wall + (m.log_time_ns - t0_rec) / 1e9 / rate
            left = due - time.perf_counter()
            if left > 0.002 and stop.wait(left - 0.002):
                return sent
            while time.perf_counter() < due:  # the last ~2 ms: spin for precise spacing
                pass
            bus.transport.put(key, m.payload)
            sent += 1
            if stop.is_set():
                return sent
        if not loop or first is None:
            break
    return sent
