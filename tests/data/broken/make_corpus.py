"""Writes the corpus of broken input files beside this script: `python tests/data/broken/make_corpus.py`.

CASES maps a path (relative to this folder) to its bytes; EXPECT maps a case (a file, or a map
folder) to a fragment of the one-line error kinbot must print when refusing it. Every file is
small and deterministic (seeded).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
_P = np.random.default_rng(12).uniform(-2.0, 2.0, (100, 3)).astype("<f4")


def _ply(
    n: object,
    body: bytes,
    fmt: str = "binary_little_endian",
    props: str = "xyz",
    ptype: str = "float",
) -> bytes:
    head = ["ply", f"format {fmt} 1.0", f"element vertex {n}"]
    head += [f"property {ptype} {p}" for p in props] + ["end_header"]
    return ("\n".join(head) + "\n").encode() + body


def _ascii(pts: np.ndarray) -> bytes:
    return b"".join(f"{a:.4f} {b:.4f} {c:.4f}\n".encode() for a, b, c in pts)


def _pcd(
    n: object,
    body: bytes,
    data: str = "binary",
    fields: str = "x y z",
    size: str = "4 4 4",
    typ: str = "F F F",
    width: object = None,
) -> bytes:
    head = (
        f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {typ}\nCOUNT 1 1 1\n"
        f"WIDTH {n if width is None else width}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\nDATA {data}\n"
    )
    return head.encode() + body


def _pgm(w: int, h: int, pixels: bytes | None = None) -> bytes:
    img = bytes([254]) * (w * h) if pixels is None else pixels
    return f"P5\n{w} {h}\n255\n".encode() + img


YAML = "image: map.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
GOOD_PGM = _pgm(60, 40)
WORLD = "name: broken\nfloor:\n  outline: [[0, 0], [4, 0], [4, 3], [0, 3]]\nwalls:\n  - {points: [[0, 0], [4, 0], [4, 3], [0, 3]], closed: true}\n"

CASES: dict[str, bytes] = {
    "ply/truncated.ply": _ply(100, _P.tobytes()[:600]),
    "ply/fewer_lines.ply": _ply(100, _ascii(_P[:50]), fmt="ascii"),
    "ply/more_lines.ply": _ply(50, _ascii(_P), fmt="ascii"),
    "ply/all_nan.ply": _ply(100, np.full((100, 3), np.nan, "<f4").tobytes()),
    "ply/zero_points.ply": _ply(0, b""),
    "ply/500M_in_1KB.ply": _ply(500_000_000, _P.tobytes()[:900]),
    "ply/500M_ascii.ply": _ply(500_000_000, _ascii(_P[:20]), fmt="ascii"),
    "ply/ascii_body_binary_header.ply": _ply(100, _ascii(_P)),
    "ply/binary_body_ascii_header.ply": _ply(100, _P.tobytes(), fmt="ascii"),
    "ply/no_xyz.ply": _ply(100, _P.tobytes(), props="abc"),
    "ply/unknown_type.ply": _ply(100, _P.tobytes(), ptype="float128"),
    "ply/negative_count.ply": _ply(-5, _P.tobytes()),
    "ply/count_not_a_number.ply": _ply("many", _P.tobytes()),
    "ply/no_end_header.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",
    "ply/empty.ply": b"",
    "ply/not_ply.ply": np.random.default_rng(13).bytes(1000),
    "ply/far_coordinates.ply": _ply(100, (_P * 1e30).tobytes()),
    "pcd/truncated.pcd": _pcd(100, _P.tobytes()[:600]),
    "pcd/fewer_lines.pcd": _pcd(100, _ascii(_P[:50]), data="ascii"),
    "pcd/500M_in_1KB.pcd": _pcd(500_000_000, _P.tobytes()[:900]),
    "pcd/500M_compressed.pcd": _pcd(
        500_000_000, struct.pack("<II", 8, 12345) + bytes(8), data="binary_compressed"
    ),
    "pcd/all_nan.pcd": _pcd(100, np.full((100, 3), np.nan, "<f4").tobytes()),
    "pcd/zero_points.pcd": _pcd(0, b""),
    "pcd/width_mismatch.pcd": _pcd(100, _P.tobytes(), width=7),
    "pcd/no_xyz.pcd": _pcd(100, _P.tobytes(), fields="a b c"),
    "pcd/size_count_mismatch.pcd": _pcd(100, _P.tobytes(), size="4 4"),
    "pcd/unknown_type.pcd": _pcd(100, _P.tobytes(), typ="Q Q Q"),
    "pcd/unknown_data.pcd": _pcd(100, _P.tobytes(), data="zip"),
    "pcd/empty.pcd": b"",
    "pgm/truncated/map.yaml": YAML.encode(),
    "pgm/truncated/map.pgm": GOOD_PGM[: len(GOOD_PGM) // 2],
    "pgm/huge_declared/map.yaml": YAML.encode(),
    "pgm/huge_declared/map.pgm": _pgm(100_000, 100_000, bytes(1000)),
    "pgm/garbage/map.yaml": YAML.encode(),
    "pgm/garbage/map.pgm": b"P5 not a header",
    "pgm/size_disagrees/map.yaml": YAML.encode(),
    "pgm/size_disagrees/map.pgm": GOOD_PGM,
    "pgm/size_disagrees/meta.json": b'{"shape": [10, 10]}',
    "yaml/map_missing_resolution/map.yaml": YAML.replace("resolution: 0.05\n", "").encode(),
    "yaml/map_negative_resolution/map.yaml": YAML.replace("0.05", "-0.05").encode(),
    "yaml/map_nan_origin/map.yaml": YAML.replace("[0.0, 0.0", "[.nan, 0.0").encode(),
    "yaml/map_far_origin/map.yaml": YAML.replace("[0.0, 0.0", "[1.0e+300, 0.0").encode(),
    "yaml/map_not_yaml/map.yaml": b"image: [map.pgm\n",
    "yaml/map_thresholds_swapped/map.yaml": YAML.replace("0.65", "0.1").encode(),
    "yaml/world_bad_yaml.yaml": b"name: t\nfloor: [\n",
    "yaml/world_wrong_type.yaml": WORLD.replace(
        "[[0, 0], [4, 0], [4, 3], [0, 3]]", "big", 1
    ).encode(),
    "yaml/world_unknown_key.yaml": (WORLD + "colour: red\n").encode(),
    "yaml/world_nan.yaml": WORLD.replace("[4, 3]", "[.nan, 3]", 1).encode(),
    "yaml/world_too_big.yaml": WORLD.replace(
        "[[0, 0], [4, 0], [4, 3], [0, 3]]",
        "[[0, 0], [1.0e+4, 0], [1.0e+4, 1.0e+4], [0, 1.0e+4]]",
        1,
    ).encode(),
    "yaml/world_negative_thickness.yaml": WORLD.replace(
        "closed: true", "closed: true, thickness: -1"
    ).encode(),
    "yaml/params_bad_yaml.yaml": b"map_store:\n  site: [lab\n",
    "yaml/params_wrong_type.yaml": b"map_store:\n  robot_radius_m: wide\n",
    "yaml/params_nan.yaml": b"map_store:\n  robot_radius_m: .nan\n",
    "yaml/params_out_of_range.yaml": b"map_store:\n  snapshot_every: -5\n",
    "yaml/params_unknown_key.yaml": b"map_store:\n  colour: 1\n",
}
for _d in (
    "yaml/map_missing_resolution",
    "yaml/map_negative_resolution",
    "yaml/map_nan_origin",
    "yaml/map_far_origin",
    "yaml/map_not_yaml",
    "yaml/map_thresholds_swapped",
):
    CASES[f"{_d}/map.pgm"] = GOOD_PGM

EXPECT: dict[str, str] = {
    "ply/truncated.ply": "truncated",
    "ply/fewer_lines.ply": "declares 100 data lines but the file has 50",
    "ply/more_lines.ply": "declares 50 data lines but the file has 100",
    "ply/all_nan.ply": "all 100 points are NaN",
    "ply/zero_points.ply": "holds no points",
    "ply/500M_in_1KB.ply": "truncated",
    "ply/500M_ascii.ply": "declares 500000000 points but the file holds only",
    "ply/ascii_body_binary_header.ply": "more data than the header declares",
    "ply/binary_body_ascii_header.ply": "data lines",
    "ply/no_xyz.ply": "vertex has no x, y, z property",
    "ply/unknown_type.ply": "unknown property type 'float128'",
    "ply/negative_count.ply": "must not be negative",
    "ply/count_not_a_number.ply": "must be an integer",
    "ply/no_end_header.ply": "no 'end_header' line",
    "ply/empty.ply": "the file is empty",
    "ply/not_ply.ply": "not a PLY file",
    "ply/far_coordinates.ply": "wrong units or corrupt data",
    "pcd/truncated.pcd": "truncated",
    "pcd/fewer_lines.pcd": "declares 100 data lines but the file has 50",
    "pcd/500M_in_1KB.pcd": "truncated",
    "pcd/500M_compressed.pcd": "uncompressed size 12345 bytes",
    "pcd/all_nan.pcd": "all 100 points are NaN",
    "pcd/zero_points.pcd": "holds no points",
    "pcd/width_mismatch.pcd": "WIDTH 7 x HEIGHT 1 != POINTS 100",
    "pcd/no_xyz.pcd": "no x, y, z field",
    "pcd/size_count_mismatch.pcd": "SIZE has 2 entries but FIELDS has 3",
    "pcd/unknown_type.pcd": "TYPE Q with SIZE 4 is not a PCD type",
    "pcd/unknown_data.pcd": "DATA must be ascii, binary or binary_compressed",
    "pcd/empty.pcd": "the file is empty",
    "pgm/truncated": "truncated",
    "pgm/huge_declared": "a 100000 x 100000 PGM needs",
    "pgm/garbage": "malformed PGM header",
    "pgm/size_disagrees": "meta.json says [10, 10]",
    "yaml/map_missing_resolution": "missing field 'resolution'",
    "yaml/map_negative_resolution": "field 'resolution' must be within",
    "yaml/map_nan_origin": "field 'origin[0]' must be a finite number",
    "yaml/map_far_origin": "field 'origin[0]' = 1e+300 is beyond",
    "yaml/map_not_yaml": "not valid YAML",
    "yaml/map_thresholds_swapped": "'free_thresh' 0.196 and 'occupied_thresh' 0.1",
    "yaml/world_bad_yaml.yaml": "not valid YAML",
    "yaml/world_wrong_type.yaml": "floor.outline must be a list",
    "yaml/world_unknown_key.yaml": "colour: unknown field",
    "yaml/world_nan.yaml": "floor.outline[2][0] must be a finite number",
    "yaml/world_too_big.yaml": "at most 200 m across",
    "yaml/world_negative_thickness.yaml": "walls[0].thickness must be > 0",
    "yaml/params_bad_yaml.yaml": "not valid YAML",
    "yaml/params_wrong_type.yaml": "map_store.robot_radius_m: expected a number",
    "yaml/params_nan.yaml": "map_store.robot_radius_m: expected a finite number",
    "yaml/params_out_of_range.yaml": "snapshot_every = -5 is out of range",
    "yaml/params_unknown_key.yaml": "unknown key(s) colour",
}


def write(root: Path = HERE) -> None:
    for rel, data in CASES.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)


if __name__ == "__main__":
    write()
    print(f"wrote {len(CASES)} files under {HERE}")
