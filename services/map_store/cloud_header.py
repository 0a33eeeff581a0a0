"""Checking a PLY or PCD file against its own header before anything reads the points.

A reader trusts the header's counts: it allocates for the declared points and pads what is
missing, so a 1 KB file declaring 500 M points would take gigabytes and a short file would come
back with zeros. `check_scan_file` parses the header, checks that the body can hold exactly what
it declares (binary: the byte count; ASCII: the number of lines and the first line's values;
binary_compressed: the LZF block sizes) and returns the declared point count. It reads at most
the header and streams the body once in 1 MB blocks.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

MAX_POINTS = 100_000_000  # a build holds ~10 copies of the cloud in float64
MAX_HEADER_BYTES = 65536
LZF_MAX_RATIO = 100  # LZF expands at most ~88x (a 3-byte back-reference copies 264 bytes)

PLY_SIZES = {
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
PCD_SIZES = {"I": (1, 2, 4, 8), "U": (1, 2, 4, 8), "F": (4, 8)}


class HeaderError(ValueError):
    """The header is malformed or the body disagrees with it; the text says what (no path)."""


@dataclass
class Element:
    name: str
    count: int
    props: list[str]  # property names
    size: int | None  # bytes per entry in binary, None when it holds a list


@dataclass
class Layout:
    encoding: str  # "ascii" | "binary" | "binary_compressed"
    data_offset: int  # bytes before the body
    n_points: int
    point_size: int | None  # binary bytes per point (PCD; PLY vertex)
    values_per_line: int  # ASCII values on a point's line
    elements: list[Element]
    header: list[str]  # header lines, stripped


def read_header_lines(path: Path, end: tuple[str, ...]) -> tuple[list[str], int]:
    """Header lines up to and including the first starting with one of `end`, and its length
    in bytes; raises HeaderError when there is none within MAX_HEADER_BYTES."""
    with open(path, "rb") as f:
        head = f.read(MAX_HEADER_BYTES)
    lines: list[str] = []
    off = 0
    for raw in head.split(b"\n")[:-1]:  # the last piece has no newline: not a whole line
        off += len(raw) + 1
        line = raw.decode("ascii", errors="replace").strip()
        lines.append(line)
        if line.startswith(end):
            return lines, off
    raise HeaderError(f"no '{end[0]}' line in the first {min(len(head), MAX_HEADER_BYTES)} bytes")


def _count(text: str, what: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise HeaderError(f"{what} must be an integer, got '{text}'") from None
    if n < 0:
        raise HeaderError(f"{what} must not be negative, got {n}")
    return n


def parse_ply(path: Path) -> Layout:
    with open(path, "rb") as f:
        if f.read(4).rstrip(b"\r\n") != b"ply":
            raise HeaderError("not a PLY file (missing 'ply' magic)")
    lines, off = read_header_lines(path, ("end_header",))
    fmt = lines[1].split() if len(lines) > 1 else []
    if fmt[:1] != ["format"] or len(fmt) < 2:
        raise HeaderError("the second header line must be 'format <ascii|binary_...> 1.0'")
    if fmt[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise HeaderError(f"unknown PLY format '{fmt[1]}'")
    elements: list[Element] = []
    for i, line in enumerate(lines[2:-1], start=3):
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "element" and len(parts) == 3:
            elements.append(Element(parts[1], _count(parts[2], f"element {parts[1]} count"), [], 0))
        elif parts[0] == "property" and elements:
            el = elements[-1]
            if len(parts) == 5 and parts[1] == "list":
                for t in parts[2:4]:
                    if t not in PLY_SIZES:
                        raise HeaderError(f"header line {i}: unknown property type '{t}'")
                el.props.append(parts[4])
                el.size = None
            elif len(parts) == 3:
                if parts[1] not in PLY_SIZES:
                    raise HeaderError(f"header line {i}: unknown property type '{parts[1]}'")
                el.props.append(parts[2])
                if el.size is not None:
                    el.size += PLY_SIZES[parts[1]]
            else:
                raise HeaderError(f"header line {i}: malformed property '{line}'")
        else:
            raise HeaderError(f"header line {i}: unexpected '{line}'")
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise HeaderError("no 'element vertex' in the header")
    missing = [c for c in "xyz" if c not in vertex.props]
    if missing:
        raise HeaderError(f"vertex has no {', '.join(missing)} property (has {vertex.props})")
    encoding = "ascii" if fmt[1] == "ascii" else "binary"
    first = elements[0]  # the first data line is its first entry
    per_line = len(first.props) if first.size is not None else 0
    return Layout(encoding, off, vertex.count, vertex.size, per_line, elements, lines)


def parse_pcd(path: Path) -> Layout:
    lines, off = read_header_lines(path, ("DATA",))
    f: dict[str, list[str]] = {}
    for line in lines:
        parts = line.split()
        if parts and not parts[0].startswith("#"):
            f[parts[0]] = parts[1:]
    if "FIELDS" not in f:
        raise HeaderError("not a PCD file (no FIELDS line in the header)")
    names = f["FIELDS"]
    n = len(names)
    sizes, types = f.get("SIZE", []), f.get("TYPE", [])
    counts = f.get("COUNT", ["1"] * n)
    for key, vals in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(vals) != n:
            raise HeaderError(f"{key} has {len(vals)} entries but FIELDS has {n}")
    point_size = 0
    values = 0
    for name, s, t, c in zip(names, sizes, types, counts, strict=True):
        size, count = _count(s, f"SIZE of {name}"), _count(c, f"COUNT of {name}")
        if t not in PCD_SIZES or size not in PCD_SIZES[t]:
            raise HeaderError(f"field {name}: TYPE {t} with SIZE {size} is not a PCD type")
        point_size += size * count
        values += count
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise HeaderError(f"no {', '.join(missing)} field (FIELDS {' '.join(names)})")
    width = _count((f.get("WIDTH") or ["?"])[0], "WIDTH")
    height = _count((f.get("HEIGHT") or ["1"])[0], "HEIGHT")
    points = _count((f.get("POINTS") or [str(width * height)])[0], "POINTS")
    if width * height != points:
        raise HeaderError(f"WIDTH {width} x HEIGHT {height} != POINTS {points}")
    data = (f.get("DATA") or [""])[0]
    if data not in ("ascii", "binary", "binary_compressed"):
        raise HeaderError(f"DATA must be ascii, binary or binary_compressed, got '{data}'")
    return Layout(
        data, off, points, point_size, values, [Element("vertex", points, names, point_size)], lines
    )


def check_body(path: Path, lay: Layout) -> None:
    """Refuse a body that cannot hold what the header declares (raises HeaderError)."""
    size = path.stat().st_size
    body = size - lay.data_offset
    if lay.encoding == "ascii":
        # each value takes at least one character and a separator
        need = 2 * sum(e.count * max(1, len(e.props)) for e in lay.elements)
        if need > body:
            raise HeaderError(
                f"declares {lay.n_points} points but the file holds only {body} bytes of data "
                f"(ASCII needs at least {need})"
            )
    elif lay.encoding == "binary":
        if any(e.size is None for e in lay.elements):
            fixed = lay.elements[0]  # variable-size elements: check what comes before them
            need = fixed.count * fixed.size if fixed.size is not None else 0
            exact = False
        else:
            need = sum(e.count * (e.size or 0) for e in lay.elements)
            exact = True
        if body < need:
            raise HeaderError(f"truncated: {body} bytes of data, the header declares {need}")
        if exact and lay.point_size and body - need >= lay.point_size:
            raise HeaderError(
                f"{body - need} bytes more data than the header declares "
                "(wrong point count, or the data is not binary)"
            )
    else:
        _check_compressed(path, lay, body)
    if lay.n_points > MAX_POINTS:
        raise HeaderError(f"declares {lay.n_points} points; a build takes at most {MAX_POINTS}")
    if lay.encoding == "ascii":
        _check_ascii_lines(path, lay)


def _check_compressed(path: Path, lay: Layout, body: int) -> None:
    if body < 8:
        raise HeaderError("truncated: no compressed block sizes after DATA")
    with open(path, "rb") as fh:
        fh.seek(lay.data_offset)
        comp, raw = struct.unpack("<II", fh.read(8))
    need = lay.n_points * (lay.point_size or 0)
    if raw != need:
        raise HeaderError(f"uncompressed size {raw} bytes, but {lay.n_points} points need {need}")
    if body - 8 < comp:
        raise HeaderError(f"truncated: {body - 8} bytes of compressed data, the block says {comp}")
    if raw > LZF_MAX_RATIO * comp + 1024:
        raise HeaderError(f"{comp} compressed bytes cannot expand to {raw} (corrupt sizes)")


def _check_ascii_lines(path: Path, lay: Layout) -> None:
    """One non-blank line of data per declared entry; the first line must be numbers."""
    newlines = 0
    with open(path, "rb") as fh:
        fh.seek(lay.data_offset)
        first = fh.read(4096)
        fh.seek(lay.data_offset)
        while block := fh.read(1 << 20):
            newlines += block.count(b"\n")
        body = fh.tell() - lay.data_offset
        fh.seek(lay.data_offset + max(0, body - 65536))
        tail = fh.read()
    content = tail.rstrip()
    got = newlines - tail[len(content) :].count(b"\n") + 1 if content else 0
    want = sum(e.count for e in lay.elements)
    if got != want:
        raise HeaderError(f"declares {want} data lines but the file has {got}")
    if want:
        try:
            vals = first.split(b"\n", 1)[0].decode("ascii").split()
            [float(v) for v in vals]
        except (UnicodeDecodeError, ValueError):
            raise HeaderError("the first data line is not numbers (binary data?)") from None
        if lay.values_per_line and len(vals) != lay.values_per_line:
            raise HeaderError(
                f"the first data line has {len(vals)} values, the header declares "
                f"{lay.values_per_line}"
            )
