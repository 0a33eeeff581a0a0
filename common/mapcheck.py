"""Checking a map_server YAML and its image before anything decodes the image.

Image readers trust the header's size (a 30-byte PGM may declare 100000 x 100000 pixels), and a
YAML with a NaN or 1e300 resolution makes a grid whose coordinates overflow. `check_map_yaml`
refuses such a map with one line naming the file and the field; it only reads.
"""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path
from typing import Any

import yaml

from common.gridmap import MapFormatError

MAX_MAP_CELLS = 50_000_000  # e.g. 350 m x 350 m at 0.05 m
MIN_RESOLUTION_M, MAX_RESOLUTION_M = 1e-3, 10.0
MAX_COORD_M = 1e5  # the map frame's bound for any coordinate
MODES = ("trinary", "scale", "raw")
_PNM_TOKEN = re.compile(rb"(?:\s+|#[^\n]*\n)*(\d+)")


def _one_line(e: yaml.YAMLError) -> str:
    mark = getattr(e, "problem_mark", None)
    where = f" at line {mark.line + 1}" if mark is not None else ""
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    return f"{problem}{where}"


def _float(v: Any) -> float | None:
    """A number, or a string that is one (YAML 1.1 reads `1e-3` as a string)."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _number(meta: dict[str, Any], key: str, where: Path, default: float | None = None) -> float:
    v = _float(meta.get(key, default))
    if v is None:
        raise MapFormatError(f"{where}: field '{key}' must be a number, got {meta.get(key)!r}")
    if not math.isfinite(v):
        raise MapFormatError(f"{where}: field '{key}' must be finite, got {v}")
    return v


def read_map_yaml(yaml_path: Path) -> dict[str, Any]:
    """The YAML's fields, checked: image, resolution, origin, negate, thresholds, mode."""
    try:
        meta = yaml.safe_load(yaml_path.read_bytes())
    except FileNotFoundError:
        raise MapFormatError(f"{yaml_path}: no such map file") from None
    except OSError as e:
        raise MapFormatError(f"{yaml_path}: cannot read: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise MapFormatError(f"{yaml_path}: not valid YAML: {_one_line(e)}") from None
    if not isinstance(meta, dict):
        raise MapFormatError(f"{yaml_path}: expected a mapping with image, resolution, origin")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapFormatError(f"{yaml_path}: missing field '{key}'")
    if not isinstance(meta["image"], str) or not meta["image"].strip():
        raise MapFormatError(
            f"{yaml_path}: field 'image' must be a file name, got {meta['image']!r}"
        )
    res = _number(meta, "resolution", yaml_path)
    if not MIN_RESOLUTION_M <= res <= MAX_RESOLUTION_M:
        raise MapFormatError(
            f"{yaml_path}: field 'resolution' must be within [{MIN_RESOLUTION_M}, "
            f"{MAX_RESOLUTION_M}] m per cell, got {res}"
        )
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise MapFormatError(f"{yaml_path}: field 'origin' must be [x, y, yaw], got {origin!r}")
    for i, raw in enumerate(origin):
        v = _float(raw)
        if v is None or not math.isfinite(v):
            raise MapFormatError(
                f"{yaml_path}: field 'origin[{i}]' must be a finite number, got {raw!r}"
            )
        if i < 2 and abs(v) > MAX_COORD_M:
            raise MapFormatError(
                f"{yaml_path}: field 'origin[{i}]' = {v} is beyond +-{MAX_COORD_M:.0e} m"
            )
    if _float(meta.get("negate", 0)) not in (0.0, 1.0):
        raise MapFormatError(f"{yaml_path}: field 'negate' must be 0 or 1, got {meta['negate']!r}")
    occ_t = _number(meta, "occupied_thresh", yaml_path, 0.65)
    free_t = _number(meta, "free_thresh", yaml_path, 0.196)
    if not 0.0 <= free_t < occ_t <= 1.0:
        raise MapFormatError(
            f"{yaml_path}: fields 'free_thresh' {free_t} and 'occupied_thresh' {occ_t} must "
            "satisfy 0 <= free_thresh < occupied_thresh <= 1"
        )
    if meta.get("mode", "trinary") not in MODES:
        raise MapFormatError(
            f"{yaml_path}: field 'mode' must be one of {MODES}, got {meta['mode']!r}"
        )
    return meta


def image_size(img_path: Path) -> tuple[int, int] | None:
    """(width, height) a PGM or PNG header declares, checked against the file's length for a
    binary PGM; None for other formats (left to the decoder)."""
    with open(img_path, "rb") as f:
        head = f.read(4096)
    size = img_path.stat().st_size
    if head[:2] in (b"P5", b"P2"):
        vals, off = [], 2
        for _ in range(3):  # width, height, maximum value; comments may come between
            m = _PNM_TOKEN.match(head, off)
            if m is None:
                raise MapFormatError(f"{img_path}: malformed PGM header")
            vals.append(int(m.group(1)))
            off = m.end()
        w, h, maxval = vals
        if not 0 < maxval < 65536:
            raise MapFormatError(f"{img_path}: PGM maximum value {maxval} out of range")
        if head[:2] == b"P5":
            need = off + 1 + w * h * (1 if maxval < 256 else 2)
            if size < need:
                raise MapFormatError(
                    f"{img_path}: truncated: {size} bytes, a {w} x {h} PGM needs {need}"
                )
        return w, h
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        if len(head) < 24 or head[12:16] != b"IHDR":
            raise MapFormatError(f"{img_path}: malformed PNG header")
        w, h = struct.unpack(">II", head[16:24])
        return int(w), int(h)
    return None


def check_map_yaml(yaml_path: Path) -> dict[str, Any]:
    """The map's YAML fields; raises MapFormatError for a YAML or image header that is nonsense."""
    meta = read_map_yaml(yaml_path)
    img = Path(meta["image"])
    if not img.is_absolute():
        img = yaml_path.parent / img
    if not img.is_file():
        raise MapFormatError(f"{yaml_path}: image '{img}' missing or not a file")
    try:
        wh = image_size(img)
    except OSError as e:
        raise MapFormatError(f"{img}: cannot read: {e.strerror or e}") from None
    if wh is None:
        return meta
    w, h = wh
    if w == 0 or h == 0:
        raise MapFormatError(f"{img}: the image is empty ({w} x {h})")
    if w * h > MAX_MAP_CELLS:
        raise MapFormatError(
            f"{img}: {w} x {h} = {w * h} cells, more than the {MAX_MAP_CELLS} a map may have"
        )
    res = float(meta["resolution"])
    for i, n in ((0, w), (1, h)):
        if abs(float(meta["origin"][i]) + n * res) > MAX_COORD_M:
            raise MapFormatError(f"{yaml_path}: the map reaches beyond +-{MAX_COORD_M:.0e} m")
    return meta
