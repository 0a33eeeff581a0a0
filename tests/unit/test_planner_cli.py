"""`python -m services.planner plan`: JSON output, text output, PNG, exit codes."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, GridMap, save_map_server
from common.paths import ROOT
from services.planner import PlanOptions, plan
from services.planner.__main__ import main
from services.planner.cli import EXIT_BAD_INPUT, EXIT_CODES
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"


@pytest.fixture()
def two_rooms(tmp_path: Path) -> Path:
    """A folder with map.yaml: two 2.8 x 2.8 m rooms joined by a 1 m door, 0.1 m cells,
    origin (-1, -1); and a closed third room at the east end."""
    occ = np.full((30, 90), OCCUPIED, np.int8)
    occ[1:29, 1:29] = FREE
    occ[1:29, 31:59] = FREE
    occ[10:20, 29:31] = FREE  # the door
    occ[1:29, 61:89] = FREE  # closed off
    save_map_server(GridMap(occ, 0.1, (-1.0, -1.0)), tmp_path / "site", "map")
    return tmp_path / "site"


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict]:
    code = main(["plan", *args, "--json"])
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    return code, json.loads(lines[0])


def test_json_matches_the_library_result(two_rooms: Path, capsys: pytest.CaptureFixture) -> None:
    code, out = run_json(capsys, "--map", str(two_rooms), "--from=-0.5,-0.5", "--to", "4.5,1.5")
    assert code == 0
    assert out["status"] == "OK"
    assert set(out) >= {"status", "length_m", "time_ms", "waypoints", "raw_length_m"}
    assert out["waypoints"][0] == [-0.5, -0.5] and out["waypoints"][-1] == [4.5, 1.5]
    from services.planner.cli import load_map

    lib = plan(load_map(two_rooms), (-0.5, -0.5), (4.5, 1.5), PlanOptions())
    assert out["waypoints"] == lib.waypoints
    assert out["length_m"] == pytest.approx(lib.length_m)
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(out["waypoints"]))
    assert out["length_m"] == pytest.approx(length)
    assert out["time_ms"] > 0


def test_options_reach_the_planner(two_rooms: Path, capsys: pytest.CaptureFixture) -> None:
    args = ["--map", str(two_rooms / "map.yaml"), "--from=-0.5,-0.5", "--to", "4.5,1.5"]
    _, los = run_json(capsys, *args)
    _, raw = run_json(capsys, *args, "--smoother", "none", "--clearance-weight", "0")
    _, grad = run_json(capsys, *args, "--smoother", "gradient", "--heuristic", "euclidean")
    _, coarse = run_json(capsys, *args, "--resolution", "0.2", "--radius", "0.1")
    assert len(raw["waypoints"]) > len(los["waypoints"])
    assert len(grad["waypoints"]) > len(los["waypoints"])  # a curve through every point
    assert raw["length_m"] == pytest.approx(raw["raw_length_m"])
    assert coarse["status"] == "OK" and coarse["length_m"] > 0


@pytest.mark.parametrize(
    ("frm", "to", "status"),
    [
        ("-0.5,-0.5", "20,1", "OUT_OF_MAP"),
        ("-0.95,-0.95", "1,1", "START_OCCUPIED"),  # in the outer wall
        ("1,1", "1.95,1.5", "GOAL_OCCUPIED"),  # in the wall between the rooms
        ("1,1", "6.5,1", "NO_PATH"),  # the closed room
    ],
)
def test_errors_give_status_message_and_exit_code(
    two_rooms: Path, capsys: pytest.CaptureFixture, frm: str, to: str, status: str
) -> None:
    code, out = run_json(capsys, "--map", str(two_rooms), f"--from={frm}", "--to", to)
    assert out["status"] == status and out["message"] and out["waypoints"] == []
    assert code == EXIT_CODES[status] != 0
    # the text form says the same on stderr
    code = main(["plan", "--map", str(two_rooms), f"--from={frm}", "--to", to])
    err = capsys.readouterr().err
    assert code == EXIT_CODES[status] and err.startswith(f"{status}: ")


def test_snap_tolerance(two_rooms: Path, capsys: pytest.CaptureFixture) -> None:
    code, out = run_json(
        capsys,
        "--map",
        str(two_rooms),
        "--from=-0.95,-0.95",
        "--to",
        "1,1",
        "--snap-tolerance",
        "0.5",
    )
    assert code == 0 and out["start_snapped"] and out["waypoints"][0] != [-0.95, -0.95]


def test_bad_input_is_named(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code, out = run_json(
        capsys, "--map", str(tmp_path / "nowhere.yaml"), "--from", "0,0", "--to", "1,1"
    )
    assert code == EXIT_BAD_INPUT and out["status"] == "BAD_INPUT"
    assert "nowhere.yaml" in out["message"]
    with pytest.raises(SystemExit) as e:
        main(["plan", "--map", "x", "--from", "1;2", "--to", "1,1"])
    assert e.value.code == 2
    assert "expected X,Y" in capsys.readouterr().err


def test_png_shows_map_raw_and_smoothed_paths(
    two_rooms: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    png = tmp_path / "plan.png"
    code = main(
        [
            "plan",
            "--map",
            str(two_rooms),
            "--from=-0.5,-0.5",
            "--to",
            "4.5,1.5",
            "--png",
            str(png),
            "--clearance-weight",
            "0",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0 and text.startswith("OK: ")
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 30 and img.shape[1] > 90
    colours = {tuple(int(v) for v in c) for c in img.reshape(-1, 3)}
    assert (40, 40, 220) in colours  # raw path, red
    assert (40, 170, 40) in colours  # smoothed path, green
    assert (0, 0, 0) in colours  # walls


def test_module_entry_point_on_the_real_office_map() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.planner",
            "plan",
            "--map",
            str(WILLOW),
            "--from",
            "4.95,19.95",
            "--to",
            "27.15,1.15",
            "--json",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "OK" and 40 < out["length_m"] < 100


def test_gradient_violation_is_reported_and_drawn(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    # a tight corner that strong smoothing pulls into the wall
    occ = np.full((40, 40), OCCUPIED, np.int8)
    occ[2:5, 2:36] = FREE
    occ[2:36, 33:36] = FREE
    save_map_server(GridMap(occ, 0.1), tmp_path, "map")
    png = tmp_path / "g.png"
    args = [
        "plan",
        "--map",
        str(tmp_path),
        "--from",
        "0.25,0.35",
        "--to",
        "3.45,3.45",
        "--radius",
        "0",
        "--clearance-weight",
        "0",
        "--gradient-weights",
        "0.02,0.45",
        "--smoother",
        "gradient",
    ]
    code = main([*args, "--png", str(png), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == EXIT_CODES["SMOOTHING_VIOLATION"]
    assert out["status"] == "SMOOTHING_VIOLATION" and "line-of-sight" in out["message"]
    img = cv2.imread(str(png))
    assert img is not None
    colours = {tuple(int(v) for v in c) for c in img.reshape(-1, 3)}
    assert (220, 90, 30) in colours and (0, 0, 255) in colours  # refused path, its bad cells
    assert main([*args[:-1], "los"]) == 0
    capsys.readouterr()


def test_resolution_must_be_coarser(two_rooms: Path, capsys: pytest.CaptureFixture) -> None:
    code, out = run_json(
        capsys, "--map", str(two_rooms), "--from", "1,1", "--to", "1.5,1", "--resolution", "0.05"
    )
    assert code == EXIT_BAD_INPUT and "--resolution" in out["message"]
