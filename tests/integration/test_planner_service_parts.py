"""The pieces the planner service adds to the algorithm: the part of a path still ahead of the
robot, the check of it against a new map, and the clearance cost cached per map version."""

from __future__ import annotations

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, GridMap
from services.planner.pathcheck import first_blocked, nearest_on_path, remaining_path
from services.planner.planner import PlanOptions, clearance_cost, plan, prepare

L_PATH = np.array([[0.5, 0.5], [4.5, 0.5], [4.5, 3.5]])  # along x, then up


def open_room(version: int = 1) -> GridMap:
    occ = np.full((40, 60), FREE, np.int8)  # 6 m x 4 m at 0.1 m
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    return GridMap(occ, 0.1, (0.0, 0.0), version)


def test_nearest_point_and_the_rest_of_the_path():
    k, q = nearest_on_path(L_PATH, (2.0, 0.8))
    assert k == 0 and q == pytest.approx([2.0, 0.5])
    k, q = nearest_on_path(L_PATH, (5.0, 2.0))
    assert k == 1 and q == pytest.approx([4.5, 2.0])
    rest = remaining_path(L_PATH, (2.0, 0.8))
    np.testing.assert_allclose(rest, [[2.0, 0.5], [4.5, 0.5], [4.5, 3.5]])
    np.testing.assert_allclose(remaining_path(L_PATH, (9.0, 9.0)), [[4.5, 3.5]])  # past the end
    k, q = nearest_on_path(np.array([[1.0, 1.0]]), (0.0, 0.0))
    assert k == 0 and q == pytest.approx([1.0, 1.0])


def test_only_an_obstacle_ahead_of_the_robot_blocks_the_path():
    grid = open_room()
    path = np.array([[1.0, 1.0], [4.0, 1.0], [4.0, 3.0]])
    nav = grid.navigable(0.2)
    assert first_blocked(grid, nav, path, (1.0, 1.0)) is None
    occ = grid.occ.copy()
    occ[8:12, 19:21] = OCCUPIED  # a box on the first leg, near x = 2 m
    boxed = GridMap(occ, 0.1, (0.0, 0.0), 2)
    nav2 = boxed.navigable(0.2)
    where = first_blocked(boxed, nav2, path, (1.0, 1.0))
    assert where == pytest.approx((1.0, 1.0))  # the leg starting at the robot
    assert first_blocked(boxed, nav2, path, (3.5, 1.1)) is None  # already past the box
    assert first_blocked(boxed, nav2, path, (4.1, 2.0)) is None
    outside = np.array([[1.0, 1.0], [9.0, 1.0]])  # leaves the grid
    assert first_blocked(grid, nav, outside, (1.0, 1.0)) is not None


def test_clearance_cost_is_kept_per_map_version():
    v1 = open_room(1)
    nav = prepare(v1, PlanOptions(robot_radius_m=0.2))
    pen = clearance_cost(nav, 0.1, 0.5)
    assert clearance_cost(nav, 0.1, 0.5) is pen  # cached by prepare
    assert clearance_cost(nav, 0.1, 0.3) is not pen  # another range, another penalty
    v2 = open_room(2)
    nav2 = v2.navigable(0.2)
    assert clearance_cost(nav2, 0.1, 0.5) is not pen
    np.testing.assert_array_equal(clearance_cost(nav2, 0.1, 0.5), pen)
    writable = np.array(nav)  # may change: never served from the cache
    assert clearance_cost(writable, 0.1, 0.5) is not clearance_cost(writable, 0.1, 0.5)
    v1.invalidate()  # an edited grid hands out a new layer, so a new penalty
    assert clearance_cost(v1.navigable(0.2), 0.1, 0.5) is not pen
    # a cached penalty plans exactly like a fresh one
    opts = PlanOptions(robot_radius_m=0.2)
    a = plan(v2, (0.6, 0.6), (5.2, 3.3), opts)
    b = plan(open_room(3), (0.6, 0.6), (5.2, 3.3), opts)
    np.testing.assert_allclose(a.waypoints, b.waypoints)
