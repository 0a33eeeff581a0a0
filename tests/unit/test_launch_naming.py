"""The launcher never gives two launches, or a launch and an old recording, the same name."""

from __future__ import annotations

import subprocess

import pytest

from common.errors import ConfigError
from services.launch.naming import fresh_recording, parse_links
from tests.support import PY, ROOT

PICK = "import sys; from services.launch.naming import fresh_recording; print(fresh_recording(sys.argv[1]))"


def test_two_launches_at_once_get_different_names(tmp_path):
    kids = [
        subprocess.Popen(
            [PY, "-c", PICK, str(tmp_path)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        for _ in range(4)
    ]
    names = [k.communicate(timeout=120)[0].strip() for k in kids]
    assert all(k.returncode == 0 for k in kids)
    assert len(set(names)) == 4, names
    assert all(n.startswith(f"{tmp_path}/up-") and n.endswith(".mcap") for n in names), names


def test_a_name_with_a_file_of_any_part_is_never_reused(tmp_path):
    first = fresh_recording(tmp_path)
    first.write_bytes(b"")  # what a recorder creates first
    second = fresh_recording(tmp_path)
    assert second != first and not second.exists()
    first.unlink()
    first.with_name(first.stem + ".1.mcap").write_bytes(b"")  # only a later part is left
    third = fresh_recording(tmp_path)
    assert third != first and not list(tmp_path.glob(f"{third.stem}.*"))


def test_a_fresh_simulator_drops_the_last_runs_pose_and_goal_but_keeps_the_map_patches(tmp_path):
    from services.launch.__main__ import forget_robot_state

    for sub, name in (("localiser", "localiser-r1.json"), ("navigator", "goal-r1.json")):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / name).write_text("{}")
    (tmp_path / "map").mkdir()
    (tmp_path / "map" / "patches.jsonl").write_text("{}\n")
    assert forget_robot_state(tmp_path) == ["localiser", "navigator"]
    assert not (tmp_path / "localiser").exists() and not (tmp_path / "navigator").exists()
    assert (tmp_path / "map" / "patches.jsonl").read_text() == "{}\n"
    assert forget_robot_state(tmp_path) == []  # nothing left to drop


def test_the_offboard_link_names_one_endpoint_per_robot():
    assert parse_links("tls/10.0.0.5:7448", ["r1"]) == {"r1": "tls/10.0.0.5:7448"}
    both = parse_links("r2=tls/b:7448, r1=tls/a:7448", ["r1", "r2"])
    assert both == {"r1": "tls/a:7448", "r2": "tls/b:7448"}
    for text, why in [
        ("tls/a:7448", "name the robot"),
        ("r1=tls/a:7448", "no endpoint for r2"),
        ("r1=tls/a:7448,r1=tls/b:7448,r2=tls/c:7448", "given twice"),
        ("r1=tls/a:7448,r3=tls/c:7448", "r3 is not one of"),
    ]:
        with pytest.raises(ConfigError, match=why):
            parse_links(text, ["r1", "r2"])
