"""The fleet's give-way rule (services/planner/yielding.py, giveway.py) on hand-made grids: when
two paths meet head-on, where the robot that gives way waits, and who gives way to whom."""

from __future__ import annotations

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, GridMap
from services.planner.giveway import GiveWay
from services.planner.yielding import (
    Other,
    YieldOptions,
    ahead_of,
    meets_head_on,
    off_way,
    path_lengths,
    sample,
    yield_spot,
)

RES = 0.05
RADIUS = 0.27
OPTS = YieldOptions()


def grid_of(*rects: tuple[float, float, float, float], w: float = 10.0, h: float = 5.0) -> GridMap:
    """Free rectangles (x0, y0, x1, y1) in metres on an occupied grid from (-0.5, -0.5)."""
    occ = np.full((round(h / RES), round(w / RES)), OCCUPIED, np.int8)
    for x0, y0, x1, y1 in rects:
        rows = slice(round((y0 + 0.5) / RES), round((y1 + 0.5) / RES))
        occ[rows, round((x0 + 0.5) / RES) : round((x1 + 0.5) / RES)] = FREE
    return GridMap(occ, RES, (-0.5, -0.5))


# worlds/corridor_bay.yaml: a 7 m dead-end corridor 1.2 m wide, a 1.5 x 1.1 m bay to its north
BAY = grid_of((0.0, 0.0, 7.0, 1.2), (4.2, 1.2, 5.7, 2.3))
# the same corridor opening at its east end into a 2 x 3 m room
ROOM = grid_of((0.0, 0.0, 7.0, 1.2), (7.0, 0.0, 9.0, 3.0))


def line(*pts: tuple[float, float]) -> np.ndarray:
    return np.asarray(pts, np.float64)


def test_opposite_paths_in_a_corridor_meet_head_on_the_others_do_not():
    east, west = line((0.6, 0.6), (6.4, 0.6)), line((6.4, 0.6), (0.6, 0.6))
    assert meets_head_on(west, east) == pytest.approx((6.4, 0.6))
    assert meets_head_on(east, line((2.0, 0.6), (6.0, 0.6))) is None  # following
    assert meets_head_on(east, line((6.4, 1.2), (0.6, 1.2))) is None  # 0.6 m aside
    assert meets_head_on(east, line((3.0, -2.0), (3.0, 2.0))) is None  # crossing
    # the part of the other's path already behind it does not count
    other = ahead_of([[0.6, 0.6], [6.4, 0.6]], (5.0, 0.6))
    assert meets_head_on(line((4.0, 0.6), (0.6, 0.6)), other) is None
    assert meets_head_on(line((5.5, 0.6), (0.6, 0.6)), other) is not None


def test_off_way_measures_from_the_robot_and_the_rest_of_its_path():
    r1 = Other("r1", (1.0, 0.6), ahead_of([[0.0, 0.6], [6.0, 0.6]], (1.0, 0.6)))
    assert off_way((3.0, 1.3), r1) == pytest.approx(0.7)
    assert off_way((0.0, 0.6), r1) == pytest.approx(1.0)  # behind it: from the robot itself
    assert off_way((7.0, 0.6), r1) == pytest.approx(1.0)  # past its goal


def test_sample_spacing_directions_and_arc_length():
    pts, dirs, s = sample(line((0, 0), (1, 0), (1, 0), (1, 0.5)), 0.1)
    assert s[-1] == pytest.approx(1.5) and np.allclose(pts[-1], (1, 0.5))
    assert np.all(np.diff(s) <= 0.1 + 1e-9) and np.allclose(np.hypot(*dirs.T), 1)
    one, d1, s1 = sample(line((2, 3)), 0.1)
    assert one.shape == (1, 2) and not d1.any() and s1[0] == 0


def test_path_lengths_are_8_connected_and_stop_at_walls_and_at_the_limit():
    nav = np.ones((5, 5), bool)
    nav[:4, 2] = False  # a wall with a gap at the top row
    d = path_lengths(nav, 0, 0, 100.0)
    assert d[0, 1] == 1 and d[1, 1] == pytest.approx(np.sqrt(2))
    assert np.isfinite(d[0, 4]) and d[0, 4] > 8  # round the wall
    assert np.isinf(path_lengths(nav, 0, 0, 3.0)[0, 4])


def check_spot(grid: GridMap, spot, start, other: Other) -> None:
    nav = grid.navigable(RADIUS)
    ix, iy = grid.world_to_cell(*spot)
    assert nav[iy, ix], spot
    pts, _, s = sample(np.vstack([[other.xy], other.ahead]), OPTS.step_m)
    d = np.hypot(*(pts - np.asarray(spot)).T)
    assert d.min() >= OPTS.clear_m, (spot, d.min())
    sx, sy = grid.world_to_cell(*start)
    ours = path_lengths(nav, sx, sy, 1e9)[iy, ix] * RES
    assert ours + OPTS.margin_m <= s[int(np.argmin(d))] + 1e-9  # there before the other


def test_the_robot_at_the_dead_end_waits_in_the_bay_when_it_gets_there_first():
    r1 = Other("r1", (0.6, 0.6), ahead_of([[0.6, 0.6], [6.2, 0.6]], (0.6, 0.6)))
    spot = yield_spot(BAY, BAY.navigable(RADIUS), (6.4, 0.6), [r1])
    # not on the clear_m line (y = 1.3) but deeper in, where pose error leaves room
    assert spot is not None and 4.2 < spot[0] < 5.7 and spot[1] >= 1.7, spot
    check_spot(BAY, spot, (6.4, 0.6), r1)


def test_the_spot_leaves_room_to_turn_in_place_when_asked_to():
    r1 = Other("r1", (0.6, 0.6), ahead_of([[0.6, 0.6], [6.2, 0.6]], (0.6, 0.6)))
    turn = BAY.navigable(0.361)  # the footprint's farthest corner from its rotation centre
    spot = yield_spot(BAY, BAY.navigable(RADIUS), (6.4, 0.6), [r1], room=turn)
    assert spot is not None and 4.2 + 0.361 <= spot[0] <= 5.7 - 0.361, spot
    ix, iy = BAY.world_to_cell(*spot)
    assert turn[iy, ix]
    check_spot(BAY, spot, (6.4, 0.6), r1)


def test_no_spot_when_the_other_robot_reaches_the_bay_first_and_the_corridor_is_a_dead_end():
    r1 = Other("r1", (3.6, 0.6), ahead_of([[0.6, 0.6], [6.2, 0.6]], (3.6, 0.6)))
    assert yield_spot(BAY, BAY.navigable(RADIUS), (6.4, 0.6), [r1]) is None


def test_with_a_room_behind_it_the_robot_backs_into_the_room_off_the_others_way():
    r1 = Other("r1", (3.6, 0.6), ahead_of([[0.6, 0.6], [8.0, 0.6]], (3.6, 0.6)))
    spot = yield_spot(ROOM, ROOM.navigable(RADIUS), (6.0, 0.6), [r1])
    assert spot is not None and spot[0] > 7.0 and spot[1] >= 1.3, spot
    check_spot(ROOM, spot, (6.0, 0.6), r1)


def test_seeded_random_meetings_give_spots_off_the_path_reached_first():
    rng = np.random.default_rng(7)
    found = 0
    for _ in range(12):
        x1, x2 = rng.uniform(0.5, 2.5), rng.uniform(5.9, 6.5)
        r1 = Other("r1", (x1, 0.6), ahead_of([[x1, 0.6], [6.6, 0.6]], (x1, 0.6)))
        spot = yield_spot(BAY, BAY.navigable(RADIUS), (x2, 0.6), [r1])
        if spot is not None:
            found += 1
            check_spot(BAY, spot, (x2, 0.6), r1)
    assert found == 12  # the bay is always nearer r2 here


def nav_state(state: str, gid: str) -> dict:
    return {
        "stamp_ns": 1,
        "state": state,
        "goal": [0.0, 0.0],
        "goal_id": gid,
        "segment": 0,
        "segments": 1,
        "progress": 0.0,
        "reason": "",
    }


def path(waypoints: list[list[float]], gid: str) -> dict:
    return {
        "stamp_ns": 1,
        "goal_id": gid,
        "status": "OK",
        "message": "",
        "waypoints": waypoints,
        "raw_length_m": 0.0,
        "length_m": 0.0,
        "map_version": 0,
        "time_ms": 0.0,
    }


def fleet() -> GiveWay:
    g = GiveWay(["r1", "r2"], OPTS)
    g.on_pose("r1", 0.6, 0.6)
    g.on_pose("r2", 6.4, 0.6)
    g.on_nav("r1", nav_state("driving", "a"))
    g.on_nav("r2", nav_state("driving", "b"))
    g.on_path("r1", path([[0.6, 0.6], [6.2, 0.6]], "a"))
    g.on_path("r2", path([[6.4, 0.6], [0.8, 0.6]], "b"))
    return g


def test_the_lower_ranked_robot_gives_way_the_higher_ranked_one_is_never_held():
    g = fleet()
    r2 = g.ahead("r2")
    assert r2 is not None and g.blocker("r2", r2) is not None
    r1 = g.ahead("r1")
    assert r1 is not None and g.blocker("r1", r1) is None  # nobody ranks above r1


def test_a_robot_that_stopped_driving_or_drives_another_goal_holds_no_one():
    g = fleet()
    r2 = g.ahead("r2")
    assert r2 is not None
    g.on_nav("r1", nav_state("arrived", "a"))
    assert g.blocker("r2", r2) is None
    g.on_nav("r1", nav_state("driving", "c"))  # a new goal, its path not seen yet
    assert g.blocker("r2", r2) is None
    # still localising: its path was planned from a pose that may be far off
    g.on_nav("r1", nav_state("localising", "a"))
    assert g.blocker("r2", r2) is None
    g.on_nav("r1", nav_state("planning", "a"))
    assert g.blocker("r2", r2) is not None


def test_the_waiting_robot_is_let_go_once_the_other_has_gone_by():
    g = fleet()
    g.wait("r2", "r1", (5.0, 1.5))
    way_on = ahead_of([[5.0, 1.5], [5.0, 0.6], [0.8, 0.6]], (5.0, 1.5))
    assert g.still_blocked("r2", way_on) is not None  # r1 still west of the bay
    g.on_pose("r1", 5.2, 0.6)
    assert g.still_blocked("r2", way_on) is not None  # level with the bay's mouth
    g.on_pose("r1", 5.8, 0.6)
    assert g.still_blocked("r2", way_on) is None  # gone by
    g.release("r2")
    assert g.spot("r2") is None


def test_a_higher_ranked_robot_giving_way_to_a_lower_one_does_not_hold_it():
    g = fleet()
    g.wait("r1", "r2", (1.0, 1.5))  # r2 had nowhere to go, so r1 gives way
    r2 = g.ahead("r2")
    assert r2 is not None and g.blocker("r2", r2) is None
