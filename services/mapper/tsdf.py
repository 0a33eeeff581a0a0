"""Depth frames at known robot poses -> an Open3D TSDF volume -> a point cloud of the site.

Frames: the map frame has z up from the floor; a robot pose is (x, y, theta) in it (m, rad);
the camera sits on the robot as the DepthFrame's `mount` says (`forward_m` ahead of the
rotation centre, `height_m` above the floor, pitched down by `pitch_rad`), optical axes
x right, y down, z forward. Depth is uint16 mm, 0 = no return.

The volume is Open3D's tensor `VoxelBlockGrid` on the CPU (tsdf + weight per voxel, blocks
allocated only around the surfaces a frame sees). Only keyframes are integrated (every
`keyframe_dist_m` or `keyframe_rot_rad` of motion): consecutive frames at 30 Hz see the same
surfaces and would cost integration time without adding coverage.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from common.camera import camera_of, camera_pose
from common.geometry import wrap_angle
from common.messages import DepthFrame
from common.o3d import o3d

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class TsdfConfig:
    """Kinect v1 at 0.5-4 m: depth noise ~1.6e-3 z^2 (2.6 cm sd at 4 m), a disparity step of
    ~4.6 cm there. Voxels of 3 cm: the map pipeline's first step is a 3.5 cm voxel grid, so
    finer ones would be thrown away. Truncation 8 voxels (24 cm): the distance Open3D stores is
    along the view ray, and a camera 0.25 m above the floor sees it at a grazing angle, so the
    voxel half a cell below the floor lies 0.015 m * z / 0.25 m behind it along the ray. On a
    synthetic 320 x 240 view the floor vanished beyond 1.9 m with a 12 cm band and reaches
    3.3 m with 24 cm (36 cm: 3.9 m, but thin things seen from two sides start to merge); the
    floor farther off is filled in as the robot drives on."""

    voxel_m: float = 0.03
    trunc_voxels: float = 8.0  # truncation distance, in voxels
    block_resolution: int = 8  # voxels along a block's edge (8^3 voxels, 4 KB a block)
    # initial hash capacity, blocks: preallocated (20,000 took 78 MB), grown when needed
    block_count: int = 4_000
    min_depth_m: float = 0.5  # nearer returns are dropped (the Kinect's blind zone)
    max_depth_m: float = 4.0  # farther ones too: noise grows with z^2
    # the floor, seen at a grazing angle, returns only a share of its pixels beyond ~1 m: on a
    # simulated drive round a room (a frame every 5 cm / 10 deg), keyframes every 0.1 m / 5 deg
    # took the navigable IoU from 0.72 (0.2 m / 10 deg) to 0.84, every frame gave 0.86
    keyframe_dist_m: float = 0.1
    keyframe_rot_rad: float = math.radians(5.0)
    # extraction: voxels integrated from at least this many frames; on that drive (keyframes
    # every 0.2 m) 2 left 777 navigable cells against 2,448 with 1 (far floor is seen once);
    # the pipeline's outlier filters take out what single views get wrong
    weight_threshold: float = 1.0

    def __post_init__(self) -> None:
        if not self.voxel_m > 0 or not self.trunc_voxels > 0:
            raise ValueError("voxel_m and trunc_voxels must be > 0")
        if not 0 <= self.min_depth_m < self.max_depth_m:
            raise ValueError(f"need 0 <= min_depth_m < max_depth_m, got {self}")
        if self.block_resolution < 1 or self.block_count < 1:
            raise ValueError("block_resolution and block_count must be >= 1")


@dataclass
class TsdfStats:
    frames: int = 0  # frames offered
    keyframes: int = 0  # frames integrated
    empty: int = 0  # keyframes with no depth within range (a wall nearer than 0.5 m): skipped
    integrate_ms: list[float] = field(default_factory=list)  # per integrated frame, wall clock
    # the same in CPU time of the process (all of Open3D's threads): what a loaded machine
    # distorts less
    integrate_cpu_ms: list[float] = field(default_factory=list)
    extract_ms: float = 0.0


class TsdfMap:
    """A growing TSDF volume. `add(frame, pose)` integrates the frame if it is a keyframe;
    `points()` extracts the surface as float64 [N, 3] map-frame points (m)."""

    def __init__(self, cfg: TsdfConfig | None = None) -> None:
        self.cfg = cfg or TsdfConfig()
        self.stats = TsdfStats()
        self._device = o3d.core.Device("CPU:0")
        self._vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3d.core.float32, o3d.core.float32),
            attr_channels=(o3d.core.SizeVector([1]), o3d.core.SizeVector([1])),
            voxel_size=self.cfg.voxel_m,
            block_resolution=self.cfg.block_resolution,
            block_count=self.cfg.block_count,
            device=self._device,
        )
        self._last: Pose | None = None

    def is_keyframe(self, pose: Pose) -> bool:
        if self._last is None:
            return True
        lx, ly, lth = self._last
        moved = math.hypot(pose[0] - lx, pose[1] - ly) >= self.cfg.keyframe_dist_m
        return moved or abs(float(wrap_angle(pose[2] - lth))) >= self.cfg.keyframe_rot_rad

    def add(self, frame: DepthFrame, pose: Pose) -> bool:
        """Integrate `frame` seen from robot pose `pose` if it is a keyframe; True if it was.
        A frame whose fields do not make a camera raises ValueError."""
        self.stats.frames += 1
        if not self.is_keyframe(pose) or not self.integrate(frame, pose):
            return False
        self._last = pose
        return True

    def integrate(self, frame: DepthFrame, pose: Pose) -> bool:
        """Integrate one frame unconditionally; False (counted in `stats.empty`) when none of
        its depth is within range: Open3D refuses to integrate a frame that touches no block."""
        cam = camera_of(frame)
        depth = np.asarray(frame["depth_mm"])
        if depth.dtype != np.uint16 or depth.shape != (cam.height, cam.width):
            raise ValueError(
                f"depth_mm must be uint16 [{cam.height}, {cam.width}], got "
                f"{depth.dtype} {list(depth.shape)}"
            )
        t0, c0 = time.perf_counter(), time.process_time()
        cfg = self.cfg
        lo = max(cfg.min_depth_m, cam.min_range_m) * 1000.0
        hi = min(cfg.max_depth_m, cam.max_range_m)
        d = np.where(depth >= lo, depth, 0).astype(np.uint16)
        img = o3d.t.geometry.Image(o3d.core.Tensor.from_numpy(np.ascontiguousarray(d)))
        k = o3d.core.Tensor.from_numpy(
            np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
        )
        extrinsic = o3d.core.Tensor.from_numpy(
            np.linalg.inv(camera_pose(*pose, cam.height_m, cam.forward_m, cam.pitch_rad))
        )
        try:
            blocks = self._vbg.compute_unique_block_coordinates(
                img, k, extrinsic, 1000.0, hi, float(cfg.trunc_voxels)
            )
        except RuntimeError as e:  # nothing in range, or only pixels Open3D's stride skips
            if "No block is touched" not in str(e):
                raise
            self.stats.empty += 1
            return False
        self._vbg.integrate(blocks, img, k, extrinsic, 1000.0, hi, float(cfg.trunc_voxels))
        self.stats.integrate_ms.append((time.perf_counter() - t0) * 1e3)
        self.stats.integrate_cpu_ms.append((time.process_time() - c0) * 1e3)
        self.stats.keyframes += 1
        return True

    def points(self) -> np.ndarray:
        """The surface (zero crossings of voxels with enough weight): float64 [N, 3], m."""
        t0 = time.perf_counter()
        if self.stats.keyframes == 0:
            return np.zeros((0, 3))
        try:
            pcd = self._vbg.extract_point_cloud(self.cfg.weight_threshold)
        except RuntimeError as e:  # Open3D raises on a surface with no point at all
            if "shape {0}" not in str(e):
                raise
            return np.zeros((0, 3))
        finally:
            self.stats.extract_ms = (time.perf_counter() - t0) * 1e3
        if "positions" not in pcd.point:
            return np.zeros((0, 3))
        return pcd.point.positions.numpy().astype(np.float64)

    def blocks(self) -> int:
        """Voxel blocks allocated so far."""
        return int(self._vbg.hashmap().size())
