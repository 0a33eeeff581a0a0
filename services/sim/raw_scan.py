"""Raw 3D scan of a world, as Skanect / ReconstructMe produce it: the map pipeline's input.

A walk through all reachable space (the world's `scan_path`, or a lattice of stops over the
reachable floor visited nearest-first); at each stop the hand-held Kinect sweeps around at
varying height and downward pitch; every frame is rendered with the Kinect error model, back
projected and merged. Stray outliers (flying pixels along rays, and points floating anywhere in
the site) are added; density is uneven (more points near the walk). The whole cloud is then
moved by a random rigid transform, so the floor is not on XY, and subsampled to exactly N points.

The gravity direction in the scan frame (unit vector pointing down, as the Kinect accelerometer
reports it, with a small error) is written into the PLY header as `comment gravity X Y Z` and,
with the world->scan transform, into the sidecar `FILE.ply.json`.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from services.sim.kinect import Intrinsics, Mount, NoiseModel, VirtualKinect, camera_to_world
from services.sim.world import World, obstacle_map
from services.sim.world_geometry import rotate_rows


@dataclass(frozen=True)
class RawScanConfig:
    n_points: int = 3_000_000
    seed: int = 0
    width: int = 320  # render resolution of each view (640, 320 or 160)
    stop_spacing_m: float = 0.9  # lattice spacing of the walk's stops
    views_per_stop: int = 8  # yaw sweep at each stop
    height_range_m: tuple[float, float] = (0.5, 1.4)  # hand-held camera height
    pitch_range_deg: tuple[float, float] = (12.0, 45.0)  # looking down
    # half flying pixels, half floating anywhere; 0.1 % leaves ~1.5 % isolated points after the
    # thesis' 0.035 m voxel grid, as the thesis' radius filter found (2777 of 179,503)
    outlier_fraction: float = 0.001
    gravity_noise_deg: float = 0.5  # accelerometer error
    # reconstruction tools fuse only nearby depth (noise grows with z^2); farther returns
    # are dropped
    max_depth_m: float = 3.5
    translation_range_m: float = 5.0
    min_tilt_deg: float = 20.0  # the floor normal is at least this far from every scan axis


@dataclass
class RawScan:
    points: np.ndarray  # float32 [N, 3], scan frame
    gravity: np.ndarray  # unit vector (down) in the scan frame
    world_to_scan: np.ndarray  # 4x4
    stats: dict[str, Any] = field(default_factory=dict)


def plan_stops(world: World, spacing_m: float, clearance_m: float = 0.35) -> np.ndarray:
    """Stops [K, 2] of a walk over all reachable floor, in visiting order."""
    if world.scan_path is not None:
        path = world.scan_path
        walk = [path[0]]
        for a, b in itertools.pairwise(path):
            n = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing_m))
            walk += [a + (b - a) * (i / n) for i in range(1, n + 1)]
        return np.asarray(walk)
    res = 0.1
    grid = obstacle_map(world, res)
    nav = grid.navigable(clearance_m)
    labels, _ = ndimage.label(nav, structure=np.ones((3, 3), bool))
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    reach = labels == int(np.argmax(sizes))
    step = max(1, round(spacing_m / res))
    stops: list[tuple[float, float]] = []
    h, w = reach.shape
    for iy in range(step // 2, h, step):
        for ix in range(step // 2, w, step):
            # the lattice point, or the nearest reachable cell within half a step
            win = reach[
                max(0, iy - step // 2) : iy + step // 2 + 1,
                max(0, ix - step // 2) : ix + step // 2 + 1,
            ]
            if reach[iy, ix]:
                stops.append(grid.cell_to_world(ix, iy))
            elif win.any():
                jy, jx = np.argwhere(win)[0]
                stops.append(
                    grid.cell_to_world(max(0, ix - step // 2) + jx, max(0, iy - step // 2) + jy)
                )
    if not stops:
        raise ValueError(f"world {world.name}: no reachable floor to walk for the scan")
    pts = np.asarray(stops)
    start = np.asarray(world.start_pose[:2]) if world.start_pose else pts[0]
    order: list[int] = []
    left = list(range(len(pts)))
    cur = start
    while left:
        d = np.hypot(*(pts[left] - cur).T)
        k = left.pop(int(np.argmin(d)))
        order.append(k)
        cur = pts[k]
    return pts[order]


def random_world_to_scan(rng: np.random.Generator, cfg: RawScanConfig) -> np.ndarray:
    """A random rigid transform whose image of the world z axis is tilted from every axis."""
    for _ in range(1000):
        rot = Rotation.random(random_state=rng).as_matrix()
        up = rot[:, 2]
        if np.degrees(np.arccos(np.abs(up).max())) >= cfg.min_tilt_deg:
            break
    tf = np.eye(4)
    tf[:3, :3] = rot
    tf[:3, 3] = rng.uniform(-cfg.translation_range_m, cfg.translation_range_m, 3)
    return tf


def generate_raw_scan(
    world: World,
    cfg: RawScanConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RawScan:
    """Render, merge, add outliers, transform and subsample to exactly `cfg.n_points`."""
    cfg = cfg or RawScanConfig()
    if cfg.n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {cfg.n_points}")
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    intr = Intrinsics.kinect(cfg.width)
    kinect = VirtualKinect(world, intr, Mount(), NoiseModel(), seed=cfg.seed, with_actors=False)
    stops = plan_stops(world, cfg.stop_spacing_m)
    n_views = len(stops) * cfg.views_per_stop
    max_depth_mm = 1000.0 * cfg.max_depth_m
    n_out = round(cfg.outlier_fraction * cfg.n_points)
    n_surface = cfg.n_points - n_out
    # keep a fraction of each frame so the merged pool is ~1.5x what we need
    expect_valid = 0.7 * intr.width * intr.height
    keep_p = min(1.0, 1.5 * n_surface / max(1.0, n_views * expect_valid))
    u, v = np.meshgrid(
        np.arange(intr.width, dtype=np.float32), np.arange(intr.height, dtype=np.float32)
    )
    a = ((u - intr.cx) / intr.fx).ravel()
    b = ((v - intr.cy) / intr.fy).ravel()
    pool: list[np.ndarray] = []
    n_pool = 0
    views = []
    for x, y in stops:
        yaw0 = rng.uniform(0, 2 * math.pi)
        views += [
            (x, y, yaw0 + 2 * math.pi * k / cfg.views_per_stop + rng.normal(0, 0.1))
            for k in range(cfg.views_per_stop)
        ]
    extra = 0
    i = 0
    while i < len(views) or n_pool < n_surface:
        if i < len(views):
            x, y, yaw = views[i]
        else:  # not enough points yet: more views from random stops
            x, y = stops[rng.integers(len(stops))]
            yaw = rng.uniform(0, 2 * math.pi)
            extra += 1
            if extra > 20 * max(1, n_views):
                raise RuntimeError(f"world {world.name}: the scan yields too few points")
        mount = Mount(
            rng.uniform(*cfg.height_range_m), 0.0, math.radians(rng.uniform(*cfg.pitch_range_deg))
        )
        pose = camera_to_world(float(x), float(y), float(yaw), mount)
        depth = kinect.render_pose(pose, None).ravel()
        idx = np.flatnonzero((depth > 0) & (depth <= max_depth_mm))
        if keep_p < 1.0:
            idx = idx[rng.random(idx.size) < keep_p]
        z = depth[idx].astype(np.float32) * np.float32(0.001)
        pc = np.stack([a[idx] * z, b[idx] * z, z], axis=1)
        # flying pixels: a few returns land somewhere along the ray between edges
        fly = rng.random(idx.size) < cfg.outlier_fraction / 2
        if fly.any():
            pc[fly] *= rng.uniform(0.7, 1.3, (int(fly.sum()), 1)).astype(np.float32)
        pw = np.empty_like(pc)
        rotate_rows(pc, pose[:3, :3].astype(np.float32), pw)
        pw += pose[:3, 3].astype(np.float32)
        pool.append(pw)
        n_pool += len(pw)
        i += 1
        if progress is not None:
            progress(i, len(views))
    cloud = np.concatenate(pool)
    pick = rng.choice(len(cloud), size=n_surface, replace=len(cloud) < n_surface)
    cloud = cloud[pick]
    xmin, ymin, xmax, ymax = world.bounds()
    top = world.ceiling_height or max((s.z1 for s in world.solids), default=2.5)
    floating = np.column_stack(
        [
            rng.uniform(xmin, xmax, n_out),
            rng.uniform(ymin, ymax, n_out),
            rng.uniform(0.0, top, n_out),
        ]
    ).astype(np.float32)
    cloud = np.concatenate([cloud, floating])
    cloud = cloud[rng.permutation(len(cloud))]
    tf = random_world_to_scan(rng, cfg)
    pts = np.empty_like(cloud)
    rotate_rows(cloud, tf[:3, :3].astype(np.float32), pts)
    pts += tf[:3, 3].astype(np.float32)
    g_world = Rotation.from_rotvec(
        rng.normal(0, math.radians(cfg.gravity_noise_deg) / math.sqrt(2), 3) * np.array([1, 1, 0])
    ).apply([0.0, 0.0, -1.0])
    gravity = tf[:3, :3] @ g_world
    gravity /= np.linalg.norm(gravity)
    stats = {
        "world": world.name,
        "stops": len(stops),
        "views": i,
        "pool_points": int(n_pool),
        "outliers": n_out,
        "seed": cfg.seed,
        "seconds": time.perf_counter() - t_start,
    }
    return RawScan(pts, gravity, tf, stats)


def write_raw_scan(scan: RawScan, path: str | os.PathLike[str]) -> Path:
    """Binary little-endian PLY (float x, y, z) with `comment gravity X Y Z`, plus
    `PATH.json` holding gravity and the world->scan transform. Both written atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    g = scan.gravity
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment kinbot raw scan of world {scan.stats.get('world', '?')}\n"
        f"comment gravity {g[0]:.9f} {g[1]:.9f} {g[2]:.9f}\n"
        f"element vertex {len(scan.points)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.ascontiguousarray(scan.points, dtype="<f4").tobytes())
    os.replace(tmp, path)
    side = Path(str(path) + ".json")
    meta = {
        "gravity": [float(v) for v in g],
        "transform": scan.world_to_scan.tolist(),
        "points": len(scan.points),
        **{k: v for k, v in scan.stats.items()},
    }
    tmp = side.with_name(side.name + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2))
    os.replace(tmp, side)
    return path


def read_raw_scan(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """(points float32 [N, 3], gravity or None) from a PLY written by `write_raw_scan` (or any
    binary little-endian float x y z PLY with a `comment gravity` line)."""
    path = Path(path)
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError(f"{path}: not a PLY file")
        n = None
        gravity = None
        props: list[str] = []
        fmt = ""
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: PLY header has no end_header")
            parts = line.decode("ascii", "replace").split()
            if not parts:
                continue
            if parts[0] == "end_header":
                break
            if parts[0] == "format":
                fmt = parts[1]
            elif parts[:2] == ["comment", "gravity"]:
                gravity = np.array([float(p) for p in parts[2:5]])
            elif parts[:2] == ["element", "vertex"]:
                n = int(parts[2])
            elif parts[0] == "property":
                props.append(" ".join(parts[1:]))
        if fmt != "binary_little_endian" or props != ["float x", "float y", "float z"] or n is None:
            raise ValueError(
                f"{path}: expected binary_little_endian float x y z vertices, got "
                f"format {fmt!r} properties {props}"
            )
        data = np.frombuffer(f.read(12 * n), dtype="<f4")
    if data.size != 3 * n:
        raise ValueError(f"{path}: truncated: {data.size // 3} of {n} vertices")
    return data.reshape(n, 3).astype(np.float32), gravity
