"""Navigator executive under strange planner answers and extreme values: every NavState says
why it is in its state, and nothing raises."""

from __future__ import annotations

import time

from common import schemas
from services.navigator.executive import Executive, NavParams
from tests.unit.test_navigator_executive import Robot, goal, path_msg, start

NAV_STATE = schemas.get("NavState")


def valid_state(ex: Executive) -> dict:
    ns = ex.nav_state(time.time_ns())
    NAV_STATE.validate(ns)
    assert ns["reason"], ns
    return ns


def test_every_state_of_a_drive_has_a_reason():
    ex = Executive(NavParams())
    r = Robot(ex)
    assert valid_state(ex)["reason"] == "no goal"
    start(r, goal(2.0, 1.0))
    assert ex.state == "planning" and "asking the planner" in valid_state(ex)["reason"]
    r.answer_plan([[0, 0], [1, 0], [2, 1]])
    seen = set()
    for _ in range(20):
        if ex.state not in ("turning", "driving"):
            break
        seen.add(ex.state)
        valid_state(ex)
        r.run(r.last())
    assert ex.state == "arrived" and seen == {"turning", "driving"}
    assert "from the goal" in valid_state(ex)["reason"]


def test_a_plan_error_from_the_planner_fails_the_goal_with_its_message():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    token, _ = r.plans[-1]
    err = {
        **path_msg([], status="PLAN_ERROR"),
        "message": "internal error while planning: OverflowError: too big",
    }
    ex.on_path(err, r.now, token=token)
    r.drain()
    assert ex.state == "failed" and r.last()["kind"] == "stop"
    assert valid_state(ex)["reason"].startswith("PLAN_ERROR: internal error")


def test_an_error_reply_is_retried_and_a_refused_request_fails():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    ex.on_plan_failed(r.plans[-1][0], "kinbot/site/lab/plan: internal error: boom", r.now)
    assert ex.state == "planning" and "internal error: boom" in valid_state(ex)["reason"]
    r.advance(0.6)
    assert len(r.plans) == 2  # asked again after the back-off
    ex.on_plan_failed(r.plans[-1][0], "PlanRequest: goal[0] out of range", r.now, final=True)
    r.drain()
    assert ex.state == "failed" and "out of range" in valid_state(ex)["reason"]


def test_an_ok_path_without_waypoints_is_asked_again():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    r.answer_plan([])
    assert ex.state == "planning" and "no waypoints" in valid_state(ex)["reason"]
    r.advance(0.6)
    r.answer_plan([[0, 0], [1, 0]])
    assert ex.state == "driving"


def test_a_map_version_that_never_comes_is_given_up_for_the_planners_map():
    ex = Executive(NavParams())
    r = Robot(ex)
    ex.on_map_version({"stamp_ns": 1, "site": "lab", "version": 2**53, "reason": ""}, 0.0)
    start(r, goal(1.0, 0.0))
    assert r.plans[-1][1]["min_map_version"] == 2**53
    token, _ = r.plans[-1]
    no_map = {**path_msg([], status="NO_MAP", map_version=3), "message": "never announced"}
    ex.on_path(no_map, r.now, token=token)
    r.drain()
    assert ex.state == "planning" and "NO_MAP" in valid_state(ex)["reason"]
    r.advance(0.6)
    assert r.plans[-1][1]["min_map_version"] == 3
    r.answer_plan([[0, 0], [1, 0]])
    assert ex.state == "driving"


def test_a_path_of_100000_equal_points_and_far_values_do_not_wedge_it():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(0.05, 0.0, theta=1e4, tolerance_m=100.0))
    r.answer_plan([[0.0, 0.0]] * 100_000)
    assert ex.state == "turning" and valid_state(ex)["reason"] == "final heading"
    assert abs(r.last()["magnitude"]) <= 180  # 1e4 rad wrapped to a turn of at most half a turn
    r.run(r.last())
    assert ex.state == "arrived", ex.state  # within the 100 m tolerance
    # a goal with zero tolerance far along a huge path: progress stays a number
    ex2 = Executive(NavParams())
    r2 = Robot(ex2)
    start(r2, goal(9e4, -9e4, tolerance_m=0.0, gid="far"))
    r2.ex.on_path(
        path_msg([[0.0, 0.0], [-9e4, 9e4], [9e4, -9e4]], "far"), r2.now, token=r2.plans[-1][0]
    )
    r2.drain()
    for _ in range(5):
        assert 0.0 <= valid_state(ex2)["progress"] <= 1.0
        r2.x, r2.y = 1e300, -1e300  # a pose from nowhere (beyond any schema bound)
        r2.advance(0.1)
    assert ex2.state == "turning"  # the motion under way ends first
    r2.run(r2.last())
    assert ex2.state == "replanning" and "off the path" in valid_state(ex2)["reason"]
    assert r2.plans[-1][1]["start"] == [r2.x, r2.y]  # the service's schema check refuses it
