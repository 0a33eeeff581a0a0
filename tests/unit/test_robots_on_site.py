"""A fleet's map store refuses a patch that lands on another robot (a robot is never static)."""

from __future__ import annotations

import time

import numpy as np

from common.robots import RobotsOnSite, reaches

SQUARE = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]


def pose(x: float, y: float) -> dict:
    return {"stamp_ns": time.time_ns(), "x": x, "y": y, "theta": 0.0}


def test_a_polygon_reaches_a_point_inside_it_or_within_the_radius_of_its_edges():
    sq = np.array(SQUARE)
    assert reaches(sq, 1.5, 1.5, 0.1)  # inside
    assert reaches(sq, 2.3, 1.5, 0.45)  # 0.3 m beyond an edge
    assert not reaches(sq, 2.6, 1.5, 0.45)
    assert not reaches(sq, 2.35, 2.35, 0.45)  # 0.49 m from the corner


def test_a_patch_on_another_robot_is_found_but_not_one_on_the_patcher_or_a_stale_pose():
    now = [0.0]  # s
    site = RobotsOnSite(body_m=0.45, fresh_s=2.0, clock=lambda: now[0])
    site.on_pose("r2", pose(2.3, 1.5))  # type: ignore[arg-type]
    assert site.under(SQUARE, "r1") == ("r2", 2.3, 1.5)
    assert site.under(SQUARE, "r2") is None  # its own
    site.on_pose("r2", pose(5.0, 5.0))  # type: ignore[arg-type]
    assert site.under(SQUARE, "r1") is None  # drove off
    site.on_pose("r3", pose(1.5, 1.5))  # type: ignore[arg-type]
    assert site.under(SQUARE, "r1") == ("r3", 1.5, 1.5)
    now[0] = 2.5  # an old pose does not say where r3 is now
    assert site.under(SQUARE, "r1") is None


def test_the_points_near_another_robot_with_a_fresh_pose_are_found():
    now = [0.0]  # s
    site = RobotsOnSite(body_m=0.45, fresh_s=1.0, clock=lambda: now[0])
    site.on_pose("r1", pose(0.0, 0.0))  # type: ignore[arg-type]
    site.on_pose("r2", pose(2.0, 0.0))  # type: ignore[arg-type]
    x, y = np.array([0.1, 1.7, 2.0, 3.0]), np.array([0.0, 0.0, 0.4, 0.0])
    assert site.near(x, y, but="r1").tolist() == [False, True, True, False]
    assert site.near(x, y, but="r2").tolist() == [True, False, False, False]
    now[0] = 1.5
    assert not site.near(x, y, but="r1").any()
