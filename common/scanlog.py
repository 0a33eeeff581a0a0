"""Logs of odometry + range scans with ground truth, as one stream of events.

- CARMEN text logs (`carmen.py`): motion from the raw ODOM lines paired with the scans by
  time, the FLASER pose as ground truth. FLASER covers 180°, beam i at -90° + i * 180° /
  (n - 1). Other message types are skipped.
- Our MCAP recordings: decoded messages per key (`kinbot/<robot>/odom`, `kinbot/<robot>/scan`,
  `kinbot/sim/<robot>/truth`). `events_at_stamps` pairs each scan with odometry and truth
  interpolated at its stamp, as the service does; `read_mcap` feeds it from a recording
  (`common.recording.iter_recording`) given the codec's `decode`.
  `events_from_messages` is the simpler pairing with the latest odometry / truth before a scan.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from common.messages import RangeScan
from common.odombuf import OdomBuffer


class LogFormatError(ValueError):
    """A log line or record that cannot be read; the message names file, line and field."""


@dataclass(frozen=True)
class ScanEvent:
    t_s: float
    scan: RangeScan
    odom: tuple[float, float, float]  # odometry pose at the scan
    truth: tuple[float, float, float] | None


def read_carmen(
    path: str | os.PathLike[str],
    max_range_m: float = 8.0,
    fov: float = math.pi,
    odometry: str = "raw",
) -> Iterator[ScanEvent]:
    """Scan events of a CARMEN log (`common.carmen`: motion from the ODOM lines,
    or from the FLASER odom fields with odometry="flaser"). Readings >= max_range_m mean no
    return."""
    from common.carmen import read_carmen_log

    yield from read_carmen_log(path, max_range_m, fov, odometry).events


def write_carmen(
    path: str | os.PathLike[str], events: Iterable[ScanEvent], max_range_m: float = 8.0
) -> None:
    """Write ODOM + FLASER lines (no-return beams as max_range_m); for tests and experiments."""
    lines = [
        "# CARMEN log written by common.scanlog",
        "# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp",
    ]
    for ev in events:
        r = np.asarray(ev.scan["ranges_m"], dtype=np.float64)
        r = np.where(np.isfinite(r), r, max_range_m)
        truth = ev.truth if ev.truth is not None else ev.odom
        ox, oy, oth = ev.odom
        lines.append(f"ODOM {ox:.4f} {oy:.4f} {oth:.6f} 0 0 0 {ev.t_s:.6f} sim {ev.t_s:.6f}")
        lines.append(
            f"FLASER {r.size} "
            + " ".join(f"{v:.3f}" for v in r)
            + f" {truth[0]:.4f} {truth[1]:.4f} {truth[2]:.6f} {ox:.4f} {oy:.4f} {oth:.6f}"
            + f" {ev.t_s:.6f} sim {ev.t_s:.6f}"
        )
    Path(path).write_text("\n".join(lines) + "\n")


def events_from_messages(
    messages: Iterable[tuple[str, dict[str, Any]]], robot: str = "robot1"
) -> Iterator[ScanEvent]:
    """Scan events from decoded bus messages (key, message) in time order.

    Each scan is paired with the latest odometry and the latest truth seen before it; scans
    before the first odometry are skipped (nothing to move the filter with).
    """
    odom_key, scan_key = f"kinbot/{robot}/odom", f"kinbot/{robot}/scan"
    truth_key = f"kinbot/sim/{robot}/truth"
    odom: tuple[float, float, float] | None = None
    truth: tuple[float, float, float] | None = None
    for key, msg in messages:
        try:
            if key == odom_key:
                odom = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
            elif key == truth_key:
                truth = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
            elif key == scan_key and odom is not None:
                # recorded as published (valid); beams_from_scan checks it
                yield ScanEvent(int(msg["stamp_ns"]) * 1e-9, cast(RangeScan, msg), odom, truth)
        except (KeyError, TypeError, ValueError) as e:
            raise LogFormatError(f"{key}: bad message field: {e!r}") from None


def events_at_stamps(
    messages: Iterable[tuple[str, dict[str, Any]]], robot: str = "r1", max_gap_s: float = 0.25
) -> Iterator[ScanEvent]:
    """Scan events from decoded bus messages (key, message) in log-time order, paired the way
    the service pairs them: odometry and truth interpolated at each scan's stamp (the closest
    sample within max_gap_s when the stamp is not bracketed).

    A scan is held until odometry (and truth, once the log has some) at or after its stamp has
    been read, or until any message is 2 * max_gap_s newer than it; a scan with no odometry
    within max_gap_s is skipped.
    """
    odom_key, scan_key = f"kinbot/{robot}/odom", f"kinbot/{robot}/scan"
    truth_key = f"kinbot/sim/{robot}/truth"
    gap = round(max_gap_s * 1e9)
    odom, truth = OdomBuffer(), OdomBuffer()
    pending: deque[tuple[int, RangeScan]] = deque()
    horizon = 0  # newest stamp of any message

    def release(final: bool) -> Iterator[ScanEvent]:
        while pending:
            stamp, scan = pending[0]
            o, t = odom.newest(), truth.newest()
            have = o is not None and o[0] >= stamp and (t is None or t[0] >= stamp)
            if not (final or have or horizon - stamp > 2 * gap):
                return
            pending.popleft()
            pose = odom.at(stamp, gap)
            if pose is not None:
                yield ScanEvent(stamp * 1e-9, scan, pose, truth.at(stamp, gap))

    for key, msg in messages:
        if key not in (odom_key, scan_key, truth_key):
            continue
        try:
            stamp = int(msg["stamp_ns"])
            if key == scan_key:  # recorded as published (valid); beams_from_scan checks it
                pending.append((stamp, cast(RangeScan, msg)))
            else:
                pose = (float(msg["x"]), float(msg["y"]), float(msg["theta"]))
                (odom if key == odom_key else truth).add(stamp, pose)
        except (KeyError, TypeError, ValueError) as e:
            raise LogFormatError(f"{key}: bad message field: {e!r}") from None
        horizon = max(horizon, stamp)
        yield from release(False)
    yield from release(True)


def read_mcap(
    path: str | os.PathLike[str], decode: Callable[[bytes], dict[str, Any]], robot: str = "r1"
) -> Iterator[ScanEvent]:
    """Scan events of an MCAP recording (`services.recorder`) and its later parts, in log-time
    order; `decode` turns a message payload into a dict (`common.codec.decode`). A part whose
    writer did not finish counts up to its last complete chunk (said once, as a warning). A
    payload that does not decode, a recording with nothing readable, or one without any scan or
    odometry of `robot`, raises LogFormatError."""
    from common.recording import RecordingError, iter_recording

    path = Path(path)
    topics = {f"kinbot/{robot}/odom", f"kinbot/{robot}/scan", f"kinbot/sim/{robot}/truth"}
    seen: dict[str, int] = dict.fromkeys(topics, 0)

    def stream() -> Iterator[tuple[str, dict[str, Any]]]:
        try:
            for rec in iter_recording(path):
                if rec.key not in topics:
                    continue
                try:
                    msg = decode(rec.payload)
                except ValueError as e:  # CodecError is a ValueError
                    raise LogFormatError(
                        f"{path}: message on {rec.key} at log time {rec.log_time_ns} ns "
                        f"does not decode: {e}"
                    ) from None
                seen[rec.key] += 1
                yield rec.key, msg
        except RecordingError as e:
            raise LogFormatError(str(e)) from None

    try:
        yield from events_at_stamps(stream(), robot)
    except LogFormatError as e:
        if str(e).startswith(str(path)):
            raise
        raise LogFormatError(f"{path}: {e}") from None
    for key in (f"kinbot/{robot}/scan", f"kinbot/{robot}/odom"):
        if not seen[key]:
            found = ", ".join(sorted(k for k, n in seen.items() if n)) or "none of them"
            raise LogFormatError(f"{path}: no message on {key} (of {sorted(topics)}: {found})")
