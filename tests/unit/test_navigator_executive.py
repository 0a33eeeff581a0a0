"""Navigator executive: state sequences driven by hand-fed messages and an injected clock."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest

from services.navigator.executive import Executive, NavParams


def path_msg(
    waypoints: list[list[float]], goal_id: str = "g1", status: str = "OK", map_version: int = 1
) -> dict:
    return {
        "stamp_ns": 1,
        "goal_id": goal_id,
        "status": status,
        "message": "" if status == "OK" else "goal not reachable from start",
        "waypoints": waypoints if status == "OK" else [],
        "raw_length_m": 0.0,
        "length_m": 0.0,
        "map_version": map_version,
        "time_ms": 1.0,
    }


class Robot:
    """A robot that does what it is told, with optional scale errors, and a clock."""

    def __init__(
        self,
        ex: Executive,
        x: float = 0.0,
        y: float = 0.0,
        theta: float = 0.0,
        converged: bool = True,
        drive_scale: float = 1.0,
        turn_scale: float = 1.0,
    ) -> None:
        self.ex, self.now = ex, 0.0
        self.x, self.y, self.theta = x, y, theta
        self.converged = converged
        self.drive_scale, self.turn_scale = drive_scale, turn_scale
        self.commands: list[dict[str, Any]] = []
        self.plans: list[tuple[int, dict[str, Any]]] = []
        self.republished: list[dict[str, Any]] = []
        self.watch_state = "clear"  # what the obstacle watch keeps reporting

    def pose(self) -> dict:
        return {
            "stamp_ns": 1,
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "cov": [0.0] * 9,
            "converged": self.converged,
            "confidence": 0.9,
            "particles": 100,
            "mode": "tracking" if self.converged else "global",
        }

    def drain(self) -> list[dict[str, Any]]:
        out = self.ex.take()
        self.commands += out.commands
        self.plans += out.plan_requests
        self.republished += out.paths
        return out.commands

    def advance(self, dt: float, pose: bool = True, watch: bool = True) -> None:
        """Time passes; the localiser (unless `pose` is False) and the obstacle watch (unless
        `watch` is False, repeating its last state) keep publishing meanwhile."""
        self.now += dt
        if pose:
            self.ex.on_pose(self.pose(), self.now)
        if watch:
            self.ex.on_obstacle(self.obstacle_event(self.watch_state), self.now)
        self.ex.tick(self.now)
        self.drain()

    def feed_pose(self) -> None:
        self.ex.on_pose(self.pose(), self.now)
        self.drain()

    def motor(
        self, ident: int, state: str, reason: str = "", link_ok: bool = True, held_by: str = ""
    ) -> None:
        self.ex.on_motor(
            {
                "stamp_ns": 1,
                "command_id": ident,
                "state": state,
                "reason": reason,
                "travelled": 0,
                "target": 0,
                "link_ok": link_ok,
                "held_by": held_by,
            },
            self.now,
        )
        self.drain()

    def obstacle_event(self, state: str, distance_m: float = 0.7) -> dict[str, Any]:
        return {
            "stamp_ns": 1,
            "blocked": state in ("blocked", "static", "stale"),
            "distance_m": distance_m,
            "segment": 0,
            "points": 100,
            "state": state,
            "reason": "",
        }

    def obstacle(self, state: str, distance_m: float = 0.7) -> None:
        self.watch_state = state
        self.ex.on_obstacle(self.obstacle_event(state, distance_m), self.now)
        self.drain()

    def start(self, cmd: dict[str, Any]) -> None:
        self.motor(cmd["id"], "moving")

    def finish(self, cmd: dict[str, Any]) -> None:
        """Carry out a motion command and report it done, then a fresh pose after settling."""
        k, m = cmd["kind"], cmd["magnitude"]
        if k == "forward":
            d = m / 100 * self.drive_scale
            self.x += d * math.cos(self.theta)
            self.y += d * math.sin(self.theta)
        elif k in ("left", "right"):
            self.theta += math.radians(m) * self.turn_scale * (1 if k == "left" else -1)
        self.now += 1.0
        self.motor(cmd["id"], "done")
        self.now += 0.4
        self.feed_pose()

    def run(self, cmd: dict[str, Any]) -> None:
        self.start(cmd)
        self.finish(cmd)

    def last(self) -> dict[str, Any]:
        return self.commands[-1]

    def answer_plan(
        self, waypoints: list[list[float]], status: str = "OK", goal_id: str = "g1"
    ) -> None:
        token, _req = self.plans[-1]
        self.ex.on_path(path_msg(waypoints, goal_id, status), self.now, token=token)
        self.drain()


def goal(x: float, y: float, gid: str = "g1", **kw: Any) -> dict[str, Any]:
    return {"stamp_ns": 1, "x": x, "y": y, "tolerance_m": 0.1, "id": gid, **kw}


def start(robot: Robot, g: dict[str, Any]) -> None:
    robot.feed_pose()
    robot.ex.on_goal(g, robot.now)
    robot.drain()


def driving(r: Robot, g: dict[str, Any], waypoints: list[list[float]]) -> dict[str, Any]:
    """Send goal `g`, answer its plan with `waypoints`, start the first forward: that command."""
    start(r, g)
    r.answer_plan(waypoints)
    fwd = r.last()
    r.start(fwd)
    return fwd


def test_free_path_turn_and_drive_each_segment_then_arrive():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(2.0, 1.0))
    assert ex.state == "planning"
    _token, req = r.plans[-1]
    assert req["start"] == [0.0, 0.0] and req["goal"] == [2.0, 1.0] and req["goal_id"] == "g1"
    r.answer_plan([[0, 0], [2, 0], [2, 1]])
    assert r.republished and r.republished[0]["waypoints"] == [[0, 0], [2, 0], [2, 1]]
    assert ex.state == "driving" and r.last()["kind"] == "forward" and r.last()["magnitude"] == 200
    assert ex.nav_state(5)["segments"] == 2
    r.run(r.last())
    assert ex.state == "turning" and r.last()["kind"] == "left" and r.last()["magnitude"] == 90
    assert ex.segment == 1
    r.run(r.last())
    assert ex.state == "driving" and r.last()["magnitude"] == 100
    r.run(r.last())
    assert ex.state == "arrived" and ex.progress() == 1.0
    assert ex.transitions == ["planning", "driving", "turning", "driving", "arrived"]
    assert [c["kind"] for c in r.commands] == ["forward", "left", "forward"]
    assert len({c["id"] for c in r.commands}) == 3
    ns = ex.nav_state(7)
    assert ns["state"] == "arrived" and ns["goal"] == [2.0, 1.0] and ns["goal_id"] == "g1"


def test_heading_and_distance_are_corrected_from_the_pose_at_each_segment_end():
    ex = Executive(NavParams())
    r = Robot(ex, drive_scale=0.95, turn_scale=1.05)  # drives short, turns long
    start(r, goal(2.0, 1.0))
    r.answer_plan([[0, 0], [2, 0], [2, 1]])
    r.run(r.last())  # forward 200 -> only 1.90 m
    assert r.x == pytest.approx(1.90)
    # the next motion aims at (2, 1) from (1.90, 0): not 90 deg
    expect = round(math.degrees(math.atan2(1.0, 0.10)))
    assert r.last()["kind"] == "left" and r.last()["magnitude"] == expect
    r.run(r.last())
    while ex.state in ("turning", "driving"):
        r.run(r.last())
    assert ex.state == "arrived"
    assert math.hypot(r.x - 2.0, r.y - 1.0) <= 0.1


def test_an_end_inside_the_tolerance_but_past_half_of_it_is_corrected_once_more():
    """The pose is an estimate a few cm off: 7 cm short of a 10 cm tolerance by the estimate may
    be outside it in truth, so the robot drives the rest while it has corrections left."""
    ex = Executive(NavParams())
    r = Robot(ex, drive_scale=0.93)
    start(r, goal(1.0, 0.0))
    r.answer_plan([[0, 0], [1, 0]])
    r.run(r.last())  # forward 100 -> 0.93 m
    assert ex.state == "driving" and r.last()["kind"] == "forward" and r.last()["magnitude"] == 7
    r.run(r.last())
    assert ex.state == "arrived" and abs(r.x - 1.0) < 0.01
    assert [c["kind"] for c in r.commands] == ["forward", "forward"]


def test_obstacle_pause_then_dynamic_resumes_the_same_motion():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 0.0), [[0, 0], [2, 0]])
    r.obstacle("blocked")
    assert ex.state == "driving"  # the watch pauses the motor, not the navigator
    r.motor(fwd["id"], "paused")
    assert ex.state == "paused"
    r.advance(1.0)
    r.obstacle("blocked")
    assert ex.state == "paused" and len(r.commands) == 1
    r.obstacle("dynamic")
    assert ex.state == "driving" and r.last()["kind"] == "resume"
    r.motor(fwd["id"], "moving")
    r.finish(fwd)
    assert ex.state == "arrived"
    assert ex.transitions == ["planning", "driving", "paused", "driving", "arrived"]


def test_a_persons_stop_holds_through_clear_events_and_the_pause_timeout_until_released():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 0.0), [[0, 0], [2, 0]])
    r.motor(fwd["id"], "paused", "operator stop", held_by="console")
    assert ex.state == "paused" and ex.reason == "stopped by console"
    for _ in range(40):  # 40 s of the watch reporting clear: longer than the pause timeout
        r.advance(1.0)
    assert ex.state == "paused" and [c["kind"] for c in r.commands] == ["forward"]
    r.motor(fwd["id"], "moving")  # released: the gateway resumed the motion itself
    assert ex.state == "driving"
    r.finish(fwd)
    assert ex.state == "arrived"
    assert ex.transitions == ["planning", "driving", "paused", "driving", "arrived"]


def test_a_motion_sent_while_a_person_holds_the_wheels_waits_for_its_report_until_released():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 2.0), [[0, 0], [2, 0], [2, 2]])
    r.x = 2.0
    r.motor(fwd["id"], "done", held_by="console")  # done as the person pressed stop
    r.advance(0.4)
    turn = r.last()
    assert turn["kind"] == "left"
    for _ in range(10):  # the gateway holds the turn queued and reports nothing on it
        r.advance(1.0)
    assert ex.state != "failed", ex.reason
    r.motor(fwd["id"], "done")  # released
    r.advance(1.0)
    r.run(turn)
    assert ex.state == "driving", (ex.state, ex.reason)
    second = r.last()
    for _ in range(4):  # released, and still no report: the gateway is gone
        r.advance(1.0)
    assert ex.state == "failed" and f"did not report on command {second['id']}" in ex.reason


def test_static_obstacle_stops_waits_for_the_new_map_and_replans_from_the_pose():
    ex = Executive(NavParams(map_wait_s=5.0))
    r = Robot(ex)
    ex.on_map_version({"stamp_ns": 1, "site": "lab", "version": 3, "reason": ""}, 0.0)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r.x = 1.2  # got this far
    r.feed_pose()
    r.motor(fwd["id"], "paused")
    r.advance(3.0)
    r.obstacle("static", 0.7)
    assert ex.state == "replanning" and r.last()["kind"] == "stop"
    assert len(r.plans) == 1  # waits for the patched map first
    r.motor(fwd["id"], "stopped", "stop")
    assert ex.state == "replanning"  # our own stop is not a failure
    r.advance(1.0)
    ex.on_map_version({"stamp_ns": 1, "site": "lab", "version": 4, "reason": "patch"}, r.now)
    r.drain()
    assert len(r.plans) == 2 and r.plans[-1][1]["start"] == [1.2, 0.0]
    r.answer_plan([[1.2, 0], [1.2, 1.0], [3.0, 1.0], [3.0, 0.0]])
    assert ex.state == "turning" and r.last()["kind"] == "left"
    while ex.state in ("turning", "driving"):
        r.run(r.last())
    assert ex.state == "arrived"
    assert "replanning" in ex.transitions


def test_a_stop_of_the_gateway_after_a_lost_report_of_ours_still_replans():
    """Our stop's report was lost (the link was cut); the next motion runs, and the gateway
    stops it on its own: that stop is not ours, so the robot plans again instead of waiting."""
    ex = Executive(NavParams(map_wait_s=5.0))
    r = Robot(ex)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r.motor(fwd["id"], "paused")
    r.obstacle("static", 0.7)
    assert r.last()["kind"] == "stop"  # ... whose "stopped" never comes back
    r.advance(6.0)  # no newer map: plans anyway
    r.answer_plan([[0, 0], [0, 1.0], [3.0, 1.0]])
    nxt = r.last()
    r.start(nxt)
    r.motor(nxt["id"], "stopped", "stop")  # the gateway's own stop (its navigator went silent)
    assert ex.state == "replanning", ex.transitions


def test_static_obstacle_replans_anyway_when_no_map_version_comes():
    ex = Executive(NavParams(map_wait_s=5.0))
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    r.answer_plan([[0, 0], [3, 0]])
    r.start(r.last())
    r.motor(r.last()["id"], "paused")
    r.obstacle("static")
    r.advance(4.9)
    assert len(r.plans) == 1
    r.advance(0.2)
    assert len(r.plans) == 2


def test_unreachable_goal_fails_with_the_planner_reason_and_stops():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(9.0, 9.0))
    r.answer_plan([], status="NO_PATH")
    assert ex.state == "failed"
    assert ex.reason.startswith("NO_PATH") and "not reachable" in ex.reason
    assert r.last()["kind"] == "stop"


def test_a_new_goal_cancels_the_current_motion_first():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    r.answer_plan([[0, 0], [3, 0]])
    old = r.last()
    r.start(old)
    r.x = 1.0
    r.feed_pose()
    ex.on_goal(goal(1.0, 2.0, gid="g2"), r.now)
    cmds = r.drain()
    assert [c["kind"] for c in cmds] == ["stop"]
    assert ex.state == "planning" and r.plans[-1][1]["goal_id"] == "g2"
    r.motor(old["id"], "stopped", "stop")
    r.motor(old["id"], "done")  # a late report on the cancelled command changes nothing
    assert ex.state == "planning"
    # a late path for the old goal is ignored; the new one is driven
    ex.on_path(path_msg([[0, 0], [3, 0]], "g1"), r.now)
    assert ex.state == "planning"
    r.answer_plan([[1, 0], [1, 2]], goal_id="g2")
    assert ex.state == "turning" and r.last()["kind"] == "left" and r.last()["magnitude"] == 90


def test_stale_depth_keeps_the_robot_paused_until_frames_come_back():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r.obstacle("stale", 0.0)
    r.motor(fwd["id"], "paused")  # the watch paused it
    assert ex.state == "paused"
    r.advance(2.0)
    r.obstacle("stale", 0.0)
    assert ex.state == "paused" and "stale" in ex.reason
    r.obstacle("clear", 0.0)
    assert ex.state == "driving" and r.last()["kind"] == "resume"


def test_a_motion_done_while_paused_waits_for_the_watch_before_the_next_one():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 0.0), [[0, 0], [1, 0], [2, 0]])
    r.obstacle("blocked", 0.6)
    r.motor(fwd["id"], "paused")  # the watch paused it just as the segment ends
    r.x += fwd["magnitude"] / 100
    r.motor(fwd["id"], "done")
    r.advance(2.0)
    # the gateway holds every motion until a resume: none may be sent (its ack would never come)
    assert ex.state == "paused" and r.commands == [fwd], r.commands
    r.obstacle("clear", 0.0)
    assert r.last()["kind"] == "resume"
    r.advance(1.0)
    assert ex.state in ("turning", "driving") and r.last()["kind"] in ("forward", "left", "right")


def test_localising_turns_then_drives_then_plans_once_converged():
    ex = Executive(NavParams(localise_wait_s=2.0))
    r = Robot(ex, converged=False)
    start(r, goal(1.0, 0.0))
    assert ex.state == "localising" and not r.plans
    r.advance(2.1)
    turn = r.last()
    assert turn["kind"] == "left" and turn["magnitude"] == 360
    r.run(turn)
    assert ex.state == "localising"
    r.advance(2.1)
    assert r.last()["kind"] == "forward" and r.last()["magnitude"] == 30
    r.start(r.last())
    r.converged = True
    r.feed_pose()
    assert ex.state == "localising"  # not while the drive is under way
    r.finish(r.last())
    assert ex.state == "planning" and r.plans[-1][1]["start"] == pytest.approx([0.3, 0.0])


def test_localising_gives_up_after_the_limit():
    ex = Executive(NavParams(localise_wait_s=1.0, localise_attempts=2))
    r = Robot(ex, converged=False)
    start(r, goal(1.0, 0.0))
    for _ in range(4):
        r.advance(1.1)
        r.run(r.last())
    r.advance(1.1)
    assert ex.state == "failed" and "not localised" in ex.reason
    assert [c["kind"] for c in r.commands] == ["left", "forward", "left", "forward", "stop"]


def test_motor_fault_or_silence_fails_the_mission():
    ex = Executive(NavParams(ack_timeout_s=3.0))
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    r.answer_plan([[0, 0], [3, 0]])
    r.advance(3.5)
    assert ex.state == "failed" and "did not report" in ex.reason
    ex2 = Executive(NavParams())
    r2 = Robot(ex2)
    start(r2, goal(3.0, 0.0))
    r2.answer_plan([[0, 0], [3, 0]])
    r2.motor(r2.last()["id"], "fault", "encoder stuck")
    assert ex2.state == "failed" and "encoder stuck" in ex2.reason


def test_a_motor_link_gap_pauses_then_replans_from_the_pose_once_the_link_is_back():
    """A stalled simulator or a slow line: the gateway reports link_ok false without a fault.
    Nothing moves meanwhile (a clear corridor or a pushed path resumes nothing); the link back
    stops the motion and plans again from where the robot stands."""
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    n = len(r.commands)
    r.motor(fwd["id"], "moving", "no reply from firmware", link_ok=False)
    assert ex.state == "paused" and "motor link lost" in ex.reason
    r.advance(2.0)  # the watch reports clear, poses come
    ex.on_path(path_msg([[0, 0], [3, 0]], map_version=2), r.now)  # a re-plan on a newer map
    r.drain()
    r.motor(fwd["id"], "moving", "no reply from firmware", link_ok=False)
    assert ex.state == "paused" and len(r.commands) == n and len(r.plans) == 1
    r.x = 0.8
    r.feed_pose()  # a pose while the link is down resumes nothing
    r.motor(fwd["id"], "moving")  # the link is back
    assert r.last()["kind"] == "stop"
    assert ex.state == "replanning" and ex.reason == "motor link back"
    assert len(r.plans) == 1  # not before the gateway has taken the stop
    r.motor(r.last()["id"], "stopped", "stop")
    assert len(r.plans) == 2 and r.plans[-1][1]["start"] == [0.8, 0.0]
    r.answer_plan([[0.8, 0], [3, 0]])
    assert ex.state == "driving" and r.last()["kind"] == "forward"


def test_after_a_motor_link_gap_a_lost_stop_report_still_leads_to_a_plan():
    ex = Executive(NavParams(ack_timeout_s=3.0))
    r = Robot(ex)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r.motor(fwd["id"], "moving", "no reply from firmware", link_ok=False)
    r.motor(fwd["id"], "moving")
    r.advance(2.9)
    assert len(r.plans) == 1
    r.advance(0.2)
    assert len(r.plans) == 2 and ex.state == "replanning"


def test_a_motor_link_down_for_link_wait_s_or_a_fault_while_it_is_down_fails():
    ex = Executive(NavParams(link_wait_s=5.0))
    r = Robot(ex)
    fwd = driving(r, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r.motor(fwd["id"], "moving", "no reply from firmware", link_ok=False)
    r.advance(4.9)
    assert ex.state == "paused"
    r.advance(0.2)
    assert ex.state == "failed" and "link down for 5 s" in ex.reason
    assert r.last()["kind"] == "stop"
    ex2 = Executive(NavParams())
    r2 = Robot(ex2)
    fwd = driving(r2, goal(3.0, 0.0), [[0, 0], [3, 0]])
    r2.motor(fwd["id"], "moving", "no reply from firmware", link_ok=False)
    r2.motor(fwd["id"], "fault", "link lost: device gone", link_ok=False)
    assert ex2.state == "failed" and "device gone" in ex2.reason


def test_pose_far_off_the_path_replans():
    ex = Executive(NavParams(max_offpath_m=0.3))
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    r.answer_plan([[0, 0], [3, 0]])
    r.start(r.last())
    r.x, r.y = 1.0, 0.45
    r.feed_pose()
    assert ex.state == "replanning" and "off the path" in ex.reason
    assert r.last()["kind"] == "stop" and r.plans[-1][1]["start"] == [1.0, 0.45]


def test_pushed_path_is_taken_only_when_it_can_be_current():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(2.0, 0.0))
    ex.on_path(path_msg([[0, 0], [2, 0]]), r.now)  # the planner's answer to the goal itself
    r.drain()
    assert ex.state == "driving" and not r.republished
    token = r.plans[-1][0]
    ex.on_path(path_msg([[0, 0], [5, 5]]), r.now, token=token)  # the query's late twin
    assert ex.waypoints == [(0.0, 0.0), (2.0, 0.0)]


def test_final_heading_and_nav_state_fields():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0, theta=math.pi / 2))
    r.answer_plan([[0, 0], [1, 0]])
    r.start(r.last())
    r.x = 0.5
    r.feed_pose()
    ns = ex.nav_state(123)
    assert ns["state"] == "driving" and ns["progress"] == pytest.approx(0.5)
    assert ns["segment"] == 0 and ns["segments"] == 1 and ns["stamp_ns"] == 123
    r.x = 0.0  # finish() carries out the whole 1 m
    r.finish(r.last())
    assert r.last()["kind"] == "left" and r.last()["magnitude"] == 90
    r.run(r.last())
    assert ex.state == "arrived"


def test_a_look_around_goal_turns_in_place_before_the_final_heading_then_arrives():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0, theta=math.pi / 2, look_around_deg=360))
    r.answer_plan([[0, 0], [1, 0]])
    r.run(r.last())  # the drive
    assert ex.state == "turning" and ex.reason == "looking around"
    assert r.last()["kind"] == "left" and r.last()["magnitude"] == 360
    r.run(r.last())
    assert ex.state == "turning" and r.last()["magnitude"] == 90  # then the final heading
    r.run(r.last())
    assert ex.state == "arrived"
    assert [c["magnitude"] for c in r.commands] == [100, 360, 90]


def test_a_goal_with_nan_is_refused_naming_the_field():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(float("nan"), 1.0))
    assert ex.state == "failed" and "x" in ex.reason and not r.plans
    assert ex.nav_state(1)["goal"] is None


def test_the_planners_replan_on_a_newer_map_replaces_the_path_being_driven():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(3.0, 0.0))
    r.answer_plan([[0, 0], [3, 0]])
    old = r.last()
    r.start(old)
    ex.on_path(path_msg([[0, 0], [3, 0]], map_version=1), r.now)  # same map: nothing
    assert ex.state == "driving" and len(r.drain()) == 0
    r.x = 1.0
    r.feed_pose()
    ex.on_path(path_msg([[1.0, 0], [1.0, 1.0], [3.0, 1.0], [3.0, 0.0]], map_version=2), r.now)
    cmds = r.drain()
    assert [c["kind"] for c in cmds] == ["stop", "left"]
    assert ex.state == "turning" and ex.waypoints[1] == (1.0, 1.0)
    assert not r.republished[1:]  # the planner published it already


def test_a_long_straight_is_driven_in_parts_re_aimed_from_the_pose():
    ex = Executive(NavParams(max_drive_m=2.0))
    r = Robot(ex)
    start(r, goal(5.4, 0.0))
    r.answer_plan([[0, 0], [5.4, 0]])
    assert r.last()["kind"] == "forward" and r.last()["magnitude"] == 200
    r.start(r.last())
    r.theta = math.radians(3.0)  # the drive veered: the rest is aimed afresh from the pose
    r.finish(r.last())
    aim = math.degrees(math.atan2(-r.y, 5.4 - r.x)) - 3.0
    assert r.last()["kind"] == "right" and r.last()["magnitude"] == round(abs(aim))
    assert ex.segment == 0  # a part does not end the segment
    while ex.state in ("turning", "driving"):
        r.run(r.last())
    assert ex.state == "arrived" and math.hypot(r.x - 5.4, r.y) <= 0.1
    assert all(c["magnitude"] <= 250 for c in r.commands if c["kind"] == "forward")


def test_no_planner_is_waited_for_with_back_off_until_it_answers():
    ex = Executive(NavParams(plan_retry_s=0.5, plan_retry_max_s=4.0))
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    asked = []
    for _ in range(40):  # 20 s of no planner: every query fails at once
        if len(r.plans) > len(asked):
            asked.append(r.now)
            ex.on_plan_failed(r.plans[-1][0], "kinbot/site/lab/plan: no reply", r.now)
            r.drain()
            assert ex.state == "planning" and ex.reason.startswith("waiting for planner")
        r.advance(0.5)
    gaps = [round(b - a, 1) for a, b in itertools.pairwise(asked)]
    assert gaps[:4] == [0.5, 1.0, 2.0, 4.0] and set(gaps[4:]) == {4.0}
    r.advance(4.0)
    r.answer_plan([[0, 0], [1, 0]])  # the planner is up at last
    assert ex.state == "driving" and r.last()["kind"] == "forward"
    assert ex.nav_state()["reason"] == "driving to waypoint 1 of 1"


def test_no_map_from_the_planner_is_waited_for_but_no_path_fails():
    ex = Executive(NavParams())
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    r.answer_plan([], status="NO_MAP")
    assert ex.state == "planning" and "NO_MAP" in ex.reason
    r.advance(0.6)
    assert len(r.plans) == 2
    r.answer_plan([], status="NO_PATH")
    assert ex.state == "failed" and ex.reason.startswith("NO_PATH")


def test_the_goal_deadline_ends_the_wait_for_the_planner():
    ex = Executive(NavParams(goal_timeout_s=30.0))
    r = Robot(ex)
    start(r, goal(1.0, 0.0))
    while ex.state == "planning":
        if r.plans:
            ex.on_plan_failed(r.plans[-1][0], "no reply", r.now)
        r.advance(0.5)
    assert ex.state == "failed" and r.now == pytest.approx(30.0)
    assert "within 30 s" in ex.reason and "waiting for planner" in ex.reason
    assert r.last()["kind"] == "stop"


def test_a_resumed_goal_keeps_its_deadline():
    ex = Executive(NavParams(goal_timeout_s=30.0))
    r = Robot(ex)
    r.feed_pose()
    ex.on_goal(goal(1.0, 0.0), r.now, age_s=29.0)
    r.advance(1.1)
    assert ex.state == "failed"


@pytest.mark.parametrize(
    ("silent", "after_s", "why", "away_s"),
    [
        ("pose", 1.5, "waiting for a pose", 60.0),  # no re-plan from an old pose while it is away
        ("watch", 1.0, "waiting for the obstacle watch", 5.0),
    ],
)
def test_a_silent_peer_while_driving_pauses_the_motion_until_it_is_back(
    silent, after_s, why, away_s
):
    ex = Executive(NavParams(pose_timeout_s=1.5, watch_timeout_s=1.0))
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 0.0), [[0, 0], [2, 0]])
    quiet = {silent: False}  # the localiser or the obstacle watch is gone
    r.advance(after_s - 0.1, **quiet)
    assert ex.state == "driving"
    r.advance(0.2, **quiet)
    assert ex.state == "paused" and r.last()["kind"] == "pause"
    assert why in ex.reason
    r.motor(fwd["id"], "paused")
    r.advance(away_s, **quiet)
    assert ex.state == "paused" and not [c for c in r.commands if c["kind"] == "stop"]
    if silent == "pose":
        r.feed_pose()
    else:
        r.obstacle("clear")  # a restarted watch reports the corridor clear
    assert ex.state == "driving" and r.last()["kind"] == "resume"
    r.finish(fwd)
    assert ex.state == "arrived"


def test_a_pose_that_comes_back_unlocalised_localises_again():
    ex = Executive(NavParams(pose_timeout_s=1.5))
    r = Robot(ex)
    start(r, goal(2.0, 0.0))
    r.answer_plan([[0, 0], [2, 0]])
    r.start(r.last())
    r.advance(2.0, pose=False)
    assert ex.state == "paused"
    r.converged = False
    r.feed_pose()
    assert ex.state == "localising" and r.last()["kind"] == "stop"


def test_no_pose_before_a_motion_waits_instead_of_moving():
    ex = Executive(NavParams(pose_timeout_s=1.5))
    r = Robot(ex)
    start(r, goal(2.0, 0.0))
    r.advance(2.0, pose=False)
    r.answer_plan([[0, 0], [2, 0]])
    assert ex.state == "paused" and not r.commands
    r.feed_pose()
    assert ex.state == "driving" and r.last()["kind"] == "forward"


def test_a_restarted_motor_gateway_loses_the_motion_and_the_goal_is_replanned():
    ex = Executive(NavParams())
    r = Robot(ex)
    driving(r, goal(2.0, 0.0), [[0, 0], [2, 0]])
    r.x = 0.8
    r.feed_pose()  # a pose while the link is down resumes nothing
    r.advance(0.5)
    r.motor(0, "idle")  # a new gateway: the firmware watchdog stopped the wheels
    assert ex.state == "replanning" and "motor gateway restarted" in ex.reason
    assert r.plans[-1][1]["start"] == [0.8, 0.0]
    r.answer_plan([[0.8, 0], [2, 0]])
    assert ex.state == "driving" and r.last()["magnitude"] == 120


def test_a_stop_the_navigator_did_not_send_replans_from_where_the_robot_stands():
    ex = Executive(NavParams())
    r = Robot(ex)
    fwd = driving(r, goal(2.0, 0.0), [[0, 0], [2, 0]])
    r.x = 0.5
    r.feed_pose()
    r.motor(fwd["id"], "stopped", "stop")
    assert ex.state == "replanning" and r.plans[-1][1]["start"] == [0.5, 0.0]
