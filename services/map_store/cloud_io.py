"""Reading raw scans: PLY and PCD (ASCII, binary, binary_compressed), organised or not.

Returns finite points only (NaN / inf dropped and counted) plus what the file says about gravity:
a PLY header line `comment gravity X Y Z`, or a sidecar JSON `{"gravity": [x, y, z]}` named
`SCAN.json` (beside `SCAN`) or `<stem>.json`. Gravity points down; up = -gravity.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.o3d import o3d

from .cloud_header import HeaderError, check_body, parse_pcd, parse_ply

SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
MAX_COORD_M = 1e5  # farther than this is wrong units or corrupt data, not a building


class CloudReadError(ValueError):
    """A scan that cannot be read; the message names the file and what is wrong."""


@dataclass
class Cloud:
    points: np.ndarray  # float64 [N, 3], finite, in the scan's own frame (metres)
    path: Path
    n_raw: int  # points in the file, NaN included
    n_nonfinite: int  # dropped NaN / inf points
    organised: tuple[int, int] | None = None  # (height, width) when the file is an image grid
    gravity: np.ndarray | None = None  # unit vector, scan frame, pointing down
    gravity_source: str = ""  # "ply header" | "<sidecar path>" | ""
    viewpoint: np.ndarray | None = None  # sensor origin for a single organised frame


def read_cloud(path: str | os.PathLike[str]) -> Cloud:
    path = Path(path)
    if path.is_dir():
        raise CloudReadError(f"{path}: is a directory, not a scan file")
    if not path.exists():
        raise CloudReadError(f"{path}: no such scan file")
    if not path.is_file():
        raise CloudReadError(f"{path}: not a regular file")
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise CloudReadError(f"{path}: unsupported scan format '{suffix}' (use one of {SUFFIXES})")
    try:
        if path.stat().st_size == 0:
            raise CloudReadError(f"{path}: the file is empty")
        header, declared = _check_header(path, suffix)
    except OSError as e:
        raise CloudReadError(f"{path}: cannot read: {e.strerror or e}") from None
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pcd = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points, dtype=np.float64)
    if pts.shape[0] == 0:
        if declared == 0:
            raise CloudReadError(f"{path}: the scan holds no points")
        raise CloudReadError(f"{path}: no points could be read (corrupt or unsupported encoding)")
    if declared is not None and declared != pts.shape[0]:
        raise CloudReadError(
            f"{path}: header declares {declared} points but {pts.shape[0]} were read (truncated?)"
        )
    finite = np.isfinite(pts).all(axis=1)
    n_raw = int(pts.shape[0])
    cloud = Cloud(
        points=np.ascontiguousarray(pts[finite]),
        path=path,
        n_raw=n_raw,
        n_nonfinite=int(n_raw - finite.sum()),
    )
    if cloud.points.shape[0] == 0:
        raise CloudReadError(f"{path}: all {n_raw} points are NaN or infinite")
    far = float(np.abs(cloud.points).max())
    if far > MAX_COORD_M:
        raise CloudReadError(
            f"{path}: coordinates reach {far:.3g} m, beyond +-{MAX_COORD_M:.0e} m "
            "(wrong units or corrupt data)"
        )
    if suffix == ".pcd":
        cloud.organised, cloud.viewpoint = _pcd_layout(header, n_raw)
    g, src = _gravity_from_header(header, path)
    if g is None:
        g, src = _gravity_from_sidecar(path)
    cloud.gravity, cloud.gravity_source = g, src
    return cloud


def _check_header(path: Path, suffix: str) -> tuple[list[str], int | None]:
    """Header lines and declared point count of a PLY / PCD whose body matches its header."""
    if suffix not in (".ply", ".pcd"):
        return [], None
    try:
        lay = parse_ply(path) if suffix == ".ply" else parse_pcd(path)
        check_body(path, lay)
    except HeaderError as e:
        raise CloudReadError(f"{path}: {e}") from None
    return lay.header, lay.n_points


def _pcd_layout(header: list[str], n: int) -> tuple[tuple[int, int] | None, np.ndarray | None]:
    fields = {p[0]: p[1:] for p in (line.split() for line in header) if p}
    try:
        width = int(fields.get("WIDTH", [n])[0])
        height = int(fields.get("HEIGHT", [1])[0])
        vp = [float(v) for v in fields.get("VIEWPOINT", [])[:3]]
    except ValueError:
        return None, None
    organised = (height, width) if height > 1 and width * height == n else None
    return organised, (np.array(vp) if len(vp) == 3 else None)


def _unit(v: list[float], where: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not math.isfinite(n) or n < 1e-9:
        raise CloudReadError(f"{where}: gravity must be 3 finite numbers, not all zero; got {v}")
    return a / n


def _gravity_from_header(header: list[str], path: Path) -> tuple[np.ndarray | None, str]:
    for line in header:
        parts = line.split()
        if parts[:2] in (["comment", "gravity"], ["obj_info", "gravity"]):
            try:
                vals = [float(v) for v in parts[2:5]]
            except ValueError:
                raise CloudReadError(f"{path}: bad header line '{line}'") from None
            return _unit(vals, f"{path} header"), "ply header"
    return None, ""


def _gravity_from_sidecar(path: Path) -> tuple[np.ndarray | None, str]:
    for side in (path.with_name(path.name + ".json"), path.with_suffix(".json")):
        if side.is_file():
            try:
                meta = json.loads(side.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise CloudReadError(f"{side}: not valid JSON: {e}") from None
            if isinstance(meta, dict) and "gravity" in meta:
                return _unit(meta["gravity"], f"{side} field 'gravity'"), str(side)
    return None, ""
