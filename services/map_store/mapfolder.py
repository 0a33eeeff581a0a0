"""Map folders on disk: writing a build's output atomically and loading any map_server map.

A folder of ours holds `map.yaml` + `map.pgm` (ROS map_server, trinary), `floor.ply` (the thesis'
navigable floor), `obstacles.ply`, `meta.json` (parameters, per-step counts, the 4x4
transform applied, the source's sha256), `timings.json` (seconds per step) and `preview.png`. A build writes everything into a
temporary sibling folder and renames it into place, so a failed build leaves nothing half-written
and an existing map is replaced only by a complete one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from common.files import fsync_dir
from common.gridmap import FREE, OCCUPIED, GridMap, MapFormatError, load_map_server, save_map_server

if TYPE_CHECKING:  # loading a map must not pull in Open3D
    from .pipeline import BuildResult

DEFAULT_ROBOT_RADIUS_M = 0.27


class MapFolderError(ValueError):
    """A map folder or YAML that cannot be loaded; the message names the file and the problem."""


@dataclass
class LoadedMap:
    grid: GridMap
    navigable: np.ndarray  # bool [H, W], read-only: free and robot_radius_m clear of non-free
    robot_radius_m: float
    yaml_path: Path
    meta: dict[str, Any]  # meta.json of a folder of ours, {} for maps made elsewhere


def sha256_file(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_map_folder(
    result: BuildResult,
    out: str | os.PathLike[str],
    *,
    source: str | os.PathLike[str] | None = None,
    force: bool = False,
    extra_meta: dict[str, Any] | None = None,
    extra_timings: dict[str, float] | None = None,
) -> Path:
    """Write the build into folder `out` atomically; refuses to replace it unless `force`.

    Every file but `timings.json` (seconds) depends only on the scan and the parameters."""
    out = Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out}: already exists (use --force to replace it)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        save_map_server(result.grid, tmp, "map")
        _write_ply(tmp / "floor.ply", result.navigable_floor)
        _write_ply(tmp / "obstacles.ply", result.obstacles)
        meta = result.meta()
        if source is not None:
            meta["source"] = {"path": str(source), "sha256": sha256_file(source)}
        meta.update(extra_meta or {})
        meta["counts"] = {
            "free_cells": int((result.grid.occ == FREE).sum()),
            "occupied_cells": int((result.grid.occ == OCCUPIED).sum()),
            "navigable_floor_points": len(result.navigable_floor),
            "obstacle_points": len(result.obstacles),
        }
        _write_bytes(tmp / "meta.json", json.dumps(meta, indent=2).encode())
        timings = result.timings()
        timings.update(extra_timings or {})
        _write_bytes(tmp / "timings.json", json.dumps(timings, indent=2).encode())
        ok, png = cv2.imencode(
            ".png", preview_image(result.grid, result.obstacles, result.config.overlap_radius_m)
        )
        if not ok:
            raise OSError(f"could not encode {tmp / 'preview.png'}")
        _write_bytes(tmp / "preview.png", png.tobytes())
        fsync_dir(tmp)
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _swap_into_place(tmp: Path, out: Path) -> None:
    if out.exists():
        old = out.with_name(f".{out.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)
    fsync_dir(out.parent)


def _write_bytes(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _write_ply(path: Path, pts: np.ndarray) -> None:
    from common.o3d import o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(pts, np.float64)))
    if not o3d.io.write_point_cloud(path, pc, write_ascii=False, compressed=False):
        raise OSError(f"could not write {path}")


def preview_image(
    grid: GridMap,
    obstacles: np.ndarray | None = None,
    robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M,
) -> np.ndarray:
    """BGR picture, north up: unknown grey, free white, navigable pale green, occupied black,
    obstacle points red."""
    occ = grid.occ
    img = np.full((*occ.shape, 3), 160, np.uint8)
    img[occ == FREE] = (255, 255, 255)
    img[grid.navigable(robot_radius_m)] = (200, 240, 200)
    img[occ == OCCUPIED] = (0, 0, 0)
    if obstacles is not None and len(obstacles):
        ix = ((obstacles[:, 0] - grid.origin_xy_m[0]) / grid.resolution_m).astype(np.int64)
        iy = ((obstacles[:, 1] - grid.origin_xy_m[1]) / grid.resolution_m).astype(np.int64)
        ok = (ix >= 0) & (iy >= 0) & (ix < occ.shape[1]) & (iy < occ.shape[0])
        img[iy[ok], ix[ok]] = (0, 0, 220)
    scale = max(1, int(800 // max(occ.shape)))
    img = np.flipud(img)  # image row 0 = highest y
    return cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def load_map_folder(
    path: str | os.PathLike[str], robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M
) -> LoadedMap:
    """Load a folder of ours (or any folder with `map.yaml`), or any map_server YAML file.

    The navigable layer has the robot-radius clearance applied (unknown counts as blocked).
    A corrupt folder (missing or unreadable YAML/image, bad meta.json, a grid that disagrees with
    meta.json) is refused with MapFolderError.
    """
    path = Path(path)
    if path.is_dir():
        yaml_path = path / "map.yaml"
        if not yaml_path.is_file():
            raise MapFolderError(f"{path}: not a map folder (no map.yaml)")
    elif path.is_file():
        yaml_path = path
    else:
        raise MapFolderError(f"{path}: no such map folder or YAML file")
    try:
        grid = load_map_server(yaml_path)
    except MapFormatError as e:
        raise MapFolderError(str(e)) from None
    except (ValueError, TypeError, OSError, cv2.error) as e:  # a decoder's own refusal
        raise MapFolderError(f"{yaml_path}: cannot load the map: {e}") from None
    meta: dict[str, Any] = {}
    meta_path = yaml_path.parent / "meta.json"
    if path.is_dir() and meta_path.exists():
        try:
            meta = json.loads(meta_path.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
            raise MapFolderError(f"{meta_path}: not valid JSON: {e}") from None
        if not isinstance(meta, dict):
            raise MapFolderError(f"{meta_path}: expected a JSON object")
        shape = meta.get("shape")
        if shape is not None and not (isinstance(shape, list) and len(shape) == 2):
            raise MapFolderError(f"{meta_path}: field 'shape' must be [height, width]")
        if shape is not None and list(shape) != list(grid.shape):
            raise MapFolderError(
                f"{yaml_path}: image is {list(grid.shape)} cells but {meta_path.name} says "
                f"{list(shape)} (corrupt or mixed-up folder)"
            )
    nav = grid.navigable(robot_radius_m)
    return LoadedMap(grid, nav, robot_radius_m, yaml_path, meta)
