"""Scores of a mission, read from its MCAP recording (no bus, no live state).

Everything a scenario test or the demo asserts comes from here, so a run can be re-scored
from its file alone.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from common import codec, messages
from common.geometry import wrap_angle
from common.recording import iter_recording, log


@dataclass
class Recording:
    """The decoded messages of one robot's run, by kind, each with its log time (s). They were
    recorded as published, so each is valid against its schema."""

    truth: list[tuple[float, messages.Truth]] = field(default_factory=list)
    pose: list[tuple[float, messages.PoseEstimate]] = field(default_factory=list)
    nav: list[tuple[float, messages.NavState]] = field(default_factory=list)
    path: list[tuple[float, messages.Path]] = field(default_factory=list)
    goal: list[tuple[float, messages.Goal]] = field(default_factory=list)
    obstacle: list[tuple[float, messages.ObstacleEvent]] = field(default_factory=list)
    motor: list[tuple[float, messages.MotorState]] = field(default_factory=list)
    cmd: list[tuple[float, messages.MotionCommand]] = field(default_factory=list)
    collision: list[tuple[float, messages.Collision]] = field(default_factory=list)
    version: list[tuple[float, messages.MapVersion]] = field(default_factory=list)
    # when depth frames came, as the times of their scans: depth capture sends one for every
    # frame, and the recording keeps every scan (it keeps depth images at 10 Hz)
    scans: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # parts not read to their end, one line each


SUFFIXES = {
    "nav/state": "nav",
    "pose": "pose",
    "path": "path",
    "goal": "goal",
    "obstacle": "obstacle",
    "motor/state": "motor",
    "motor/cmd": "cmd",
}


def load(path: Path, robot: str = "r1") -> Recording:
    """The run in `path` and its later parts; an unfinished part counts up to its last complete
    chunk and is named in `notes` (and logged once). Raises RecordingError if nothing is
    readable."""
    rec = Recording()

    def note(line: str) -> None:
        rec.notes.append(line)
        log.warning("%s", line)

    for m in iter_recording(path, on_note=note):
        t = m.log_time_ns / 1e9
        key = m.key
        if key == f"kinbot/{robot}/scan":
            rec.scans.append(t)  # only the times are needed for scoring
            continue
        if key.startswith(f"kinbot/sim/{robot}/"):
            kind = key.rsplit("/", 1)[1]
            if kind in ("truth", "collision"):
                getattr(rec, kind).append((t, codec.decode(m.payload)))
            continue
        if key.endswith("/map/version") and key.startswith("kinbot/site/"):
            rec.version.append((t, cast(messages.MapVersion, codec.decode(m.payload))))
            continue
        prefix = f"kinbot/{robot}/"
        if key.startswith(prefix) and key[len(prefix) :] in SUFFIXES:
            getattr(rec, SUFFIXES[key[len(prefix) :]]).append((t, codec.decode(m.payload)))
    return rec


@dataclass
class MissionScore:
    outcome: str  # arrived | failed | timeout | no goal
    reason: str
    time_s: float
    path_length_m: float
    distance_m: float
    final_error_m: float
    stops: int
    replans: int
    map_versions: int
    collisions: int  # the robot touched something (an actor that walked into it not counted)
    loc_rms_m: float
    loc_rms_deg: float
    loc_samples: int
    stop_points: list[tuple[float, float]]
    # last depth frame -> robot still (s), when the depth stream stopped before the end
    stop_after_depth_loss_s: float | None = None
    walked_into: int = 0  # events (one a second) of actors walking into a still robot

    def ok(self) -> bool:
        return self.outcome == "arrived" and self.collisions == 0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def walked_into(rec: Recording) -> int:
    """Collision events of an actor walking into the robot (`by_actor`)."""
    return sum(1 for _, c in rec.collision if c.get("by_actor", False))


def truth_at(truth: list[tuple[float, messages.Truth]], t: float) -> messages.Truth | None:
    """The truth sample nearest in log time to t."""
    if not truth:
        return None
    ts = [s for s, _ in truth]
    i = min(max(bisect_left(ts, t), 0), len(ts) - 1)
    if i > 0 and abs(ts[i - 1] - t) < abs(ts[i] - t):
        i -= 1
    return truth[i][1]


def score(rec: Recording) -> MissionScore:
    by_actor = walked_into(rec)
    if not rec.goal:
        return MissionScore(
            "no goal",
            "no goal was sent",
            0,
            0,
            0,
            math.nan,
            0,
            0,
            0,
            len(rec.collision) - by_actor,
            math.nan,
            math.nan,
            0,
            [],
            walked_into=by_actor,
        )
    t_goal, goal = rec.goal[-1]
    end = [(t, n) for t, n in rec.nav if t >= t_goal and n["state"] in ("arrived", "failed")]
    outcome, reason, t_end = (
        "timeout",
        "no arrival before the run ended",
        (rec.truth[-1][0] if rec.truth else t_goal),
    )
    if end:
        t_end, n = end[0]
        outcome, reason = n["state"], n.get("reason", "")
    during = [(t, s) for t, s in rec.truth if t_goal <= t <= t_end + 1.0]
    xy = np.array([[s["x"], s["y"]] for _, s in during]) if during else np.zeros((0, 2))
    distance = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    final = during[-1][1] if during else None
    err = math.hypot(final["x"] - goal["x"], final["y"] - goal["y"]) if final else math.nan
    ok_paths = [p for t, p in rec.path if t >= t_goal and p["status"] == "OK"]
    stops, points, prev = 0, [], ""
    for t, m in rec.motor:
        if t >= t_goal and m["state"] == "paused" and prev != "paused":
            stops += 1
            s = truth_at(rec.truth, t)
            if s:
                points.append((s["x"], s["y"]))
        prev = m["state"]
    errs = []
    for t, p in rec.pose:
        if p["converged"] and t_goal <= t <= t_end:
            s = truth_at(rec.truth, t)
            if s is not None:
                errs.append(
                    (
                        math.hypot(p["x"] - s["x"], p["y"] - s["y"]),
                        math.degrees(abs(wrap_angle(p["theta"] - s["theta"]))),
                    )
                )
    e = np.array(errs) if errs else np.full((1, 2), math.nan)
    versions = max((v["version"] for _, v in rec.version), default=0)
    return MissionScore(
        stop_after_depth_loss_s=_stop_after_depth_loss(rec, t_goal, t_end),
        outcome=outcome,
        reason=reason,
        time_s=t_end - t_goal,
        path_length_m=ok_paths[0]["length_m"] if ok_paths else 0.0,
        distance_m=distance,
        final_error_m=err,
        stops=stops,
        replans=max(0, len(ok_paths) - 1),
        map_versions=versions,
        collisions=len(rec.collision) - by_actor,
        walked_into=by_actor,
        loc_rms_m=float(np.sqrt(np.mean(e[:, 0] ** 2))),
        loc_rms_deg=float(np.sqrt(np.mean(e[:, 1] ** 2))),
        loc_samples=len(errs),
        stop_points=points,
    )


LOSS_S = 0.5  # no depth frame this long is a loss (the obstacle watch's own staleness bound)


def _stop_after_depth_loss(rec: Recording, t_goal: float, t_end: float) -> float | None:
    """Seconds from the last depth frame before the first loss of depth (no frame for more than
    LOSS_S after the goal, or the stream's end) to the robot's last movement (truth) before frames
    came back."""
    if not rec.scans or not rec.truth:
        return None
    frames = [t for t in rec.scans if t >= t_goal]
    ends = [*frames[1:], rec.truth[-1][0]]
    lost = next(
        ((t, t_back) for t, t_back in zip(frames, ends, strict=True) if t_back - t > LOSS_S), None
    )
    if lost is None:
        return None
    t_lost, t_back = lost
    last_move = t_lost
    prev = truth_at(rec.truth, t_lost)
    for t, s in rec.truth:
        if t <= t_lost:
            continue
        if t >= t_back:
            break
        if prev is not None and math.hypot(s["x"] - prev["x"], s["y"] - prev["y"]) > 1e-3:
            last_move = t
        prev = s
    return last_move - t_lost
