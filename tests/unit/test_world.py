"""World files: loading, validation errors, ground-truth maps, collision check."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import fastjsonschema
import numpy as np
import pytest
import yaml

from common.gridmap import FREE, OCCUPIED
from services.sim import world as world_mod
from services.sim.world import (
    WorldError,
    build_world,
    ground_truth_map,
    list_worlds,
    load_world,
    obstacle_map,
)
from services.sim.world_collision import Footprint, check_collision

RES = 0.05


def cell(grid, x, y):
    ix, iy = grid.world_to_cell(x, y)
    return int(grid.occ[iy, ix])


@pytest.fixture(scope="module")
def default():
    return load_world("default")


@pytest.fixture(scope="module")
def gt(default):
    return ground_truth_map(default, RES)


@pytest.mark.parametrize("path", list_worlds(), ids=lambda p: p.stem)
def test_every_world_file_loads_and_has_reachable_floor(path):
    w = load_world(path)
    g = ground_truth_map(w, 0.1)
    assert (g.occ == FREE).sum() * 0.01 > 2.0  # m²; the smallest, small_room, has 2.8
    mesh = w.static_mesh()
    assert len(mesh.triangles) > 100
    if w.start_pose is not None:
        assert cell(g, *w.start_pose[:2]) == FREE, "start pose must be reachable"


@pytest.mark.parametrize("path", list_worlds(), ids=lambda p: p.stem)
def test_the_fast_world_check_and_the_reference_one_agree_on_every_world(path):
    """Worlds are checked by fastjsonschema; jsonschema (which says where a mistake is) only
    runs on a failure: both must take every world file, and refuse a broken one alike."""
    data = yaml.safe_load(Path(path).read_text())
    world_mod._fast_check()(data)
    assert not list(world_mod._validator().iter_errors(data))
    broken = {**data, "floor": {"outline": "nowhere"}}
    with pytest.raises(fastjsonschema.JsonSchemaException):
        world_mod._fast_check()(broken)
    assert list(world_mod._validator().iter_errors(broken))


def test_there_are_at_least_three_worlds_and_a_mission():
    names = {p.stem for p in list_worlds()}
    assert {"default", "office_loop", "cluttered", "default_mission"} <= names


def test_default_world_resembles_the_thesis_site(default, gt):
    assert 75 <= default.floor_area_m2() <= 85
    free_m2 = (obstacle_map(default, RES).occ == FREE).sum() * RES**2
    reach_m2 = (gt.occ == FREE).sum() * RES**2
    # walls and furniture take some of the floor, the robot's radius much more of the rest
    assert 55 < free_m2 < default.floor_area_m2()
    assert 30 < reach_m2 < free_m2
    assert all(0.8 <= d.width <= 1.0 for d in default.doorways)


def test_doorways_are_passable_and_walls_are_not(default, gt):
    for d in default.doorways:
        assert cell(gt, *d.at) == FREE, d.name
    # the wall beside a doorway, and the wall between rooms B and C, block
    assert cell(gt, 2.0 + 0.9, 1.6) == OCCUPIED
    assert cell(gt, 8.0, 4.0) == OCCUPIED
    # one connected region holds the corridor and all three rooms
    for x, y in [(1.0, 0.8), (11.0, 0.8), (1.0, 3.0), (6.0, 3.5), (10.0, 3.5)]:
        assert cell(gt, x, y) == FREE, (x, y)


def test_things_the_robot_fits_under_and_does_not(default, gt):
    obs = obstacle_map(default, RES)
    # meeting table (1.6 x 0.9, top 0.74 m): the robot fits between its legs
    assert cell(gt, 2.0, 4.4) == FREE
    assert cell(obs, 2.0 - 0.775, 4.4 - 0.425) == OCCUPIED  # a leg
    # a wall shelf 0.5 m above the floor is above the robot: free space under it
    assert cell(obs, 7.75, 3.6) == FREE
    # stool: only the legs block, but its 0.37 m gap is too narrow for the robot
    assert cell(obs, 5.2, 3.0) == FREE
    assert cell(gt, 5.2, 3.0) == OCCUPIED
    # sofa (0.45 m tall box on the floor) blocks
    assert cell(obs, 2.6, 6.15) == OCCUPIED


def test_clearance_height_decides_what_the_robot_passes_under(default):
    low = obstacle_map(default, RES, clearance_m=0.45)
    high = obstacle_map(default, RES, clearance_m=0.6)
    assert cell(low, 7.75, 3.6) == FREE
    assert cell(high, 7.75, 3.6) == OCCUPIED


def test_mission_actors_enter_the_ground_truth_only_at_their_time():
    w = load_world("default_mission")
    assert len(w.actors) == 2
    assert len(w.solids) == len(load_world("default").solids)
    box_xy = (8.5, 0.5)
    assert cell(obstacle_map(w, RES, t=10.0), *box_xy) == FREE
    assert cell(obstacle_map(w, RES, t=25.0), *box_xy) == OCCUPIED
    assert cell(obstacle_map(w, RES), *box_xy) == FREE  # no t: static world only


def test_person_walks_the_polyline_at_its_speed():
    w = load_world("default_mission")
    walker = next(a for a in w.actors if a.name == "walker")
    assert walker.position_at(0.0)[:2] == pytest.approx((6.0, 3.2))  # waits at the start
    x, y, heading = walker.position_at(5.0 + 1.2)
    assert (x, y) == pytest.approx((6.0, 2.0))
    assert heading == pytest.approx(-math.pi / 2)
    assert walker.position_at(5.0 + 2.4 + 1.0)[:2] == pytest.approx((7.0, 0.8))
    assert walker.position_at(1000.0)[:2] == pytest.approx((10.0, 3.2))  # stays at the end


def test_looping_person_returns_to_the_start():
    w = load_world("office_loop")
    p = w.actors[0]
    route = np.vstack([p.path, p.path[:1]])
    perimeter = float(np.hypot(*np.diff(route, axis=0).T).sum())
    assert p.position_at(perimeter / p.speed)[:2] == pytest.approx(tuple(p.path[0]), abs=1e-6)
    assert p.position_at(0.5 * perimeter / p.speed)[:2] == pytest.approx((12.8, 7.4), abs=1e-6)


# ------------------------------------------------------------------ collision


def test_collision_footprint_is_asymmetric_about_the_rotation_centre(default):
    # west outer wall inner face at x = 0.075
    fp = Footprint()
    assert check_collision(default, 0.075 + 0.06, 0.8, 0.0) == []  # rear 0.05 m clears
    hits = check_collision(default, 0.075 + 0.26, 0.8, math.pi)  # front 0.30 m does not
    assert [h.group for h in hits] == ["wall"] and hits[0].name.startswith("outer")
    longer = Footprint(front_m=0.30, rear_m=0.40)
    assert check_collision(default, 0.075 + 0.30, 0.8, 0.0, footprint=longer)
    assert fp.width_m == pytest.approx(0.40)


def test_collision_with_table_legs_but_not_under_the_top(default):
    assert check_collision(default, 2.0, 4.4, 0.0) == []  # under the meeting table
    hits = check_collision(default, 2.0 - 0.775, 4.4 - 0.425, 0.0)
    assert {h.name for h in hits} == {"meeting_table.leg0"}
    assert check_collision(default, 7.55, 3.6, 0.0) == []  # under the wall shelf


def test_collision_with_an_actor_only_when_it_is_there():
    w = load_world("default_mission")
    assert check_collision(w, 8.5, 0.8, 0.0, t=3.0) == []
    assert [h.name for h in check_collision(w, 8.5, 0.8, 0.0, t=25.0)] == ["parcel"]
    x, y, _ = next(a for a in w.actors if a.name == "walker").position_at(8.0)
    assert [h.group for h in check_collision(w, x + 0.3, y, math.pi, t=8.0)] == ["actor"]


def test_leaving_the_floor_outline_is_a_hit():
    w = build_world({"floor": {"outline": [[0, 0], [4, 0], [4, 4], [0, 4]]}})
    assert check_collision(w, 2.0, 2.0, 0.0) == []
    assert [h.name for h in check_collision(w, 3.8, 2.0, 0.0)] == ["outline"]


# ------------------------------------------------------------------ bad files


def write(tmp_path: Path, text: str, name: str = "w.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


GOOD_HEAD = """\
name: t
floor:
  outline: [[0, 0], [4, 0], [4, 4], [0, 4]]
"""


def test_bad_field_error_names_the_line_and_field(tmp_path):
    p = write(
        tmp_path,
        GOOD_HEAD
        + """\
walls:
  - points: [[0, 0], [4, 0]]
  - points: [[0, 0], [0, 4]]
    thickness: thick
""",
    )
    with pytest.raises(WorldError) as e:
        load_world(p)
    msg = str(e.value)
    assert f"{p}:7" in msg and "walls[1].thickness" in msg and "number" in msg


def test_bad_furniture_item_error_is_precise(tmp_path):
    p = write(
        tmp_path,
        GOOD_HEAD
        + """\
furniture:
  - {type: table, center: [1, 1], size: [1, 1], height: 0.7}
  - type: box
    center: [2, 2]
    size: [1, 1]
""",
    )
    with pytest.raises(WorldError) as e:
        load_world(p)
    assert str(e.value) == f"{p}:8: furniture[1].size must have at least 3 items, got 2"
    p2 = write(tmp_path, GOOD_HEAD + "furniture:\n  - {type: sofa, center: [1, 1]}\n", "b.yaml")
    with pytest.raises(WorldError) as e:
        load_world(p2)
    assert str(e.value) == (
        f"{p2}:5: furniture[0].type must be one of 'box', 'cylinder', 'table', got 'sofa'"
    )


ACTORS = """\
actors:
  - {type: person, path: [[0, 0], [1, 1]], speed: 1}
  - {type: box, center: [1, 1], size: [1, 1, 1], appear_time: 3}
  - type: person
"""


@pytest.mark.parametrize(
    ("item", "error"),
    [
        # wrong type inside the definition the item's type selects (a person, not a box)
        (
            "    speed: 1\n    path:\n      - [0, 0]\n      - [1, north]\n",
            ":11: actors[2].path[1][1] must be a number, got 'north'",
        ),
        (
            "    speed: 1\n    path:\n      - [0, 0]\n      - 1\n",
            ":11: actors[2].path[1] must be a list, got 1",
        ),
        ("    path: [[0, 0], [1, 1]]\n", ":7: actors[2].speed is required"),
        (
            "    path: [[0, 0], [1, 1]]\n    speed: 1\n    colour: red\n",
            ":10: actors[2].colour: unknown field (expected one of after_end, before_start, height,"
            " loop, name, path, radius, speed, start_time, type)",
        ),
        (
            "    path: [[0, 0], [1, 1]]\n    speed: -1\n",
            ":9: actors[2].speed must be > 0, got -1",
        ),
    ],
)
def test_hand_written_actor_mistakes_name_the_line_the_field_and_the_fault(tmp_path, item, error):
    p = write(tmp_path, GOOD_HEAD + ACTORS + item)
    with pytest.raises(WorldError) as e:
        load_world(p)
    assert str(e.value) == f"{p}{error}"


def test_unknown_key_missing_floor_and_yaml_syntax(tmp_path):
    with pytest.raises(WorldError, match=r"w\.yaml:4: walz: unknown field \(expected one of"):
        load_world(write(tmp_path, GOOD_HEAD + "walz: []\n"))
    with pytest.raises(WorldError, match="floor"):
        load_world(write(tmp_path, "name: x\nwalls: []\n", "c.yaml"))
    with pytest.raises(WorldError, match=r"d\.yaml:4: not valid YAML.*sequence at line 3"):
        load_world(write(tmp_path, "name: x\nfloor:\n  outline: [[0, 0]\n", "d.yaml"))
    with pytest.raises(WorldError, match="no such world file"):
        load_world(tmp_path / "nope.yaml")


def test_doorway_on_no_wall_is_an_error(tmp_path):
    p = write(
        tmp_path,
        GOOD_HEAD
        + """\
walls:
  - points: [[0, 2], [4, 2]]
doorways:
  - {name: lost, at: [1, 1], width: 0.9}
""",
    )
    with pytest.raises(WorldError, match=r"doorways\[0\] \(lost\).*no wall"):
        load_world(p)


def test_base_file_is_extended(tmp_path):
    write(
        tmp_path,
        GOOD_HEAD + "furniture:\n  - {type: box, center: [1, 1], size: [1, 1, 1]}\n",
        "base.yaml",
    )
    p = write(
        tmp_path,
        """\
base: base.yaml
name: child
furniture:
  - {type: cylinder, center: [3, 3], radius: 0.2, height: 1}
""",
        "child.yaml",
    )
    w = load_world(p)
    assert w.name == "child" and [s.kind for s in w.solids] == ["box", "cylinder"]


def test_collision_agrees_with_dense_point_sampling(default):
    """Any solid that a sample point of the footprint falls in must be reported (seeded)."""
    from services.sim.world_collision import CollisionChecker
    from services.sim.world_geometry import points_in_polygon

    checker = CollisionChecker(default)
    fp = checker.footprint
    rng = np.random.default_rng(42)
    gx, gy = np.meshgrid(
        np.linspace(-fp.rear_m, fp.front_m, 15), np.linspace(-fp.width_m / 2, fp.width_m / 2, 17)
    )
    local = np.stack([gx.ravel(), gy.ravel()], axis=1)
    low = [s for s in default.solids if s.z0 < fp.height_m]
    n_hits = 0
    for _ in range(300):
        x, y, th = rng.uniform(0, 12), rng.uniform(0, 6.6), rng.uniform(-math.pi, math.pi)
        c, s_ = math.cos(th), math.sin(th)
        pts = local @ np.array([[c, s_], [-s_, c]]) + (x, y)
        names = {h.name for h in checker.check(x, y, th)}
        for solid in low:
            if solid.kind == "cylinder":
                inside = np.hypot(pts[:, 0] - solid.cx, pts[:, 1] - solid.cy) < solid.radius
            else:
                inside = points_in_polygon(pts, solid.footprint())
            if inside.any():
                assert solid.name in names, (x, y, th, solid.name)
        if not points_in_polygon(pts, default.outline).all():
            assert "outline" in names
        n_hits += bool(names)
    assert 30 < n_hits < 290  # the sample covers both outcomes


def test_office_loop_has_a_loop():
    """Cutting the ring corridor once leaves its two sides connected the other way round."""
    from scipy import ndimage

    g = ground_truth_map(load_world("office_loop"), 0.1)
    free = g.occ == FREE
    ix, _ = g.world_to_cell(7.0, 0.0)
    _, iy_core = g.world_to_cell(0.0, 2.5)
    free[:iy_core, ix - 2 : ix + 3] = False  # block the south corridor at x = 7
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
    a, b = g.world_to_cell(5.0, 1.2), g.world_to_cell(9.0, 1.2)
    assert labels[a[1], a[0]] != 0 and labels[a[1], a[0]] == labels[b[1], b[0]]


def test_collision_message_matches_its_schema(default):
    from common import schemas
    from services.sim.world_collision import collision_message

    hits = check_collision(default, 0.2, 0.8, math.pi)
    msg = collision_message(hits, 123, 0.2, 0.8, math.pi)
    schemas.get("Collision").validate(msg)
    assert msg["what"].startswith("wall outer")
