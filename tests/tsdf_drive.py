"""A recorded drive of the simulator's virtual Kinect through the default world: the corridor,
door A, and round room A's table, with three full turns on the way (the TSDF test and bench)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from common import codec
from common.recording import KeyWriter
from evaluation.slam.simlog import OdomNoise, odometry_step, route_poses
from services.depth_capture.laser import depth_to_scan
from services.sim.kinect import Intrinsics, VirtualKinect
from services.sim.world import load_world

T0_NS = 1_700_000_000_000_000_000
ROBOT = "r3"
# the corridor of the default world, then through door A into room A and round its table
ROUTE = [(1.0, 0.8), (2.0, 0.8), (2.0, 2.6), (3.4, 2.6), (3.4, 3.6), (0.6, 3.6), (0.6, 2.4)]
SPINS = {0: 2 * math.pi, 2: 2 * math.pi, 4: 2 * math.pi}  # full turns at these route points


def drive() -> np.ndarray:
    """Robot poses every 2 cm along ROUTE, turning in place at the corners (10 degree steps)
    and in the full turns of SPINS (3 degree steps): a frame at 30 Hz and 0.6 m/s."""
    out: list[np.ndarray] = []
    for i in range(len(ROUTE) - 1):
        seg = route_poses(ROUTE[i : i + 2], 0.02)
        if i in SPINS:
            th0 = seg[0, 2]
            n = round(SPINS[i] / math.radians(3))
            x, y = ROUTE[i]
            out.append(np.array([(x, y, th0 + k * SPINS[i] / n) for k in range(n)]))
        out.append(seg[:-1])
    return np.vstack(out)


def drifting_odometry(poses: np.ndarray, seed: int = 0) -> np.ndarray:
    """Odometry poses along `poses`, starting at the first, drifting as `OdomNoise` says."""
    rng = np.random.default_rng(seed)
    odom = [(float(poses[0, 0]), float(poses[0, 1]), float(poses[0, 2]))]
    for a, b in itertools.pairwise(poses):
        odom.append(odometry_step(odom[-1], a, b, OdomNoise(), rng))
    return np.array(odom)


def record(
    path: Path, poses: np.ndarray, robot: str = ROBOT, width: int = 320, scans: bool = False
) -> Path:
    """Depth (320 x 240 unless `width` says otherwise) and truth for every pose, 1/30 s apart,
    as the recorder writes them (one channel a key, log time = receive time after the stamp);
    with `scans`, also drifting odometry at 30 Hz and the depth's virtual laser at 10 Hz."""
    kinect = VirtualKinect(load_world("default"), Intrinsics.kinect(width), seed=4)
    odom = drifting_odometry(poses)
    with open(path, "wb") as f:
        w = KeyWriter(f)
        for k, (x, y, th) in enumerate(poses):
            stamp = T0_NS + k * 33_333_333
            truth = {"stamp_ns": stamp, "x": float(x), "y": float(y), "theta": float(th)}
            w.add(f"kinbot/sim/{robot}/truth", codec.encode(truth), stamp + 1_000_000)
            frame: dict[str, Any] = dict(kinect.render(x, y, th, stamp_ns=stamp, seq=k))
            w.add(f"kinbot/{robot}/depth", codec.encode(frame), stamp + 2_000_000)
            if not scans:
                continue
            ox, oy, oth = (float(v) for v in odom[k])
            o = {"stamp_ns": stamp, "seq": k, "x": ox, "y": oy, "theta": oth}
            o |= {"left_m": 0.0, "right_m": 0.0, "moving": True}
            w.add(f"kinbot/{robot}/odom", codec.encode(o), stamp + 1_000_000)
            if k % 3 == 0:
                scan = dict(depth_to_scan(kinect.frame(frame["depth_mm"], stamp, k)))
                w.add(f"kinbot/{robot}/scan", codec.encode(scan), stamp + 3_000_000)
        w.finish()
    return path
