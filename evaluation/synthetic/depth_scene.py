"""Exact depth frames of a flat floor and axis-aligned boxes (robot frame), for tests and the
benchmark: every pixel's depth is the nearest ray hit, so expected points are known exactly.
Optionally the floor is a plane off the calibration and the depth carries Kinect-like noise."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.messages import DepthFrame

Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # (min xyz, max xyz), m


def kinect_intrinsics(width: int = 640) -> dict[str, float]:
    """Kinect v1 depth intrinsics (fx = fy = 525 px at 640x480, scaled with the width)."""
    s = width / 640
    return {
        "width": width,
        "height": width * 3 // 4,
        "fx": 525.0 * s,
        "fy": 525.0 * s,
        "cx": (640 * s - 1) / 2,
        "cy": (480 * s - 1) / 2,
    }


def box_frame(
    boxes: Sequence[Box],
    width: int = 640,
    height_m: float = 0.25,
    forward_m: float = 0.0,
    pitch_rad: float = 0.0,
    stamp_ns: int = 1,
    seq: int = 0,
    min_range_m: float = 0.5,
    max_range_m: float = 5.5,
    floor: bool = True,
    floor_plane: tuple[float, float, float] = (0.0, 0.0, 0.0),
    noise_per_m2: float = 0.0,
    seed: int = 0,
) -> DepthFrame:
    """A DepthFrame of the boxes (in the robot frame) and the floor z = a x + b y + c
    (`floor_plane`, m; z = 0 is the calibrated floor the mount describes), with Gaussian depth
    noise of standard deviation `noise_per_m2` * depth^2 (m) drawn from `seed`."""
    k = kinect_intrinsics(width)
    w, h = int(k["width"]), int(k["height"])
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    a, b = (u - k["cx"]) / k["fx"], (v - k["cy"]) / k["fy"]
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    d = np.stack([cp - b * sp, -a, -sp - b * cp], axis=-1)  # robot-frame ray per metre of depth
    o = np.array([forward_m, 0.0, height_m])
    t = np.full((h, w), np.inf)
    if floor:
        with np.errstate(divide="ignore", invalid="ignore"):
            fa, fb, fc = floor_plane
            tf = (fa * forward_m + fc - height_m) / (d[..., 2] - fa * d[..., 0] - fb * d[..., 1])
        t = np.where(tf > 0, tf, t)
    for lo, hi in boxes:
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (np.asarray(lo) - o) / d
            t2 = (np.asarray(hi) - o) / d
        tn = np.nanmax(np.minimum(t1, t2), axis=-1)
        tx = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (tn <= tx) & (tx > 0) & np.isfinite(tn)
        t = np.where(hit & (tn < t), np.maximum(tn, 0.0), t)
    if noise_per_m2 > 0:
        rng = np.random.default_rng(seed)
        t = t + rng.standard_normal(t.shape) * noise_per_m2 * np.square(
            np.where(np.isfinite(t), t, 0)
        )
    ok = np.isfinite(t) & (t >= min_range_m) & (t <= max_range_m)
    depth = np.where(ok, np.rint(np.where(ok, t, 0) * 1000.0), 0).astype(np.uint16)
    return {
        "stamp_ns": int(stamp_ns),
        "seq": int(seq),
        "frame_id": "camera_depth",
        "width": w,
        "height": h,
        "fx": k["fx"],
        "fy": k["fy"],
        "cx": k["cx"],
        "cy": k["cy"],
        "depth_mm": depth,
        "min_range_m": min_range_m,
        "max_range_m": max_range_m,
        "mount": {"height_m": height_m, "forward_m": forward_m, "pitch_rad": pitch_rad},
    }
