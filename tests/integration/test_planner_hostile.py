"""The planner process under strange input: goals and queries far outside the map, a plan that
raises inside the worker, requests for map versions that never come. Each gets an answer at once
and the next message is planned normally."""

from __future__ import annotations

import time
from typing import Any

from common import codec
from tests.integration.test_planner_service import (
    SITE,
    MapServer,
    Paths,
    goal,
    put_pose,
    ring,
    send_goal,
    stats,
)
from tests.support import PY, bus_args, wait_until

START, END = (1.2, 3.0), (10.8, 3.0)  # the two ends of the ring corridor
RAISES_AT_X = 7.25  # the injected fault below raises for a goal at this x

# the real service with `plan` replaced by one that raises for one goal: an exception from deep
# inside a plan, whatever it is, must come back as an answer
FAULTY = f"""
import sys
import services.planner.main as m
real = m.plan
def plan(grid, start, goal, opts=None):
    if goal[0] == {RAISES_AT_X}:
        raise ZeroDivisionError("injected fault")
    return real(grid, start, goal, opts)
m.plan = plan
from services.planner.__main__ import main
sys.exit(main())
"""


def start(procs: Any, router: str, *cmd: str) -> Any:
    p = procs(*cmd, "serve", *bus_args(router), "--set", f"site={SITE}")
    p.wait_for("map version 1 loaded", 30)
    return p


def query(bus: Any, req: dict[str, Any]) -> tuple[dict[str, Any] | None, str | None, float]:
    t0 = time.monotonic()
    (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, timeout_s=10)
    return r.msg, r.error, time.monotonic() - t0


def test_goals_far_outside_the_map_get_out_of_map_and_the_next_goal_plans(router, bus, procs):
    MapServer(bus, ring(1))
    paths = Paths(bus)
    start(procs, router, PY, "-m", "services.planner")
    put_pose(bus, START)

    # the goal that once overflowed in the worker: refused at the door by the schema's bounds
    # or answered OUT_OF_MAP, never an exception
    before = stats(bus)
    huge = {"stamp_ns": time.time_ns(), "x": 1e308, "y": -1e308, "tolerance_m": 0.1, "id": "huge"}
    bus.transport.put(bus.key("goal"), codec.encode(huge))
    assert wait_until(lambda: paths.of("huge") or stats(bus)["rejected"] > before["rejected"], 20)
    for p in paths.of("huge"):
        assert p["status"] == "OUT_OF_MAP" and "outside the map" in p["message"], p
        assert len(p["message"]) < 200, p  # 1e308 is not written out in 300 digits

    # far outside but within any bound: OUT_OF_MAP with a message a person can read
    for gid, x, y in (("far", 99999.9, -99999.9), ("neg", -5e4, 3.0), ("tiny", 5e-324, -5e-324)):
        p = send_goal(bus, paths, goal(gid, x, y))
        assert p["status"] == "OUT_OF_MAP" and "outside the map" in p["message"], p
        assert "spans x 0.00...12.00 m" in p["message"], p
    msg, err, _ = query(bus, {"start": list(START), "goal": [-99999.0, 99999.0], "goal_id": "q"})
    assert msg is not None and msg["status"] == "OUT_OF_MAP", err

    ok = send_goal(bus, paths, goal("after", *END))
    assert ok["status"] == "OK" and ok["waypoints"][-1] == list(END), ok
    assert stats(bus)["errors"] == before["errors"] == 0


def test_a_plan_that_raises_is_answered_at_once_and_counted(router, bus, procs):
    MapServer(bus, ring(1))
    paths = Paths(bus)
    planner = start(procs, router, PY, "-c", FAULTY)
    put_pose(bus, START)

    # a query: a PLAN_ERROR Path naming the exception, well before the 5 s query timeout
    msg, err, took_s = query(
        bus, {"start": list(START), "goal": [RAISES_AT_X, 3.0], "goal_id": "q"}
    )
    assert msg is not None, err
    assert msg["status"] == "PLAN_ERROR" and msg["goal_id"] == "q", msg
    assert "ZeroDivisionError" in msg["message"] and "injected fault" in msg["message"], msg
    assert took_s < 4.0  # generous; a wedged worker answered only at query_timeout_s (5 s)

    # a goal: a PLAN_ERROR Path on the robot's path key
    p = send_goal(bus, paths, goal("bad", RAISES_AT_X, 3.0))
    assert p["status"] == "PLAN_ERROR" and "ZeroDivisionError" in p["message"], p

    # the worker goes on: the next query and goal are planned
    msg, err, _ = query(bus, {"start": list(START), "goal": list(END), "goal_id": "q2"})
    assert msg is not None and msg["status"] == "OK", err
    ok = send_goal(bus, paths, goal("good", *END))
    assert ok["status"] == "OK", ok

    st = stats(bus)
    assert st["errors"] == 2 and st["extra"]["by_status"]["PLAN_ERROR"] == 2, st
    assert planner.output().count("ZeroDivisionError('injected fault')") == 2  # once per kind


def test_bad_numbers_in_plan_requests_are_answered_promptly(router, bus, procs):
    MapServer(bus, ring(1))
    start(procs, router, PY, "-m", "services.planner")
    base = {"start": list(START), "goal": list(END), "goal_id": "q"}
    # a map version nobody announced: NO_MAP at once, the worker is not held for map_wait_s
    t0 = time.monotonic()
    for _ in range(5):
        msg, err, _ = query(bus, {**base, "min_map_version": 2**53})
        assert msg is not None and msg["status"] == "NO_MAP", err
        assert "never announced" in msg["message"], msg
    assert time.monotonic() - t0 < 5 * 2.0  # each would have waited map_wait_s (2 s)
    # radius 0 plans; a huge radius or clearance weight gets an answer, never an exception
    for extra, status in (
        ({"robot_radius_m": 0.0}, "OK"),
        ({"robot_radius_m": 5.0, "snap_tolerance_m": 100.0}, "START_OCCUPIED"),
        ({"clearance_weight": 1e4}, "OK"),
        ({"snap_tolerance_m": 100.0}, "OK"),
    ):
        msg, err, _ = query(bus, {**base, **extra})
        assert msg is not None and msg["status"] == status, (extra, msg, err)
    assert stats(bus)["errors"] == 0
