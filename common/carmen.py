"""CARMEN text logs as scan events, with motion from the raw ODOM lines.

`ODOM x y theta tv rv accel ts host logger_ts` is wheel odometry;
`FLASER n r1..rn x y theta odom_x odom_y odom_theta ts host logger_ts` a scan with the pose the
log's author trusts (ground truth here). In corrected logs the FLASER odom fields repeat that
pose, so taking motion from them is perfect odometry: `odometry="flaser"` keeps that only as an
explicit choice. With `odometry="raw"` (the default) motion comes from the ODOM lines:

- an ODOM stamp more than `reset_s` behind the newest one, or one going back to <= 0
  (corrected logs re-anchor the odometry on the corrected pose after every scan, with a stamp
  of 0 or garbage) starts a new
  odometry frame at the newest instant; only increments inside a frame are used, chained into
  one continuous odometry track (the service treats such a stamp as an odometry reset too);
- a stamp less than `reset_s` behind the newest is put back in stamp order (counted as
  reordered); a repeated stamp keeps the later line;
- each scan takes the odometry interpolated at its stamp (closest sample within `max_gap_s`
  when not bracketed); a scan with no odometry that close is dropped (counted).

Stamps that cannot tell scans apart (most consecutive scans share one) make time pairing
meaningless: the log is then read in file order (each scan with the latest ODOM before it) and
`coarse_stamps` is set, so the evaluation reports per scan instead of per second.
"""

from __future__ import annotations

import gzip
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from common.messages import RangeScan
from common.odombuf import OdomBuffer, Pose, carry
from common.scanlog import LogFormatError, ScanEvent

COARSE_SHARED_FRAC = 0.5  # this share of scan intervals with no stamp change: coarse stamps
BAD_LINES_SHOWN = 5  # malformed lines quoted in the warnings (all are counted)


@dataclass
class CarmenRead:
    events: list[ScanEvent]
    odometry: str  # "raw" or "flaser"
    odom_lines: int = 0
    odom_reordered: int = 0
    odom_frames: int = 0  # odometry frames (1 + re-anchorings)
    scans_in: int = 0
    scans_dropped: int = 0  # no odometry within max_gap_s of the scan's stamp
    bad_lines: int = 0  # malformed ODOM / FLASER lines skipped (skip_bad=True)
    coarse_stamps: bool = False
    warnings: list[str] = field(default_factory=list)

    def report(self) -> dict[str, object]:
        return {
            "odometry": self.odometry,
            "odom_lines": self.odom_lines,
            "odom_reordered": self.odom_reordered,
            "odom_frames": self.odom_frames,
            "scans_in": self.scans_in,
            "scans_used": len(self.events),
            "scans_dropped": self.scans_dropped,
            "bad_lines": self.bad_lines,
            "coarse_stamps": self.coarse_stamps,
        }


@dataclass
class _Scan:
    lineno: int
    stamp: float
    scan: RangeScan
    truth: Pose
    flaser_odom: Pose
    odom_before: int  # ODOM lines read before this scan (file-order pairing)


def _open(path: Path) -> IO[str]:
    try:
        if path.suffix == ".gz":
            return gzip.open(path, "rt", encoding="utf-8", errors="replace")
        return open(path, encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such log file") from None


def _parse(
    path: Path, max_range_m: float, fov: float, bad: list[str] | None = None
) -> tuple[list[tuple[int, float, Pose]], list[_Scan]]:
    """ODOM samples and scans of the log; a malformed line raises LogFormatError, or with a
    `bad` list is skipped and its error appended there."""
    odom: list[tuple[int, float, Pose]] = []
    scans: list[_Scan] = []
    with _open(path) as f:
        for lineno, line in enumerate(f, 1):
            try:
                _parse_line(path, lineno, line, max_range_m, fov, odom, scans)
            except LogFormatError as e:
                if bad is None:
                    raise
                bad.append(str(e))
    return odom, scans


def _parse_line(
    path: Path,
    lineno: int,
    line: str,
    max_range_m: float,
    fov: float,
    odom: list[tuple[int, float, Pose]],
    scans: list[_Scan],
) -> None:
    parts = line.split()
    if not parts or parts[0] not in ("ODOM", "FLASER"):
        return
    where = f"{path}:{lineno}"
    if parts[0] == "ODOM":
        try:
            x, y, th = (float(v) for v in parts[1:4])
            ts = float(parts[7])
        except (IndexError, ValueError):
            raise LogFormatError(f"{where}: ODOM needs x y theta tv rv accel ts") from None
        if not all(math.isfinite(v) for v in (x, y, th, ts)):
            raise LogFormatError(f"{where}: ODOM with a non-finite pose or stamp")
        odom.append((lineno, ts, (x, y, th)))
        return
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
    if not all(math.isfinite(v) for v in (x, y, th, ox, oy, oth, ts)):
        raise LogFormatError(f"{where}: FLASER with a non-finite pose or stamp")
    ranges[~np.isfinite(ranges) | (ranges >= max_range_m) | (ranges <= 0)] = np.nan
    scan: RangeScan = {
        "stamp_ns": round(ts * 1e9),
        "seq": len(scans) + 1,
        "frame_id": "front_laser",
        "angle_min": -fov / 2,
        "angle_increment": fov / (n - 1),
        "range_min_m": 0.0,
        "range_max_m": max_range_m,
        "ranges_m": ranges.astype(np.float32),
        "origin_forward_m": 0.0,
    }
    scans.append(_Scan(lineno, ts, scan, (x, y, th), (ox, oy, oth), len(odom)))


def coarse(stamps: list[float]) -> bool:
    """True when most consecutive scans share a stamp (time cannot order or pair them)."""
    if len(stamps) < 3:
        return False
    d = np.diff(np.asarray(stamps))
    return float(np.mean(d == 0)) >= COARSE_SHARED_FRAC


def continuous_odometry(
    odom: list[tuple[int, float, Pose]], reset_s: float
) -> tuple[list[tuple[float, Pose]], int, int]:
    """One odometry track (stamp s, pose) from ODOM samples in file order, chaining the frames
    that re-anchorings start; returns (track, reordered, frames)."""
    frames: list[tuple[Pose | None, list[tuple[float, Pose]]]] = [(None, [])]
    newest = -math.inf
    reordered = 0
    for _, ts, pose in odom:
        if ts < newest and (ts <= 0 or ts < newest - reset_s):  # re-anchoring: new frame
            frames.append((pose, []))
            continue
        if ts < newest:
            reordered += 1
        newest = max(newest, ts)
        frames[-1][1].append((ts, pose))
    track: list[tuple[float, Pose]] = []
    for anchor, samples in frames:
        samples.sort(key=lambda s: s[0])  # stable: the later line of a repeated stamp is last
        if anchor is not None and track:
            at = track[-1][1]
            samples_c = [(ts, carry(at, anchor, p)) for ts, p in samples]
        else:
            samples_c = samples
        for ts, p in samples_c:
            if track and ts == track[-1][0]:
                track[-1] = (ts, p)
            else:
                track.append((ts, p))
    return track, reordered, len(frames)


def read_carmen_log(
    path: str | os.PathLike[str],
    max_range_m: float = 8.0,
    fov: float = math.pi,
    odometry: str = "raw",
    max_gap_s: float = 0.25,
    reset_s: float = 1.0,
    skip_bad: bool = False,
) -> CarmenRead:
    """Scan events of a CARMEN log (plain or .gz) with motion from `odometry` ("raw": the ODOM
    lines; "flaser": the FLASER odom fields) and the FLASER pose as truth. A malformed ODOM or
    FLASER line raises LogFormatError, or with `skip_bad` is counted in `bad_lines` (the first
    errors go to `warnings`) and skipped."""
    if odometry not in ("raw", "flaser"):
        raise ValueError(f"odometry must be 'raw' or 'flaser', not {odometry!r}")
    path = Path(path)
    bad: list[str] | None = [] if skip_bad else None
    odom, scans = _parse(path, max_range_m, fov, bad)
    out = CarmenRead([], odometry, odom_lines=len(odom), scans_in=len(scans))
    if bad:
        out.bad_lines = len(bad)
        out.warnings.extend(bad[:BAD_LINES_SHOWN])
        if len(bad) > BAD_LINES_SHOWN:
            out.warnings.append(f"{path}: {len(bad) - BAD_LINES_SHOWN} more malformed lines")
    out.coarse_stamps = coarse([s.stamp for s in scans])
    if out.coarse_stamps:
        out.warnings.append(
            f"{path}: most consecutive scans share a timestamp: paired in file order, "
            "figures per scan, not per second"
        )
    if odometry == "flaser":
        out.events = [ScanEvent(s.stamp, s.scan, s.flaser_odom, s.truth) for s in scans]
        return out
    if not odom:
        raise LogFormatError(f"{path}: no ODOM line (use --odometry flaser for the FLASER fields)")
    if out.coarse_stamps:
        out.odom_frames = 1
        for s in scans:
            if s.odom_before == 0:
                out.scans_dropped += 1
                continue
            out.events.append(ScanEvent(s.stamp, s.scan, odom[s.odom_before - 1][2], s.truth))
        return out
    track, out.odom_reordered, out.odom_frames = continuous_odometry(odom, reset_s)
    buf = OdomBuffer(maxlen=max(2, len(track)))
    for ts, p in track:
        buf.add(round(ts * 1e9), p)
    gap = round(max_gap_s * 1e9)
    for s in sorted(scans, key=lambda s: s.stamp):
        pose = buf.at(s.scan["stamp_ns"], gap)
        if pose is None:
            out.scans_dropped += 1
            continue
        out.events.append(ScanEvent(s.stamp, s.scan, pose, s.truth))
    return out
