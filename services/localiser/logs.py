"""Logs of odometry + range scans with ground truth, as one stream of events.

- CARMEN text logs: `ODOM x y theta tv rv accel ts host logger_ts` and
  `FLASER n r1..rn x y theta odom_x odom_y odom_theta ts host logger_ts`; the pose in a FLASER
  line is ground truth (or the reference the log's author trusts), odom_* the odometry at the
  scan. FLASER covers 180°, beam i at -90° + i * 180° / (n - 1). Other message types are
  skipped.
- Our MCAP recordings: `events_from_messages` takes decoded messages per key
  (`kinbot/<robot>/odom`, `kinbot/<robot>/scan`, `kinbot/sim/<robot>/truth`); `read_mcap` feeds
  it from a file given the codec's `decode`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


class LogFormatError(ValueError):
    """A log line or record that cannot be read; the message names file, line and field."""


@dataclass(frozen=True)
class ScanEvent:
    t_s: float
    scan: dict[str, Any]  # RangeScan
    odom: tuple[float, float, float]  # odometry pose at the scan
    truth: tuple[float, float, float] | None


def read_carmen(
    path: str | os.PathLike[str], max_range_m: float = 8.0, fov: float = math.pi
) -> Iterator[ScanEvent]:
    """Scan events of a CARMEN log, in file order. Readings >= max_range_m mean no return."""
    path = Path(path)
    try:
        f = open(path, encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such log file") from None
    seq = 0
    with f:
        for lineno, line in enumerate(f, 1):
            parts = line.split()
            if not parts or parts[0].startswith("#") or parts[0] != "FLASER":
                continue
            where = f"{path}:{lineno}"
            try:
                n = int(parts[1])
            except (IndexError, ValueError):
                raise LogFormatError(f"{where}: FLASER needs the beam count n") from None
            if n < 2 or len(parts) < 2 + n + 7:
                raise LogFormatError(f"{where}: FLASER with n={n} needs {n + 9} fields or more")
            try:
                ranges = np.array(parts[2 : 2 + n], dtype=np.float64)
                x, y, th, ox, oy, oth, ts = (float(v) for v in parts[2 + n : 2 + n + 7])
            except ValueError as e:
                raise LogFormatError(f"{where}: bad number in FLASER: {e}") from None
            ranges[~np.isfinite(ranges) | (ranges >= max_range_m) | (ranges <= 0)] = np.nan
            seq += 1
            scan = {
                "stamp_ns": round(ts * 1e9),
                "seq": seq,
                "frame_id": "front_laser",
                "angle_min": -fov / 2,
                "angle_increment": fov / (n - 1),
                "range_min_m": 0.0,
                "range_max_m": max_range_m,
                "ranges_m": ranges.astype(np.float32),
                "origin_forward_m": 0.0,
            }
            yield ScanEvent(ts, scan, (ox, oy, oth), (x, y, th))


def write_carmen(
    path: str | os.PathLike[str], events: Iterable[ScanEvent], max_range_m: float = 8.0
) -> None:
    """Write ODOM + FLASER lines (no-return beams as max_range_m); for tests and experiments."""
    lines = [
        "# CARMEN log written by services.localiser.logs",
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
                yield ScanEvent(int(msg["stamp_ns"]) * 1e-9, msg, odom, truth)
        except (KeyError, TypeError, ValueError) as e:
            raise LogFormatError(f"{key}: bad message field: {e!r}") from None


def read_mcap(
    path: str | os.PathLike[str], decode: Callable[[bytes], dict[str, Any]], robot: str = "robot1"
) -> Iterator[ScanEvent]:
    """Scan events of an MCAP recording; `decode` turns a message payload into a dict."""
    from mcap.reader import make_reader

    topics = [f"kinbot/{robot}/odom", f"kinbot/{robot}/scan", f"kinbot/sim/{robot}/truth"]
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such recording") from None
    with f:
        reader = make_reader(f)
        stream = (
            (channel.topic, decode(message.data))
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True)
        )
        yield from events_from_messages(stream, robot)
