"""Navigator executive and a path that gives way (Path.yield_to): drive to its end, wait there
without re-plan counting or failing, go on with the planner's next path."""

from __future__ import annotations

from services.navigator.executive import Executive, NavParams
from tests.unit.test_navigator_executive import Robot, driving, goal, path_msg, start


def yield_msg(waypoints: list[list[float]], to: str = "r1") -> dict:
    return {**path_msg(waypoints), "yield_to": to}


def test_a_give_way_path_ends_in_a_wait_and_the_pushed_path_on_is_driven_to_the_goal():
    ex = Executive(NavParams(), robot="r2")
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    assert r.plans[-1][1]["robot"] == "r2"  # the site planner knows who asks
    token, _ = r.plans[-1]
    ex.on_path(yield_msg([[0, 0], [1, 0]]), r.now, token=token)
    r.drain()
    r.run(r.last())  # forward 100 to the yield spot
    assert ex.state == "replanning" and ex.reason == "giving way to r1"
    assert [c["kind"] for c in r.commands] == ["forward"]  # no goal correction from the spot
    for _ in range(30):  # a long wait: no pause timeout, no re-plan count, no failure
        r.advance(1.0)
    assert ex.state == "replanning" and ex.reason == "giving way to r1"
    asked = [req for _, req in r.plans]
    assert len(asked) >= 10 and all(q["robot"] == "r2" for q in asked)  # every yield_poll_s
    r.x = 1.08  # a little past the spot: the planner's answer, the way back to it, is not driven
    r.feed_pose()
    token, _ = r.plans[-1]
    ex.on_path(yield_msg([[1.08, 0], [1, 0]]), r.now, token=token)
    r.drain()
    assert ex.state == "replanning" and [c["kind"] for c in r.commands] == ["forward"]
    ex.on_path(path_msg([[1, 0], [3, 0]]), r.now)  # the planner's push: the other has gone by
    r.drain()
    assert ex.state == "driving" and r.last()["magnitude"] == 192  # from x = 1.08
    r.run(r.last())
    assert ex.state == "arrived"


def test_a_give_way_order_pushed_while_driving_replaces_the_path_at_once():
    ex = Executive(NavParams(), robot="r2")
    r = Robot(ex)
    fwd = driving(r, goal(4.0, 0.0), [[0, 0], [4, 0]])
    r.x = 0.5
    r.feed_pose()
    ex.on_path(yield_msg([[0.5, 0], [0.5, 0.8]]), r.now)  # same goal, same map version
    r.drain()
    kinds = [c["kind"] for c in r.commands]
    assert kinds[:2] == ["forward", "stop"] and fwd["id"] == r.commands[0]["id"]
    assert ex.state == "turning" and r.last()["kind"] == "left" and r.last()["magnitude"] == 90
    # the same give-way path once more (its own republication) changes nothing
    n = len(r.commands)
    ex.on_path(yield_msg([[0.5, 0], [0.5, 0.8]]), r.now)
    r.drain()
    assert len(r.commands) == n and ex.state == "turning"
    # another spot (the other robot's way changed) replaces it
    r.start(r.last())
    ex.on_path(yield_msg([[0.5, 0], [0.5, -0.8]]), r.now)
    r.drain()
    assert r.commands[n]["kind"] == "stop" and r.last()["kind"] == "right"
    assert ex.waypoints[-1] == (0.5, -0.8)


def test_one_robot_without_a_name_asks_as_before():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    assert "robot" not in r.plans[-1][1]
