"""One depth image from a file: a 16-bit PNG, an organised PCD, or a DepthFrame in an MCAP
recording. Every failure is a `DepthFileError` whose message names the file and the problem."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


class DepthFileError(ValueError):
    pass


@dataclass
class Depth:
    depth_mm: np.ndarray  # uint16 [height, width], 0 = no return
    intrinsics: tuple[float, float, float, float] | None = None  # fx, fy, cx, cy (px) if known
    frame: dict[str, Any] | None = None  # the DepthFrame it came from (MCAP)


def to_mm(values: np.ndarray, scale_m: float) -> np.ndarray:
    """uint16 millimetres of depth values in units of `scale_m` metres (0 and non-finite:
    no return; beyond 65.535 m: no return)."""
    m = np.asarray(values, dtype=np.float64) * scale_m
    ok = np.isfinite(m) & (m > 0) & (m < 65.535)
    return np.where(ok, np.rint(np.where(ok, m, 0.0) * 1000.0), 0).astype(np.uint16)


def read_png(path: Path, scale_m: float = 0.001) -> Depth:
    import cv2

    if not path.is_file():
        raise DepthFileError(f"{path}: no such file")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DepthFileError(f"{path}: not a readable image")
    if img.dtype != np.uint16 or img.ndim != 2:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise DepthFileError(
            f"{path}: a depth image must be 16-bit, one channel; got {img.dtype}, {chans} channels"
        )
    return Depth(img if scale_m == 0.001 else to_mm(img, scale_m))


def read_pcd(path: Path) -> Depth:
    """The z of an organised PCD (camera frame, m) as depth, and the intrinsics the points
    imply (x / z and y / z are linear in the pixel column and row)."""
    from services.map_store.cloud_header import HeaderError, check_body, parse_pcd

    if not path.is_file():
        raise DepthFileError(f"{path}: no such file")
    try:
        lay = parse_pcd(path)
        check_body(path, lay)
    except (HeaderError, OSError) as e:
        raise DepthFileError(f"{path}: {e}") from None
    fields = {p[0]: p[1:] for p in (line.split() for line in lay.header) if p}
    try:
        width, height = int(fields["WIDTH"][0]), int(fields["HEIGHT"][0])
    except (KeyError, IndexError, ValueError):
        raise DepthFileError(f"{path}: no WIDTH / HEIGHT in the header") from None
    if height < 2 or width * height != lay.n_points:
        raise DepthFileError(f"{path}: not an organised cloud (WIDTH {width}, HEIGHT {height})")
    if not {"x", "y", "z"} <= set(fields.get("FIELDS", [])):
        raise DepthFileError(f"{path}: the points have no x y z fields")
    from common.o3d import o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pc = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pc.points, dtype=np.float64)
    if pts.shape != (width * height, 3):
        raise DepthFileError(f"{path}: {len(pts)} points read, {width * height} declared")
    ok = np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)
    if ok.sum() < 100:
        raise DepthFileError(f"{path}: only {int(ok.sum())} points with a depth")
    v, u = np.divmod(np.flatnonzero(ok), width)
    x, y, z = pts[ok].T
    fx, cx = np.linalg.lstsq(np.stack([x / z, np.ones_like(z)], 1), u, rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.stack([y / z, np.ones_like(z)], 1), v, rcond=None)[0]
    depth = to_mm(np.where(ok, pts[:, 2], 0.0), 1.0).reshape(height, width)
    return Depth(depth, (float(fx), float(fy), float(cx), float(cy)))


def read_mcap(path: Path, at_s: float, robot: str = "") -> Depth:
    """The first DepthFrame on `kinbot/<robot>/depth` (any robot when "") logged `at_s`
    seconds or more after the recording's first message."""
    from common import codec
    from common.recording import RecordingError, iter_recording

    first: int | None = None
    notes: list[str] = []
    try:
        for rec in iter_recording(path, on_note=notes.append):
            first = rec.log_time_ns if first is None else first
            parts = rec.key.split("/")
            if len(parts) != 3 or parts[0] != "kinbot" or parts[2] != "depth":
                continue
            if (robot and parts[1] != robot) or rec.log_time_ns < first + at_s * 1e9:
                continue
            try:
                frame = codec.decode(rec.payload)
                depth = np.asarray(frame["depth_mm"])
            except Exception as e:  # noqa: BLE001 - any bad payload is a bad input
                raise DepthFileError(f"{path}: {rec.key}: not a DepthFrame: {e}") from None
            if depth.dtype != np.uint16 or depth.shape != (frame["height"], frame["width"]):
                raise DepthFileError(f"{path}: {rec.key}: depth_mm is not [height, width] uint16")
            k = (float(frame["fx"]), float(frame["fy"]), float(frame["cx"]), float(frame["cy"]))
            return Depth(depth, k, frame)
    except RecordingError as e:
        raise DepthFileError(str(e)) from None
    want = f"kinbot/{robot or '*'}/depth"
    raise DepthFileError(f"{path}: no DepthFrame on {want} at or after {at_s:g} s")
