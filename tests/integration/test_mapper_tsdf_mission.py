"""A mission on the map the mapper made of a recorded drive (`python -m services.mapper tsdf`,
truth poses): the whole process graph in the simulator, the robot starting in room A, which the
drive saw, and arriving in the corridor through door A."""

from __future__ import annotations

from pathlib import Path

import pytest

from evaluation.demo.mission import MissionSpec, run_mission
from services.map_store.mapfolder import load_map_folder
from services.sim.frames import Rigid2D
from tests.tsdf_drive import ROBOT, drive, record, run_tsdf

START = (2.0, 2.6, 90.0)  # room A, where the drive made a full turn (m, m, deg)
GOAL = (2.05, 1.0)  # the corridor, through door A (m)


@pytest.mark.slow
def test_a_mission_on_the_tsdf_map_arrives(tmp_path: Path) -> None:
    rec = record(tmp_path / "drive.mcap", drive())
    out = tmp_path / "map"
    code, log = run_tsdf(
        tmp_path / "tsdf.log", "--recording", str(rec), "--out", str(out), "--robot", ROBOT
    )
    assert code == 0, log
    m = load_map_folder(out)
    gx, gy, _ = Rigid2D.world_to_map(out).apply(*GOAL)
    ix, iy = m.grid.world_to_cell(gx, gy)
    assert m.navigable[iy, ix], "the goal is not navigable in the TSDF map"
    world = tmp_path / "room_a_start.yaml"
    base = Path(__file__).resolve().parents[2] / "worlds" / "default.yaml"
    world.write_text(f"name: room_a_start\nbase: {base}\nstart_pose: {list(START)}\n")
    spec = MissionSpec(
        world=str(world),
        goal=GOAL,
        out_dir=tmp_path / "run",
        map_dir=out,
        prebuilt_map=True,
        actors_at_x=None,
        quiet=True,
    )
    s = run_mission(spec).score
    assert s.outcome == "arrived", s
    assert s.collisions == 0, s
    print(f"mission on the TSDF map: {s.time_s:.1f} s, {s.distance_m:.2f} m driven, {s}")
