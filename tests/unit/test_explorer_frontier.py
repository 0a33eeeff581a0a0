"""Frontiers on hand-drawn grids: the nearest reachable one wins, a frontier behind a wall or
through a gap narrower than the robot is not offered, small specks and given-up spots are
ignored, and a fully known room has none."""

from __future__ import annotations

import math

import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from services.explorer.frontier import FrontierParams, find_frontiers, frontier_cells, steps_from

RES = 0.05


def room(w_m: float = 6.0, h_m: float = 4.0) -> np.ndarray:
    """A walled room, all known (cells: rows = y)."""
    occ = np.full((round(h_m / RES), round(w_m / RES)), FREE, np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    return occ


def test_a_known_room_has_no_frontier() -> None:
    g = GridMap(room(), RES)
    assert not frontier_cells(g).any()
    assert find_frontiers(g, (1.0, 1.0), FrontierParams()) == []


def test_the_nearest_reachable_frontier_comes_first_and_faces_the_unknown() -> None:
    occ = room()
    occ[20:60, 100:119] = UNKNOWN  # an unknown part at the east end, x 5.0..5.95
    occ[20:60, 1:8] = UNKNOWN  # and one at the west end, x 0.05..0.4
    g = GridMap(occ, RES)
    found = find_frontiers(g, (4.0, 2.0), FrontierParams())
    assert len(found) == 2
    east, west = found
    assert east.goal[0] > 4.0 and west.goal[0] < 2.0
    assert east.path_m < west.path_m
    assert math.dist(east.goal, (5.0, 2.0)) <= FrontierParams().reach_m + RES
    assert east.look[0] > east.goal[0]  # the look point is on the unknown side
    assert not g.navigable(0.27)[g.occ == UNKNOWN].any()
    r, c = int(east.goal[1] / RES), int(east.goal[0] / RES)
    assert g.navigable(0.27)[r, c]  # the goal is a cell the planner accepts


def test_a_frontier_behind_a_wall_or_a_narrow_gap_is_not_offered() -> None:
    occ = room()
    occ[:, 60] = OCCUPIED  # a wall across at x = 3 m with a 0.3 m gap (narrower than the robot)
    occ[38:44, 60] = FREE
    occ[20:60, 100:119] = UNKNOWN  # beyond it
    g = GridMap(occ, RES)
    assert frontier_cells(g).any()
    assert find_frontiers(g, (1.0, 2.0), FrontierParams()) == []
    occ[30:52, 60] = FREE  # a 1.1 m door: now reachable
    assert len(find_frontiers(GridMap(occ, RES), (1.0, 2.0), FrontierParams())) == 1


def test_specks_and_given_up_spots_are_ignored() -> None:
    occ = room()
    occ[40, 60] = UNKNOWN  # one unknown cell: four frontier cells round it
    g = GridMap(occ, RES)
    assert find_frontiers(g, (1.0, 2.0), FrontierParams(min_cells=6)) == []
    occ[20:60, 100:119] = UNKNOWN
    g = GridMap(occ, RES)
    (f,) = find_frontiers(g, (1.0, 2.0), FrontierParams())
    assert find_frontiers(g, (1.0, 2.0), FrontierParams(given_up_m=3.0), [f.goal]) == []


def test_steps_are_four_connected_and_stop_at_blocked_cells() -> None:
    nav = np.zeros((5, 5), bool)
    nav[0, 0] = nav[1, 1] = True  # (0, 0) touches (1, 1) only diagonally: not passable
    nav[2, :] = True
    s = steps_from(nav, (2, 0))
    assert s[2, 4] == 4 and s[1, 1] == 2 and s[0, 0] == -1 and s[4, 4] == -1


def test_a_robot_off_the_navigable_part_gets_none_not_an_empty_list() -> None:
    occ = room()
    occ[20:60, 100:119] = UNKNOWN
    g = GridMap(occ, RES)
    assert find_frontiers(g, (0.08, 2.0), FrontierParams(start_snap_m=0.1)) is None  # at a wall
    assert find_frontiers(g, (50.0, 2.0), FrontierParams()) is None  # off the grid


def test_a_goal_has_room_to_turn_in_place() -> None:
    occ = room()
    occ[20:60, 100:119] = UNKNOWN
    g = GridMap(occ, RES)
    (f,) = find_frontiers(g, (1.0, 2.0), FrontierParams())
    r, c = int(f.goal[1] / RES), int(f.goal[0] / RES)
    assert g.navigable(FrontierParams().turn_radius_m)[r, c]


def test_a_frontier_without_room_to_turn_near_it_gets_no_goal() -> None:
    """A passage navigable but nowhere turn_radius_m clear: the robot would have to turn in
    place to come back out, so its frontier is not offered; past a 0.4 m passage, the room
    short of it gets the goal."""
    occ = room(6.0, 0.75)  # a 0.65 m wide passage: navigable, but nowhere 0.45 m clear
    occ[:, 100:119] = UNKNOWN
    occ[0, :] = occ[-1, :] = OCCUPIED
    g = GridMap(occ, RES)
    assert find_frontiers(g, (1.0, 0.375), FrontierParams(start_snap_m=0.2)) == []
    wide = room(6.0, 2.0)  # a 2 m room, then a 0.7 m wide passage x 4.6..5.0, then unknown
    wide[16:, 92:100] = OCCUPIED
    wide[:, 100:119] = UNKNOWN
    wide[15, 92:119] = OCCUPIED
    g = GridMap(wide, RES)
    (f,) = find_frontiers(g, (1.0, 1.0), FrontierParams())
    assert (
        3.9 < f.goal[0] < 4.2
        and g.navigable(FrontierParams().turn_radius_m)[int(f.goal[1] / RES), int(f.goal[0] / RES)]
    )


def test_with_no_goal_with_room_anywhere_one_among_unknown_cells_is_offered() -> None:
    """A start among unknown wedges (beams beyond the camera's range): a 0.65 m strip of known
    floor between unknown cells, nowhere 0.45 m clear of them, but no obstacle near. Its
    frontier gets a goal marked without room (no turn there); walls instead of unknown cells
    (the passage above) still get none."""
    occ = np.full((round(4.0 / RES), round(6.0 / RES)), UNKNOWN, np.int8)
    occ[27:40, 10:80] = FREE  # y 1.35..2.0, x 0.5..4.0
    g = GridMap(occ, RES)
    assert not (g.navigable(0.45) & (g.occ == FREE)).any()
    found = find_frontiers(g, (1.0, 1.675), FrontierParams(start_snap_m=0.2))
    assert found and not any(f.room for f in found)
    assert all(g.navigable(0.30)[int(f.goal[1] / RES), int(f.goal[0] / RES)] for f in found)
    occ[26, :] = occ[40, :] = OCCUPIED  # the same strip between walls
    assert find_frontiers(GridMap(occ, RES), (1.0, 1.675), FrontierParams(start_snap_m=0.2)) == []
