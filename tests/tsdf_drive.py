"""A recorded drive of the simulator's virtual Kinect through the default world: the corridor,
door A, and round room A's table, with three full turns on the way; and the score of a map made
of it against the world's ground truth over the part the camera saw (the TSDF test and bench)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from common import codec
from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from common.recording import KeyWriter
from evaluation.slam.simlog import OdomNoise, odometry_step, route_poses
from evaluation.synthetic.site_map import Score, score_map
from services.depth_capture.laser import depth_to_scan
from services.map_store.mapfolder import load_map_folder
from services.sim.kinect import Intrinsics, VirtualKinect
from services.sim.world import ground_truth_map, load_world, obstacle_map
from tests.support import PY, Proc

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


FOV_RAD = math.radians(57.0)
# a level camera 0.25 m up sees the floor from 0.63 m; the virtual Kinect drops pixels seen
# from 72 to 84 degrees off their normal, so floor returns thin out from 0.77 m (30 % kept at
# 1.5 m, none beyond 2.4 m): the floor counts as seen up to 1.5 m
FLOOR_FROM_M, RANGE_M = 0.65, 1.5


def seen_navigable(physical: GridMap, truth: GridMap, poses: np.ndarray) -> np.ndarray:
    """bool mask over the truth's cells: navigable in truth, and the robot's whole disk around
    it on seen floor (what a map made of these frames can at best call navigable). Seen: in
    some pose's horizontal field of view, FLOOR_FROM_M to RANGE_M away, before the first
    obstacle along the ray."""
    seen = np.zeros(physical.shape, bool)
    res = physical.resolution_m
    steps = np.arange(FLOOR_FROM_M, RANGE_M, res / 2)
    for x, y, th in poses[::3]:
        for a in np.linspace(-FOV_RAD / 2, FOV_RAD / 2, 60):
            for r in steps:
                ix = int((x + r * math.cos(th + a) - physical.origin_xy_m[0]) / res)
                iy = int((y + r * math.sin(th + a) - physical.origin_xy_m[1]) / res)
                if physical.occ[iy, ix] != FREE:
                    break
                seen[iy, ix] = True
    known = GridMap(np.where(seen, FREE, UNKNOWN).astype(np.int8), res, physical.origin_xy_m)
    return np.asarray(known.navigable(0.27)) & (truth.occ == FREE)


def score(out: Path, poses: np.ndarray) -> Score:
    """The map folder's navigable layer against the world's over the part the camera saw."""
    m = load_map_folder(out)
    world = load_world("default")
    truth = ground_truth_map(world, 0.05, 0.27)  # FREE = reachable robot centres
    physical = obstacle_map(world, 0.05)  # OCCUPIED = something below 0.33 m
    assert truth.shape == physical.shape and truth.origin_xy_m == physical.origin_xy_m
    # the map is in the poses' frame: the pipeline only levels the floor (align_walls off)
    world_to_map = np.array(m.meta["transform"])
    assert np.allclose(world_to_map[:3, :3], np.eye(3), atol=0.01), world_to_map
    s = score_map(
        m.grid,
        truth,
        world_to_map,
        0.27,
        truth_navigable=seen_navigable(physical, truth, poses),
        truth_obstacles=physical.occ == OCCUPIED,
    )
    print(f"{out}: navigable IoU over the seen part: {s}")
    return s


def run_tsdf(log: Path, *args: str) -> tuple[int, str]:
    """`python -m services.mapper tsdf ARGS` to the end; (exit code, its output)."""
    p = Proc([PY, "-m", "services.mapper", "tsdf", *args], log)
    try:
        code = p.p.wait()
    finally:
        p.stop()
    return code, p.output()
