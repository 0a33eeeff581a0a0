"""The thesis' global-map pipeline (4.1.2): raw scan points -> floor, obstacles, 2D map.

Steps (the names in the step table), each a function with its parameters in `BuildConfig`,
defaults from the thesis:

  voxel       voxel grid, 0.035 m
  outliers    radius outlier removal: fewer than 9 neighbours within 0.07 m
  plane       RANSAC floor plane (0.1 m, within 25 deg of up, little mass below: see `floor`),
              then refitted by least squares
  transform   floor at z = 0 with normal +Z
  split       floor = |z| <= floor_band_m, the rest are obstacle candidates
  passthru    obstacles 0 < z <= 0.45 m
  carve       obstacle points in cells a ray-cast grid saw free out  (only given one: rays.py)
  obstnoise   noise halo of dense surfaces and isolated points out   (not in the thesis)
  obstsmooth  obstacle points projected onto their local planes      (not in the thesis)
  align       turn about Z so walls run along the map axes           (not in the thesis)
  upsample    floor up-sampled to uniform density (>= 70 points per 0.05 m circle), on a grid
  overlap     floor within 0.27 m (XY) of an obstacle removed
  cluster     the largest connected floor region kept
  grid        the 2D map rasterised
  fuse        free only where the ray-cast grid saw free, its hits occupied         (ditto)

Frames: input points are in the scan's frame; after `transform` everything is in the map frame
(floor z = 0, +Z up; heading kept, or turned by `align`). The last four steps work on a fine XY
grid aligned with the output map (`fine_cell_m` divides `resolution_m`), which is what makes them
vectorised and fast. `BuildResult.transform` is the full scan -> map transform.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from common.o3d import o3d

from .floor import FloorChoice, choose_floor, find_planes, floor_transform, refine, refit
from .rays import carve, fuse


class BuildError(ValueError):
    """The scan cannot become a map; the message says which step and why."""


@dataclass
class BuildConfig:
    voxel_m: float = 0.035
    outlier_min_neighbours: int = 9  # a point with fewer neighbours within the radius is noise
    outlier_radius_m: float = 0.07
    plane_distance_m: float = 0.1  # RANSAC inlier distance
    plane_max_tilt_deg: float = 25.0  # floor normal within this angle of the expected up
    plane_iterations: int = 1000
    max_planes: int = 6  # candidates found by sequential RANSAC
    plane_sample_points: int = 50_000  # RANSAC runs on a random subset this big (then refits)
    min_plane_fraction: float = 0.02  # a candidate holds at least this share of the cloud
    max_below_fraction: float = 0.05  # share of the cloud allowed below the floor (noise)
    ambiguity_ratio: float = 1.5  # inferred up: best candidate must outscore a rival by this
    floor_band_m: float = 0.05  # |z| within this after the transform = floor (refitted plane)
    # the floor plane is refined down to 3 sigma of its own noise, but never on a band thinner
    # than this (a Kinect's depth noise at 1-2 m is a few mm)
    floor_refine_min_m: float = 0.01
    min_camera_height_m: float = 0.3  # a known camera position is at least this above a floor
    obstacle_max_z_m: float = 0.45  # robot height 0.28 m plus tolerance
    # an obstacle point needs this many other obstacle points within outlier_radius_m: stray
    # points just above the floor pass the first outlier filter thanks to the floor around them
    obstacle_min_neighbours: int = 3
    # an obstacle voxel holding fewer raw points than this share of the median, next to a
    # better-seen voxel, is the noise halo in front of a surface
    obstacle_min_count_fraction: float = 0.5
    # obstacle points are projected onto the plane fitted to their neighbours within this radius
    # (moving least squares, order 1): sensor noise in front of a wall would otherwise occupy
    # the next map cell. 0 turns it off.
    obstacle_smooth_radius_m: float = 0.06
    # turn the map about Z so the dominant wall directions run along X and Y (walls then fall
    # on cell rows instead of staircases); 0 keeps the scan's heading
    align_walls: int = 1
    min_wall_alignment: float = 0.3  # concentration (0..1) of wall directions needed to turn
    upsample_points: int = 70  # floor density: this many points ...
    upsample_radius_m: float = 0.05  # ... per circle of this radius
    floor_fill_m: float = 0.15  # gaps in the seen floor up to this size are closed
    # unseen holes inside the floor up to this area, with no obstacle point in them, are floor
    # (dark or shiny spots give no return); larger ones stay unknown
    floor_hole_max_m2: float = 0.25
    overlap_radius_m: float = 0.27  # floor this close to an obstacle (XY) is not navigable
    resolution_m: float = 0.05  # output map cell
    margin_m: float = 0.25  # unknown border around the map
    floor_seen_fraction: float = 0.5  # share of a map cell's fine cells that must be floor
    max_map_cells: int = 40_000_000  # fine-grid cells; guards against a wildly wrong transform
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"parameter '{f.name}' must be a finite number, got {v!r}")
        positive = [f.name for f in fields(self) if f.name not in ("seed",)]
        for name in positive:
            if getattr(self, name) <= 0 and name not in (
                "max_below_fraction",
                "obstacle_smooth_radius_m",
                "align_walls",
            ):
                raise ValueError(f"parameter '{name}' must be > 0, got {getattr(self, name)}")
        if self.obstacle_smooth_radius_m < 0:
            raise ValueError("parameter 'obstacle_smooth_radius_m' must be >= 0")
        if not 0 <= self.max_below_fraction < 1:
            raise ValueError("parameter 'max_below_fraction' must be in [0, 1)")

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "params") -> BuildConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {unknown}; known: {sorted(known)}")
        try:
            return cls(**d)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None

    @property
    def fine_cell_m(self) -> float:
        """Up-sampling grid cell: at least the thesis' density, dividing the map cell exactly."""
        spacing = math.sqrt(math.pi * self.upsample_radius_m**2 / self.upsample_points)
        return self.resolution_m / math.ceil(self.resolution_m / spacing - 1e-9)


@dataclass
class StepStat:
    name: str
    n_in: int
    n_out: int
    seconds: float
    note: str = ""


@dataclass
class BuildResult:
    grid: GridMap  # FREE = floor the robot can stand on, OCCUPIED = obstacle footprint
    navigable_floor: np.ndarray  # float32 [N, 3], map frame: the thesis' final global map
    obstacles: np.ndarray  # float32 [M, 3], map frame, 0 < z <= obstacle_max_z_m
    transform: np.ndarray  # 4x4, scan frame -> map frame
    floor: FloorChoice
    config: BuildConfig
    steps: list[StepStat] = field(default_factory=list)

    def step(self, name: str) -> StepStat:
        return next(s for s in self.steps if s.name == name)

    def timings(self) -> dict[str, Any]:
        """Seconds per step (these differ from run to run, so they are kept out of `meta`)."""
        return {
            "steps": {s.name: s.seconds for s in self.steps},
            "total_s": sum(s.seconds for s in self.steps),
        }

    def meta(self) -> dict[str, Any]:
        """What the build made, without timings: the same scan and parameters give the same."""
        return {
            "parameters": asdict(self.config),
            "steps": [{k: v for k, v in asdict(s).items() if k != "seconds"} for s in self.steps],
            "transform": self.transform.tolist(),
            "up": self.floor.up.tolist(),
            "up_source": self.floor.up_source,
            "floor_below_fraction": self.floor.below_fraction,
            "resolution_m": self.grid.resolution_m,
            "origin_xy_m": list(self.grid.origin_xy_m),
            "shape": list(self.grid.shape),
        }


class _Steps:
    """Times each step and shows one progress bar per step (stderr)."""

    def __init__(self, progress: bool) -> None:
        self.progress = progress
        self.stats: list[StepStat] = []

    @contextmanager
    def run(self, name: str, n_in: int) -> Iterator[StepStat]:
        stat = StepStat(name, n_in, 0, 0.0)
        bar = tqdm(
            total=n_in,
            desc=f"{name:<10}",
            unit="pt",
            unit_scale=True,
            file=sys.stderr,
            disable=True if not self.progress else None,  # None: no bars into a log (not a tty)
            leave=True,
            dynamic_ncols=True,
        )
        t0 = time.perf_counter()
        try:
            yield stat
        finally:
            stat.seconds = time.perf_counter() - t0
            bar.update(n_in)
            bar.set_postfix_str(f"-> {stat.n_out}")
            bar.close()
        self.stats.append(stat)


def _pc(pts: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))


def voxel_filter(pts: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(centroids [M, 3], counts [M]): one point per occupied voxel and how many it stands for.

    Voxels start half a voxel below the cloud's minimum corner, as in Open3D / PCL.
    """
    lo = pts.min(axis=0) - 0.5 * voxel_m
    key = np.floor((pts - lo) / voxel_m).astype(np.int64)
    span = key.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:
        raise BuildError(f"cloud spans {np.ptp(pts, axis=0)} m: too large for {voxel_m} m voxels")
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    cen = np.stack([np.bincount(inv, pts[:, k]) for k in range(3)], axis=1) / counts[:, None]
    return cen, counts


def radius_inliers(pts: np.ndarray, min_neighbours: int, radius_m: float) -> np.ndarray:
    """Indices of the points with at least `min_neighbours` others within `radius_m`."""
    # Open3D keeps a point when it has at least `nb_points` others within the radius
    _, idx = _pc(pts).remove_radius_outlier(min_neighbours, radius_m)
    return np.asarray(idx, dtype=np.int64)


def radius_outliers(pts: np.ndarray, min_neighbours: int, radius_m: float) -> np.ndarray:
    """Drop points with fewer than `min_neighbours` others within `radius_m`."""
    return pts[radius_inliers(pts, min_neighbours, radius_m)]


def sparse_voxel_floor(counts: np.ndarray, fraction: float) -> int:
    """The fewest raw points a voxel needs to count as well seen: `fraction` of the median, >= 1.

    In a sparse or uniformly resampled scan the median is small and every voxel is well seen.
    """
    if len(counts) == 0:
        return 1
    return max(1, int(fraction * float(np.median(counts))))


def fringe_noise(
    pts: np.ndarray, counts: np.ndarray, min_count: int, radius_m: float
) -> np.ndarray:
    """Mask of voxels that are sensor noise around a well-seen surface: fewer than `min_count`
    raw points and a well-seen voxel within `radius_m`.

    A sparsely seen object standing on its own keeps its voxels; only the thin halo of stray
    returns in front of dense walls and boxes goes (it would occupy the next map cell).
    """
    from scipy.spatial import cKDTree

    sparse = counts < min_count
    if not sparse.any() or sparse.all():
        return np.zeros(len(pts), bool)
    d, _ = cKDTree(pts[~sparse]).query(pts[sparse], distance_upper_bound=radius_m)
    out = np.zeros(len(pts), bool)
    out[np.flatnonzero(sparse)[np.isfinite(d)]] = True
    return out


def project_to_local_planes(
    pts: np.ndarray, radius_m: float, min_neighbours: int = 5, max_flatness: float = 0.3
) -> np.ndarray:
    """Each point moved (in XY) onto the least-squares plane of its neighbours within `radius_m`.

    Points with fewer than `min_neighbours` neighbours, or whose neighbourhood is not flat
    (smallest / middle eigenvalue above `max_flatness`: an edge or a thin leg), stay where they
    are. Vectorised: neighbour pairs from a KD-tree, moments summed with bincount, eigh batched.
    """
    from scipy.spatial import cKDTree

    n = len(pts)
    if n == 0 or radius_m <= 0:
        return pts
    pairs = cKDTree(pts).query_pairs(radius_m, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    cnt = np.bincount(i, minlength=n).astype(np.float64)
    q = pts[j]
    mean = np.stack([np.bincount(i, q[:, k], n) for k in range(3)], 1) / cnt[:, None]
    d = q - mean[i]
    cov = np.empty((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(i, d[:, a] * d[:, b], n) / cnt
    w, v = np.linalg.eigh(cov)  # ascending eigenvalues
    normal = v[:, :, 0]
    flat = w[:, 0] <= max_flatness * np.maximum(w[:, 1], 1e-12)
    ok = (cnt > min_neighbours) & flat
    off = np.einsum("ij,ij->i", pts - mean, normal)
    out = pts.copy()
    # only the horizontal part of the correction: heights stay inside the pass-through band
    out[ok, :2] -= off[ok, None] * normal[ok, :2]
    return out


def wall_yaw(pts: np.ndarray, min_alignment: float, radius_m: float = 0.08) -> float | None:
    """The rotation about Z (radians, in (-pi/4, pi/4]) that best lines vertical surfaces up with
    X and Y: the circular mean of 4x their normals' headings. None when there are too few
    vertical surfaces or their directions are too spread out (concentration < min_alignment)."""
    if len(pts) < 20:
        return None
    pc = _pc(pts)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=20))
    nrm = np.asarray(pc.normals)
    vert = np.abs(nrm[:, 2]) < 0.3
    if vert.sum() < 20:
        return None
    heading = np.arctan2(nrm[vert, 1], nrm[vert, 0])
    z = np.mean(np.exp(4j * heading))
    if abs(z) < min_alignment:
        return None
    return float(np.angle(z) / 4.0)


def rotation_z(yaw: float) -> np.ndarray:
    t = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


def apply_transform(pts: np.ndarray, t: np.ndarray) -> np.ndarray:
    return pts @ t[:3, :3].T + t[:3, 3]


def floor_mask(pts_map: np.ndarray, band_m: float) -> np.ndarray:
    """Floor points: |z| <= band_m in the map frame."""
    return np.abs(pts_map[:, 2]) <= band_m


def band_mask(pts_map: np.ndarray, min_z_m: float, max_z_m: float) -> np.ndarray:
    """The pass-through filter: min_z_m < z <= max_z_m, what the robot could hit."""
    z = pts_map[:, 2]
    return (z > min_z_m) & (z <= max_z_m)


@dataclass(frozen=True)
class FineGrid:
    """An XY grid of `cell_m` cells starting at `origin` (lower left corner), shape (ny, nx)."""

    origin: tuple[float, float]
    cell_m: float
    shape: tuple[int, int]

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ix = np.floor((xy[:, 0] - self.origin[0]) / self.cell_m).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.origin[1]) / self.cell_m).astype(np.int64)
        return np.clip(iy, 0, self.shape[0] - 1), np.clip(ix, 0, self.shape[1] - 1)

    def mask(self, xy: np.ndarray) -> np.ndarray:
        m = np.zeros(self.shape, bool)
        iy, ix = self.cells(xy)
        m[iy, ix] = True
        return m

    def centres(self, mask: np.ndarray) -> np.ndarray:
        iy, ix = np.nonzero(mask)
        out = np.zeros((len(ix), 3), np.float32)
        out[:, 0] = self.origin[0] + (ix + 0.5) * self.cell_m
        out[:, 1] = self.origin[1] + (iy + 0.5) * self.cell_m
        return out


def _disk(radius_cells: float) -> np.ndarray:
    r = max(1, math.ceil(radius_cells))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return (xx**2 + yy**2) <= radius_cells**2 + 1e-9


def upsample_floor(fine: FineGrid, floor_xy: np.ndarray, fill_m: float) -> np.ndarray:
    """Floor mask on the fine grid: cells holding a floor point, gaps up to `fill_m` closed.

    Each True cell stands for one floor point at its centre, so the density is uniform: one point
    per `fine.cell_m` square, whatever the scan's density was.
    """
    m = fine.mask(floor_xy)
    k = _disk(0.5 * fill_m / fine.cell_m)
    pad = k.shape[0]
    padded = np.pad(m, pad)
    closed = ndimage.binary_erosion(ndimage.binary_dilation(padded, k), k)
    return closed[pad:-pad, pad:-pad] | m


def fill_floor_holes(
    fine: FineGrid, floor: np.ndarray, obstacle_xy: np.ndarray, max_area_m2: float
) -> np.ndarray:
    """Floor mask with its small enclosed holes filled.

    A hole (4-connected non-floor region) is filled when it does not touch the grid's border, is
    at most `max_area_m2`, and holds no obstacle point: a box's footprint is never filled.
    """
    holes, n = ndimage.label(~floor)
    if n == 0:
        return floor
    area = np.bincount(holes.ravel(), minlength=n + 1) * fine.cell_m**2
    ok = area <= max_area_m2
    ok[0] = False
    border = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
    ok[border] = False
    if len(obstacle_xy):
        iy, ix = fine.cells(obstacle_xy)
        ok[np.unique(holes[iy, ix])] = False
    return floor | ok[holes]


def remove_overlap(
    fine: FineGrid, floor: np.ndarray, obstacle_xy: np.ndarray, radius_m: float
) -> np.ndarray:
    """Floor cells farther than `radius_m` (XY, centre to centre) from every obstacle point.

    A distance transform of the rasterised obstacles replaces the thesis' radius search; its error
    is at most half a fine cell diagonal.
    """
    if len(obstacle_xy) == 0:
        return floor.copy()
    obst = fine.mask(obstacle_xy)
    dist_m = ndimage.distance_transform_edt(~obst) * fine.cell_m
    return floor & (dist_m > radius_m)


def largest_region(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The largest 8-connected region of the mask and the number of regions.

    On the fine grid this is the thesis' Euclidean clustering with a tolerance of one cell
    diagonal, computed with connected-component labelling (linear time) instead of a KD-tree.
    """
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0:
        return np.zeros_like(mask), 0
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes)), int(n)


def build_map(
    points: np.ndarray,
    cfg: BuildConfig | None = None,
    *,
    up: np.ndarray | None = None,
    up_source: str = "given",
    viewpoint: np.ndarray | None = None,
    camera_up: np.ndarray | None = None,
    rays: GridMap | None = None,
    progress: bool = False,
) -> BuildResult:
    """Run the whole pipeline on scan points (float [N, 3], scan frame, metres).

    `up` (scan frame) is the expected floor normal; None infers it (see `floor`). `viewpoint` is
    the sensor's position when known (a floor is at least `min_camera_height_m` below it);
    `camera_up` the image's up direction of a single camera frame (used when inferring up).
    `rays` is an occupancy grid in the scan frame ray-cast from the same sensor: it carves the
    obstacles and says where the floor is (`rays.py`; steps `carve` and `fuse`).
    Raises BuildError / FloorNotFound with the step and reason.
    """
    cfg = cfg or BuildConfig()
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise BuildError(f"points must be an [N, 3] array, got shape {pts.shape}")
    pts = pts[:, :3]
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():
        pts = pts[finite]
    if len(pts) == 0:
        raise BuildError("the scan holds no finite points")
    steps = _Steps(progress)

    with steps.run("voxel", len(pts)) as s:
        pts, counts = voxel_filter(pts, cfg.voxel_m)
        s.n_out = len(pts)
    with steps.run("outliers", len(pts)) as s:
        keep = radius_inliers(pts, cfg.outlier_min_neighbours, cfg.outlier_radius_m)
        pts, counts = pts[keep], counts[keep]
        s.n_out = len(pts)
    if len(pts) < 3:
        raise BuildError(
            f"only {len(pts)} points survive the outlier filter ({cfg.outlier_min_neighbours} "
            f"neighbours in {cfg.outlier_radius_m} m): is the scan in metres?"
        )
    with steps.run("plane", len(pts)) as s:
        rng = np.random.default_rng(cfg.seed)
        sub = pts
        if len(pts) > cfg.plane_sample_points:
            sub = pts[rng.choice(len(pts), cfg.plane_sample_points, replace=False)]
        planes = find_planes(
            sub,
            cfg.plane_distance_m,
            cfg.max_planes,
            cfg.min_plane_fraction,
            cfg.plane_iterations,
            cfg.seed,
        )
        choice = choose_floor(
            sub,
            planes,
            up,
            up_source=up_source,
            max_tilt_deg=cfg.plane_max_tilt_deg,
            below_tol_m=cfg.plane_distance_m,
            max_below_fraction=cfg.max_below_fraction,
            ambiguity_ratio=cfg.ambiguity_ratio,
            viewpoint=viewpoint,
            stand_m=cfg.obstacle_max_z_m,
            min_camera_height_m=cfg.min_camera_height_m,
            camera_up=camera_up,
        )
        # refit on every point: the RANSAC band first, then shrinking to the floor's noise
        plane = refit(pts, choice.plane, cfg.plane_distance_m)
        plane = refine(pts, plane, cfg.floor_band_m, cfg.floor_refine_min_m)
        choice = replace(choice, plane=plane)
        s.n_out = int(np.count_nonzero(np.abs(plane.signed_distance(pts)) <= cfg.plane_distance_m))
        s.note = f"{len(planes)} planes, floor normal {np.round(choice.plane.normal, 3).tolist()}"
    with steps.run("transform", len(pts)) as s:
        t = floor_transform(choice.plane)
        pts = apply_transform(pts, t)
        s.n_out = len(pts)
    with steps.run("split", len(pts)) as s:
        on = floor_mask(pts, cfg.floor_band_m)
        floor_pts, rest, rest_counts = pts[on], pts[~on], counts[~on]
        s.n_out = len(floor_pts)
        s.note = f"{len(floor_pts)} floor, {len(rest)} other"
    with steps.run("passthru", len(rest)) as s:
        band = band_mask(rest, 0.0, cfg.obstacle_max_z_m)
        obst, obst_counts = rest[band], rest_counts[band]
        s.n_out = len(obst)
    if rays is not None:
        with steps.run("carve", len(obst)) as s:
            seen_free = carve(obst, np.linalg.inv(t), rays)
            obst, obst_counts = obst[~seen_free], obst_counts[~seen_free]
            s.n_out = len(obst)
            s.note = "obstacle points in cells the rays saw free dropped"
    with steps.run("obstnoise", len(obst)) as s:
        if len(obst):
            min_count = sparse_voxel_floor(obst_counts, cfg.obstacle_min_count_fraction)
            halo = fringe_noise(obst, obst_counts, min_count, 2 * cfg.voxel_m)
            obst = obst[~halo]
            obst = obst[radius_inliers(obst, cfg.obstacle_min_neighbours, cfg.outlier_radius_m)]
            s.note = f"{int(halo.sum())} halo voxels (< {min_count} points) dropped"
        s.n_out = len(obst)
    with steps.run("obstsmooth", len(obst)) as s:
        obst = project_to_local_planes(obst, cfg.obstacle_smooth_radius_m)
        s.n_out = len(obst)

    if cfg.align_walls:
        with steps.run("align", len(obst)) as s:
            yaw = wall_yaw(obst, cfg.min_wall_alignment)
            if yaw is not None and abs(yaw) > 1e-4:
                rz = rotation_z(-yaw)
                floor_pts, obst = apply_transform(floor_pts, rz), apply_transform(obst, rz)
                t = rz @ t
            s.n_out = len(obst)
            s.note = "kept heading" if yaw is None else f"turned {math.degrees(-yaw):.1f} deg"

    fine = _fine_grid(np.vstack([floor_pts[:, :2], obst[:, :2]]), cfg)
    with steps.run("upsample", len(floor_pts)) as s:
        floor_seen = upsample_floor(fine, floor_pts[:, :2], cfg.floor_fill_m)
        floor_seen = fill_floor_holes(fine, floor_seen, obst[:, :2], cfg.floor_hole_max_m2)
        s.n_out = int(floor_seen.sum())
        s.note = f"one point per {fine.cell_m * 100:.2f} cm cell"
    with steps.run("overlap", s.n_out) as s:
        clear = remove_overlap(fine, floor_seen, obst[:, :2], cfg.overlap_radius_m)
        s.n_out = int(clear.sum())
    with steps.run("cluster", s.n_out) as s:
        nav, n_regions = largest_region(clear)
        s.n_out = int(nav.sum())
        s.note = f"{n_regions} regions"
    if s.n_out == 0:
        raise BuildError(
            f"no floor is farther than {cfg.overlap_radius_m} m from obstacles: nothing navigable"
        )
    with steps.run("grid", s.n_out) as s:
        grid = _rasterise(fine, floor_seen, nav, obst[:, :2], cfg)
        s.n_out = int((grid.occ == FREE).sum())
        s.note = f"{grid.shape[1]}x{grid.shape[0]} cells of {cfg.resolution_m} m"
    if rays is not None:
        with steps.run("fuse", s.n_out) as s:
            grid, n_hit, n_clear, n_unseen = fuse(grid, np.linalg.inv(t), rays)
            s.n_out = int((grid.occ == FREE).sum())
            s.note = (
                f"{n_hit} cells the rays hit made occupied, {n_clear} they saw free made free, "
                f"{n_unseen} they never saw made unknown"
            )

    return BuildResult(
        grid, fine.centres(nav), obst.astype(np.float32), t, choice, cfg, steps.stats
    )


def _fine_grid(xy: np.ndarray, cfg: BuildConfig) -> FineGrid:
    res = cfg.resolution_m
    lo = np.floor((xy.min(axis=0) - cfg.margin_m) / res) * res
    hi = np.ceil((xy.max(axis=0) + cfg.margin_m) / res) * res
    k = round(res / cfg.fine_cell_m)
    nx = round((hi[0] - lo[0]) / res) * k
    ny = round((hi[1] - lo[1]) / res) * k
    if nx * ny > cfg.max_map_cells:
        raise BuildError(
            f"map would span {hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} m ({nx * ny} fine cells "
            f"> max_map_cells {cfg.max_map_cells}): check the scan's units and floor"
        )
    return FineGrid((float(lo[0]), float(lo[1])), res / k, (ny, nx))


def _rasterise(
    fine: FineGrid, floor_seen: np.ndarray, nav: np.ndarray, obst_xy: np.ndarray, cfg: BuildConfig
) -> GridMap:
    """Map cells: OCCUPIED under obstacle points; FREE where the floor was seen and the robot,
    standing on the navigable floor, could cover it; UNKNOWN elsewhere.

    Keeping FREE to the floor reachable from the main region (not every floor patch seen) makes
    `GridMap.navigable(overlap_radius_m)` reproduce the thesis' navigable floor.
    """
    k = round(cfg.resolution_m / fine.cell_m)
    ny, nx = fine.shape[0] // k, fine.shape[1] // k
    seen_share = floor_seen.reshape(ny, k, nx, k).mean(axis=(1, 3))
    dist_m = ndimage.distance_transform_edt(~nav) * fine.cell_m
    reach = (dist_m <= cfg.overlap_radius_m + fine.cell_m).reshape(ny, k, nx, k).any(axis=(1, 3))
    occ = np.full((ny, nx), UNKNOWN, np.int8)
    occ[(seen_share >= cfg.floor_seen_fraction) & reach] = FREE
    if len(obst_xy):
        ix = np.floor((obst_xy[:, 0] - fine.origin[0]) / cfg.resolution_m).astype(np.int64)
        iy = np.floor((obst_xy[:, 1] - fine.origin[1]) / cfg.resolution_m).astype(np.int64)
        occ[np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1)] = OCCUPIED
    return GridMap(occ, cfg.resolution_m, fine.origin)
