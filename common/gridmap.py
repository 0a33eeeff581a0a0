"""2D occupancy grid shared by the map store, planner, localiser and evaluators.

Frame and indexing: `occ[iy, ix]`, row 0 at the *lowest* y (the map frame's origin is the lower
left corner of cell (0, 0), as in ROS `nav_msgs/OccupancyGrid`). Cell centres are at
`origin + (i + 0.5) * resolution_m`. Values follow ROS: FREE = 0, OCCUPIED = 100, UNKNOWN = -1.

File format: ROS map_server YAML + PGM/PNG (trinary mode). The image stores row 0 at the *top*,
so reading and writing flip it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.files import write_atomic

FREE = 0
OCCUPIED = 100
UNKNOWN = -1
_NAV_CACHE_SIZE = 8  # navigable layers kept per map (one per robot radius asked for)


class MapFormatError(ValueError):
    """A map file that cannot be read as a map_server map; the message names file and field."""


@dataclass
class GridMap:
    occ: np.ndarray  # int8 [H, W]: FREE / OCCUPIED / UNKNOWN
    resolution_m: float
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    version: int = 0
    _nav_cache: dict[float, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.occ = np.ascontiguousarray(self.occ, dtype=np.int8)
        if self.occ.ndim != 2 or self.occ.size == 0:
            raise ValueError(f"occupancy grid must be a non-empty 2D array, got {self.occ.shape}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be positive, got {self.resolution_m}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.occ.shape  # type: ignore[return-value]

    @property
    def width_m(self) -> float:
        return self.occ.shape[1] * self.resolution_m

    @property
    def height_m(self) -> float:
        return self.occ.shape[0] * self.resolution_m

    def free(self) -> np.ndarray:
        return self.occ == FREE

    def navigable(self, robot_radius_m: float) -> np.ndarray:
        """Free cells whose centre is at least `robot_radius_m` from any non-free cell's edge.

        Unknown counts as not navigable. Cached per radius; call `invalidate()` after editing occ.
        """
        key = round(float(robot_radius_m), 6)
        nav = self._nav_cache.pop(key, None)  # re-inserted below: most recently used last
        if nav is None:
            free = self.free()
            if robot_radius_m <= 0:
                nav = free
            else:
                # OpenCV's exact Euclidean transform, as the planner's costmap uses: its users
                # import cv2 anyway, where scipy.ndimage would cost each ~0.3 s and ~20 MB
                import cv2

                # distance (cells) from each free cell centre to the nearest non-free cell centre;
                # the blocking cell's edge is half a cell closer.
                cells = cv2.distanceTransform(
                    free.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
                )
                dist_m = cells.astype(np.float64) * self.resolution_m
                nav = free & (dist_m - 0.5 * self.resolution_m >= robot_radius_m)
            nav.setflags(write=False)
            while len(self._nav_cache) >= _NAV_CACHE_SIZE:  # requests may name any radius
                self._nav_cache.pop(next(iter(self._nav_cache)))
        self._nav_cache[key] = nav
        return nav

    def invalidate(self) -> None:
        self._nav_cache.clear()

    def world_to_cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(ix, iy) of the cell containing the point; may be outside the grid. Any finite
        coordinate works (a huge one gives a cell index far outside, +-2**62 at most); NaN is
        a ValueError."""
        return (
            _cell_index((x_m - self.origin_xy_m[0]) / self.resolution_m),
            _cell_index((y_m - self.origin_xy_m[1]) / self.resolution_m),
        )

    def cell_to_world(self, ix: float, iy: float) -> tuple[float, float]:
        """Centre of cell (ix, iy) in metres."""
        return (
            self.origin_xy_m[0] + (ix + 0.5) * self.resolution_m,
            self.origin_xy_m[1] + (iy + 0.5) * self.resolution_m,
        )

    def cell_centres(self) -> np.ndarray:
        """Every cell's centre, row by row (as `occ.ravel()`): float [H*W, 2], m."""
        h, w = self.occ.shape
        iy, ix = np.mgrid[0:h, 0:w]
        return np.column_stack(
            [
                self.origin_xy_m[0] + (ix.ravel() + 0.5) * self.resolution_m,
                self.origin_xy_m[1] + (iy.ravel() + 0.5) * self.resolution_m,
            ]
        )

    def lookup(self, layer: np.ndarray, xy: np.ndarray, outside: Any) -> np.ndarray:
        """`layer` (an array of the grid's shape) at the cells holding points xy (float [N, 2],
        m); `outside` for points off the grid."""
        ix = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.resolution_m)
        iy = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.resolution_m)
        h, w = self.occ.shape
        inside = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
        out = np.full(len(xy), outside, layer.dtype)
        out[inside] = layer[iy[inside].astype(np.int64), ix[inside].astype(np.int64)]
        return out

    def in_bounds(self, ix: int, iy: int) -> bool:
        return 0 <= ix < self.occ.shape[1] and 0 <= iy < self.occ.shape[0]

    def resampled(self, resolution_m: float) -> GridMap:
        """The same area at another cell size; a coarse cell is free only if all it covers is free,
        occupied if any of it is occupied, unknown otherwise."""
        f = resolution_m / self.resolution_m
        h = max(1, math.ceil(self.occ.shape[0] / f))
        w = max(1, math.ceil(self.occ.shape[1] / f))
        iy = np.minimum((np.arange(self.occ.shape[0]) / f).astype(int), h - 1)
        ix = np.minimum((np.arange(self.occ.shape[1]) / f).astype(int), w - 1)
        occ_any = np.zeros((h, w), bool)
        nonfree_any = np.zeros((h, w), bool)
        np.logical_or.at(occ_any, (iy[:, None], ix[None, :]), self.occ == OCCUPIED)
        np.logical_or.at(nonfree_any, (iy[:, None], ix[None, :]), self.occ != FREE)
        out = np.full((h, w), UNKNOWN, np.int8)
        out[~nonfree_any] = FREE
        out[occ_any] = OCCUPIED
        return GridMap(out, resolution_m, self.origin_xy_m, self.version)


_FAR_CELLS = 2**62  # beyond any grid; int64-safe for numpy and numba


def _cell_index(cells: float) -> int:
    """floor(cells), clamped to +-_FAR_CELLS (x - origin can overflow to inf for huge x)."""
    if math.isnan(cells):
        raise ValueError("a NaN coordinate has no cell")
    return math.floor(min(max(cells, -_FAR_CELLS), _FAR_CELLS))


def load_map_server(yaml_path: str | os.PathLike[str]) -> GridMap:
    """Read a ROS map_server map (YAML + PGM/PNG, trinary interpretation). The YAML and the
    image's header are checked before the image is decoded (`common.mapcheck`)."""
    from common.mapcheck import check_map_yaml  # imports MapFormatError from here

    yaml_path = Path(yaml_path)
    meta = check_map_yaml(yaml_path)
    res = float(meta["resolution"])
    origin = [float(v) for v in meta["origin"]]
    negate = int(float(meta.get("negate", 0)))
    occ_t = float(meta.get("occupied_thresh", 0.65))
    free_t = float(meta.get("free_thresh", 0.196))
    if len(origin) >= 3 and abs(origin[2]) > 1e-9:
        raise MapFormatError(f"{yaml_path}: rotated maps (origin yaw {origin[2]}) unsupported")
    img_path = Path(meta["image"])
    if not img_path.is_absolute():
        img_path = yaml_path.parent / img_path
    import cv2  # only the processes that read map files pay its import

    img = cv2.imread(str(img_path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MapFormatError(f"{yaml_path}: image '{img_path}' missing or unreadable")
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    v = img.astype(np.float64) / scale
    p = v if negate else 1.0 - v  # probability of occupancy
    occ = np.full(p.shape, UNKNOWN, np.int8)
    occ[p > occ_t] = OCCUPIED
    occ[p < free_t] = FREE
    return GridMap(np.flipud(occ), res, (origin[0], origin[1]))


def save_map_server(grid: GridMap, folder: str | os.PathLike[str], name: str = "map") -> Path:
    """Write `name.yaml` + `name.pgm` into folder (each file atomically); returns the YAML path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    img = np.full(grid.occ.shape, 205, np.uint8)
    img[grid.occ == FREE] = 254
    img[grid.occ == OCCUPIED] = 0
    pgm = folder / f"{name}.pgm"
    import cv2  # only the processes that write map files pay its import

    ok, buf = cv2.imencode(".pgm", np.flipud(img))
    if not ok:
        raise OSError(f"could not encode {pgm}")
    write_atomic(pgm, buf.tobytes())
    meta = {
        "image": pgm.name,
        "mode": "trinary",
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_xy_m[0]), float(grid.origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    out = folder / f"{name}.yaml"
    write_atomic(out, yaml.safe_dump(meta, sort_keys=False).encode())
    return out
