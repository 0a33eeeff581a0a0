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
import open3d as o3d

SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")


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
    if not path.is_file():
        raise CloudReadError(f"{path}: no such scan file")
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise CloudReadError(f"{path}: unsupported scan format '{suffix}' (use one of {SUFFIXES})")
    header = _read_header(path) if suffix in (".ply", ".pcd") else []
    if suffix == ".pcd" and not any(line.startswith("FIELDS") for line in header):
        raise CloudReadError(f"{path}: not a PCD file (no FIELDS line in the header)")
    if suffix == ".ply" and (not header or header[0] != "ply"):
        raise CloudReadError(f"{path}: not a PLY file (missing 'ply' magic)")
    _check_binary_size(path, header, suffix)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pcd = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points, dtype=np.float64)
    declared = _declared_count(header, suffix)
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
    if suffix == ".pcd":
        cloud.organised, cloud.viewpoint = _pcd_layout(header, n_raw)
    g, src = _gravity_from_header(header, path)
    if g is None:
        g, src = _gravity_from_sidecar(path)
    cloud.gravity, cloud.gravity_source = g, src
    return cloud


def _read_header(path: Path, max_bytes: int = 65536) -> list[str]:
    with open(path, "rb") as f:
        head = f.read(max_bytes)
    lines: list[str] = []
    for raw in head.split(b"\n"):
        line = raw.decode("ascii", errors="replace").strip()
        lines.append(line)
        if line == "end_header" or line.startswith("DATA"):
            break
    return lines


_PLY_SIZES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}


def _check_binary_size(path: Path, header: list[str], suffix: str) -> None:
    """Binary data shorter than the header promises is a truncated file (Open3D pads it)."""
    size = path.stat().st_size
    head_len = len(("\n".join(header) + "\n").encode())
    need: int | None = None
    try:
        if suffix == ".ply" and any(h.startswith("format binary") for h in header):
            n, vsize, in_vertex = 0, 0, False
            for line in header:
                parts = line.split()
                if parts[:1] == ["element"]:
                    in_vertex = parts[1] == "vertex"
                    if in_vertex:
                        n = int(parts[2])
                elif in_vertex and parts[:1] == ["property"]:
                    if parts[1] == "list":
                        return  # variable size: cannot check
                    vsize += _PLY_SIZES[parts[1]]
            need = head_len + n * vsize
        elif suffix == ".pcd":
            f = {p[0]: p[1:] for p in (h.split() for h in header) if p}
            data = f.get("DATA", [""])[0]
            if data == "binary":
                sizes = [int(v) for v in f["SIZE"]]
                counts = [int(v) for v in f.get("COUNT", ["1"] * len(sizes))]
                need = head_len + int(f["POINTS"][0]) * sum(
                    s * c for s, c in zip(sizes, counts, strict=True)
                )
            elif data == "binary_compressed":
                with open(path, "rb") as fh:
                    fh.seek(head_len)
                    comp = int.from_bytes(fh.read(4), "little")
                need = head_len + 8 + comp
    except (KeyError, ValueError, IndexError) as e:
        raise CloudReadError(f"{path}: malformed header: {e}") from None
    if need is not None and size < need:
        raise CloudReadError(f"{path}: truncated: {size} bytes, the header needs {need}")


def _declared_count(header: list[str], suffix: str) -> int | None:
    for line in header:
        parts = line.split()
        if suffix == ".pcd" and parts[:1] == ["POINTS"] and len(parts) == 2:
            return int(parts[1])
        if suffix == ".ply" and parts[:2] == ["element", "vertex"] and len(parts) == 3:
            return int(parts[2])
    return None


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
