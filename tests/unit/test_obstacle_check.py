"""`python -m evaluation.obstacle_check` as a real process: real frames (PCL's organised
Kinect frame, the TUM pair's 16-bit PNG), exact synthetic frames and bad input."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from common import codec
from common.recording import KeyWriter
from evaluation.synthetic.depth_scene import box_frame
from tests.support import DATA, PY, ROOT

PCD = DATA / "pcl_floor_frame" / "frame_20121214T142255.814212.pcd"
TUM = DATA / "tum_pair" / "1_depth.png"
TUM_K = "520.9,521.0,325.1,249.7"
BOX_AHEAD = ((2.0, -0.15, 0.0), (2.3, 0.15, 0.2))  # robot frame, m: 2.0 m straight ahead


def check(*args: str | Path) -> subprocess.CompletedProcess[str]:
    cmd = [PY, "-m", "evaluation.obstacle_check", *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)


def check_json(*args: str | Path) -> dict:
    r = check(*args, "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def by_deg(report: dict) -> dict[float, dict]:
    return {h["deg"]: h for h in report["headings"]}


def test_pcl_frame_auto_mount_json_and_overlay(tmp_path: Path) -> None:
    png = tmp_path / "overlay.png"
    r = check_json(PCD, "--mount", "auto", "--png", png)
    m, f = r["mount"], r["floor"]
    assert 0.6 < m["height_m"] < 0.8 and 40 < m["pitch_deg"] < 52 and abs(m["roll_deg"]) < 8
    assert m["points"] > 5000 and m["residual_m"] < 0.01
    assert f["fitted"] and abs(f["height_m"] - m["height_m"]) < 0.03
    assert abs(f["pitch_deg"] - m["pitch_deg"]) < 2 and f["residual_m"] < 0.01
    assert [h["deg"] for h in r["headings"]] == list(range(-30, 31, 5))
    for h in r["headings"]:
        assert set(h) == {"deg", "blocked", "distance_m", "points"}
    # the laptop lies straight ahead, about half a metre from the rotation centre
    ahead = by_deg(r)[0]
    assert ahead["blocked"] and 0.3 < ahead["distance_m"] < 0.8
    img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.shape == (480, 640, 3)
    colours = {tuple(c) for c in img.reshape(-1, 3)[::97]}
    assert len(colours) > 3  # floor, hits and no return at least


def test_tum_png_text_output() -> None:
    r = check(
        TUM,
        "--depth-scale",
        "0.0002",
        "--intrinsics",
        TUM_K,
        "--mount",
        "auto",
        "--headings",
        "-20:20:10",
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("frame 640x480, fx fy cx cy 520.9 521 325.1 249.7")
    assert lines[1].startswith("mount  height") and "auto" in lines[1]
    rows = [
        ln.split()
        for ln in lines
        if ln.strip().split(" ")[0].lstrip("-").replace(".", "").isdigit()
    ]
    assert [float(x[0]) for x in rows] == [-20.0, -10.0, 0.0, 10.0, 20.0]
    for row in rows:
        assert row[2] in ("blocked", "clear")
        if row[2] == "blocked":
            assert 0.5 <= float(row[4]) <= 5.5


def test_tum_json_has_headings_and_floor() -> None:
    r = check_json(TUM, "--depth-scale", "0.0002", "--intrinsics", TUM_K, "--mount", "auto")
    assert len(r["headings"]) == 13 and r["band_points"] > 0
    assert r["frame"]["intrinsics"] == [520.9, 521.0, 325.1, 249.7]
    assert set(r["floor"]) >= {"height_m", "pitch_deg", "residual_m"}


def synthetic_png(tmp_path: Path, boxes=(BOX_AHEAD,)) -> tuple[Path, str]:
    f = box_frame(list(boxes), height_m=0.25, pitch_rad=0.0)
    path = tmp_path / "synthetic_depth.png"
    assert cv2.imwrite(str(path), f["depth_mm"])
    return path, f"{f['fx']},{f['fy']},{f['cx']},{f['cy']}"


def test_synthetic_box_ahead_blocked_at_its_distance(tmp_path: Path) -> None:
    path, k = synthetic_png(tmp_path)
    r = by_deg(check_json(path, "--intrinsics", k, "--mount", "0.25,0"))
    assert r[0]["blocked"] and abs(r[0]["distance_m"] - 2.0) < 0.03
    assert r[0]["points"] > 100
    assert not r[30]["blocked"] and not r[-30]["blocked"]
    assert r[30]["distance_m"] is None


def test_synthetic_floor_only_is_clear_with_auto_mount(tmp_path: Path) -> None:
    f = box_frame([], height_m=0.4, pitch_rad=np.radians(15.0))
    path = tmp_path / "floor.png"
    assert cv2.imwrite(str(path), f["depth_mm"])
    r = check_json(
        path, "--intrinsics", f"{f['fx']},{f['fy']},{f['cx']},{f['cy']}", "--mount", "auto"
    )
    m = r["mount"]
    assert abs(m["height_m"] - 0.4) < 0.01 and abs(m["pitch_deg"] - 15.0) < 0.3
    assert abs(m["roll_deg"]) < 0.3
    assert not any(h["blocked"] for h in r["headings"])


def test_mcap_frame_at_time(tmp_path: Path) -> None:
    rec = tmp_path / "run.mcap"
    t0 = 1_700_000_000 * 10**9
    with open(rec, "wb") as out:
        w = KeyWriter(out)
        for k, boxes in enumerate(([], [BOX_AHEAD])):  # the box appears after 1 s
            frame = box_frame(boxes, stamp_ns=t0 + k * 10**9, seq=k)
            w.add("kinbot/r1/depth", codec.encode(frame), t0 + k * 10**9)
        w.finish()
    early = by_deg(check_json("--mcap", rec, "--at", "0"))
    late = by_deg(check_json("--mcap", rec, "--at", "0.5"))
    assert not early[0]["blocked"]
    assert late[0]["blocked"] and abs(late[0]["distance_m"] - 2.0) < 0.03


def no_floor_png(tmp_path: Path) -> Path:
    path = tmp_path / "empty.png"
    cv2.imwrite(str(path), np.zeros((48, 64), dtype=np.uint16))
    return path


def eight_bit_png(tmp_path: Path) -> Path:
    path = tmp_path / "eight.png"
    cv2.imwrite(str(path), np.full((48, 64), 100, dtype=np.uint8))
    return path


BAD = {
    "missing file": lambda t: [t / "nothing.png"],
    "not 16-bit": lambda t: [eight_bit_png(t)],
    "PCD without x y z": lambda t: [DATA / "broken" / "pcd" / "no_xyz.pcd"],
    "truncated PCD": lambda t: [DATA / "broken" / "pcd" / "truncated.pcd"],
    "no floor for auto": lambda t: [no_floor_png(t), "--mount", "auto"],
    "bad headings": lambda t: [TUM, "--headings", "30:-30:5"],
    "bad intrinsics": lambda t: [TUM, "--intrinsics", "520,521,325"],
    "bad mount": lambda t: [TUM, "--mount", "0.3,120"],
    "bad depth scale": lambda t: [TUM, "--depth-scale", "-1"],
    "missing MCAP": lambda t: ["--mcap", t / "none.mcap"],
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_with_one_line(case: str, tmp_path: Path) -> None:
    r = check(*BAD[case](tmp_path))
    assert r.returncode == 2, (case, r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("check: ") and "Traceback" not in r.stderr
    assert r.stdout == ""
