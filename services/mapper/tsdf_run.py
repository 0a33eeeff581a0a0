"""A recording's depth frames -> TSDF volume -> point cloud -> the map pipeline's map folder.

Poses for the frames (`--poses`), interpolated at each frame's stamp:
- `truth`: the simulator's `kinbot/sim/<robot>/truth`;
- `pose`: the localiser's converged `kinbot/<robot>/pose` estimates;
- `slam`: the mapper's SLAM run over the recording's `scan` + `odom` (the map frame is then the
  first scan's odometry pose).

The cloud goes through the map store's pipeline as a separate process (`python -m
services.map_store build`: a service imports only `common`), with up = +Z (the volume is in
the poses' frame, floor at z = 0) and the walls left where they are (`align_walls: 0`), so the
map shares the frame of the poses it was built from.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from common import codec, schemas
from common.errors import CodecError, ValidationError
from common.messages import DepthFrame
from common.odombuf import OdomBuffer, Pose
from common.recording import RecordingError, iter_recording
from common.scanlog import LogFormatError
from services.mapper.tsdf import TsdfConfig, TsdfMap

POSE_SOURCES = ("truth", "pose", "slam")
MAX_POSE_GAP_NS = 250_000_000  # a frame farther than this from any pose sample is skipped


@dataclass
class TsdfRun:
    tsdf: TsdfMap
    points: np.ndarray  # float64 [N, 3], map frame, m
    poses: str
    frames_bad: int = 0  # frames that failed validation (skipped)
    frames_no_pose: int = 0  # frames with no pose within MAX_POSE_GAP_NS
    warnings: list[str] = field(default_factory=list)
    runtime_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        ms = np.asarray(self.tsdf.stats.integrate_ms)
        return {
            "poses": self.poses,
            "frames": self.tsdf.stats.frames + self.frames_no_pose,
            "frames_bad": self.frames_bad,
            "frames_no_pose": self.frames_no_pose,
            "keyframes": self.tsdf.stats.keyframes,
            "keyframes_empty": self.tsdf.stats.empty,
            "blocks": self.tsdf.blocks(),
            "points": len(self.points),
            "integrate_ms_mean": round(float(ms.mean()), 2) if ms.size else None,
            "integrate_ms_p95": round(float(np.percentile(ms, 95)), 2) if ms.size else None,
            "extract_ms": round(self.tsdf.stats.extract_ms, 1),
            "runtime_s": round(self.runtime_s, 2),
        }


def _records(
    path: Path, keys: set[str], skip: Callable[[bytes], bool] | None = None
) -> Iterator[tuple[str, dict[str, Any]]]:
    """Decoded messages on `keys`, in log-time order, but those whose payload `skip` turns
    down before decoding; LogFormatError on a broken recording."""
    try:
        for rec in iter_recording(path):
            if rec.key not in keys or (skip is not None and skip(rec.payload)):
                continue
            try:
                yield rec.key, codec.decode(rec.payload)
            except CodecError as e:
                raise LogFormatError(
                    f"{path}: message on {rec.key} at log time {rec.log_time_ns} ns does not "
                    f"decode: {e}"
                ) from None
    except RecordingError as e:
        raise LogFormatError(str(e)) from None


def pose_track(path: Path, source: str, robot: str) -> OdomBuffer:
    """Every pose of `source` in the recording, by stamp."""
    if source == "slam":
        return _slam_track(path, robot)
    key = f"kinbot/sim/{robot}/truth" if source == "truth" else f"kinbot/{robot}/pose"
    stamps: list[int] = []
    poses: list[Pose] = []
    for _, msg in _records(path, {key}):
        if source == "pose" and not msg.get("converged", False):
            continue
        try:
            stamps.append(int(msg["stamp_ns"]))
            poses.append((float(msg["x"]), float(msg["y"]), float(msg["theta"])))
        except (KeyError, TypeError, ValueError) as e:
            raise LogFormatError(f"{path}: {key}: bad message field: {e!r}") from None
    if not stamps:
        what = "converged pose" if source == "pose" else "message"
        raise LogFormatError(f"{path}: no {what} on {key} (--poses {source})")
    return _buffer(np.asarray(stamps), poses)


def _buffer(stamps: np.ndarray, poses: list[Pose]) -> OdomBuffer:
    buf = OdomBuffer(maxlen=max(2, len(stamps)))
    for i in np.argsort(stamps, kind="stable"):
        buf.add(int(stamps[i]), poses[i])
    return buf


def _slam_track(path: Path, robot: str) -> OdomBuffer:
    from services.mapper.offline import read_log, run_slam

    run = run_slam(read_log(path, robot=robot).events)
    traj = run.trajectory  # t s, x, y, theta
    stamps = np.round(traj[:, 0] * 1e9).astype(np.int64)
    return _buffer(stamps, [(float(x), float(y), float(t)) for x, y, t in traj[:, 1:]])


def integrate_recording(
    path: str | Path, poses: str = "truth", robot: str = "r1", cfg: TsdfConfig | None = None
) -> TsdfRun:
    """The recording's `kinbot/<robot>/depth` frames integrated at the chosen poses."""
    if poses not in POSE_SOURCES:
        raise ValueError(f"poses must be one of {POSE_SOURCES}, got {poses!r}")
    path = Path(path)
    t0 = time.perf_counter()
    track = pose_track(path, poses, robot)
    tsdf = TsdfMap(cfg)
    run = TsdfRun(tsdf, np.zeros((0, 3)), poses)
    check = schemas.get("DepthFrame")
    key = f"kinbot/{robot}/depth"

    def skip(payload: bytes) -> bool:
        """A frame whose stamp has no pose, or whose pose is not a keyframe's, is not worth
        decoding (most of them: a keyframe every 0.1 m or 5 degrees)."""
        stamp = codec.peek_stamp_ns(payload)
        if stamp is None:
            return False  # decoded and validated, to be counted as it deserves
        pose = track.at(stamp, MAX_POSE_GAP_NS)
        if pose is None:
            run.frames_no_pose += 1
            return True
        if not tsdf.is_keyframe(pose):
            tsdf.stats.frames += 1
            return True
        return False

    for _, msg in _records(path, {key}, skip):
        try:
            frame = cast(DepthFrame, check.validate(msg))
        except ValidationError as e:
            run.frames_bad += 1
            if run.frames_bad == 1:
                run.warnings.append(f"{key}: a frame is not a valid DepthFrame ({e}); skipped")
            continue
        pose = track.at(int(frame["stamp_ns"]), MAX_POSE_GAP_NS)
        if pose is None:
            run.frames_no_pose += 1
            continue
        tsdf.add(frame, pose)
    if tsdf.stats.keyframes == 0:
        raise LogFormatError(
            f"{path}: no {key} frame with a {poses} pose within "
            f"{MAX_POSE_GAP_NS / 1e9} s ({run.frames_no_pose} frames without one)"
        )
    run.points = tsdf.points()
    run.runtime_s = time.perf_counter() - t0
    return run


def write_ply(path: Path, pts: np.ndarray) -> None:
    """Binary little-endian PLY of float32 x, y, z, written atomically, with the floor's
    gravity (-Z) in a header comment as the simulator's raw scans have it."""
    head = (
        "ply\nformat binary_little_endian 1.0\ncomment kinbot TSDF scan\n"
        f"comment gravity 0 0 -1\nelement vertex {len(pts)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(head.encode() + np.ascontiguousarray(pts, dtype="<f4").tobytes())
    os.replace(tmp, path)


def scan_path(out: Path) -> Path:
    """Where the extracted cloud of map folder `out` goes: beside it, as `make map` keeps the
    raw scan of maps/default in maps/default.scan.ply."""
    return out.with_name(f"{out.name}.scan.ply")


def build_map_folder(
    run: TsdfRun,
    out: Path,
    source: Path,
    force: bool = False,
    world_to_scan: np.ndarray | None = None,
    occupancy: Path | None = None,
) -> int:
    """The cloud into `scan_path(out)`, then the map pipeline on it into `out` (written whole
    or not at all) and the run's summary into `out/tsdf.json`. With truth poses the cloud is in
    the simulator's world frame, which its sidecar (`.scan.ply.json`, world -> scan = identity)
    says, as a raw scan's does; with other poses it has a sidecar only when the caller knows
    the poses' frame in the world (`world_to_scan`, 4 x 4). `occupancy` is a map.yaml in the
    poses' frame ray-cast from the same depth (the mapper's map of the run): the build carves
    the volume's obstacles with it and fuses the two (`services.map_store.rays`). Returns the
    build's exit code (its messages on stderr)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    scan = scan_path(out)
    write_ply(scan, run.points)
    side = scan.with_name(scan.name + ".json")
    if run.poses == "truth" or world_to_scan is not None:
        t = np.eye(4) if world_to_scan is None else np.asarray(world_to_scan, float)
        meta = {"gravity": [0.0, 0.0, -1.0], "transform": t.tolist()}
        tmp = side.with_name(side.name + ".tmp")
        tmp.write_text(json.dumps({**meta, "points": len(run.points), "source": str(source)}))
        os.replace(tmp, side)
    else:
        side.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="tsdf-") as tmp_dir:
        params = Path(tmp_dir) / "params.yaml"
        params.write_text("align_walls: 0\n")
        cmd = [sys.executable, "-m", "services.map_store", "build", str(scan), "--out", str(out)]
        cmd += ["--up=0,0,1", "--params", str(params), "--quiet"]
        cmd += ["--occupancy", str(occupancy)] if occupancy is not None else []
        done = subprocess.run(cmd + (["--force"] if force else []), check=False)
    if done.returncode != 0:
        return done.returncode
    meta = {"source": str(source), "tsdf": run.summary(), "params": asdict(run.tsdf.cfg)}
    meta["occupancy"] = None if occupancy is None else str(occupancy)
    (out / "tsdf.json").write_text(json.dumps(meta, indent=2))
    return 0
