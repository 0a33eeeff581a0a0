"""The navigator as a real process on a loopback router, against a stand-in planner (the plan
queryable), motor gateway and localiser run by the test: a goal is planned, driven segment by
segment and arrived at; NavState is published and answered; SIGTERM exits cleanly."""

from __future__ import annotations

import signal

from tests.navigator_world import World, navigator
from tests.support import wait_until


def test_navigator_service_drives_a_planned_path_to_the_goal(router, procs):
    w = World(router)
    w.serve_plans(via=([3.0, 1.0],), length_m=3.0)
    proc = navigator(procs, router)
    # NavState at >= 2 Hz even when idle: its arrival shows our subscriptions are routed
    assert wait_until(lambda: len(w.states) >= 2, 10)
    assert w.last_state()["state"] == "idle"
    goal = {"x": 3.0, "y": 2.0, "tolerance_m": 0.1, "id": "g7"}
    # the goal again until the navigator has asked for a plan
    assert w.send_goal_until(goal, lambda: bool(w.requests))
    assert wait_until(lambda: w.last_state()["state"] in ("arrived", "failed"), 20)
    with w.lock:
        final = w.states[-1]
        kinds = [(c["kind"], c["magnitude"]) for c in w.commands]
        seen = [s["state"] for s in w.states]
    assert final["state"] == "arrived", final
    assert final["goal"] == [3.0, 2.0] and final["goal_id"] == "g7" and final["progress"] == 1.0
    assert kinds == [("forward", 200), ("left", 90), ("forward", 100)]
    assert {"planning", "driving", "turning"} <= set(seen)
    assert w.requests[0]["start"] == [1.0, 1.0] and w.requests[0]["goal"] == [3.0, 2.0]
    assert w.paths and w.paths[0]["goal_id"] == "g7"  # republished for the obstacle watch
    replies = w.bus.get("kinbot/r1/nav/state", "NavState")
    assert replies and replies[0].msg is not None and replies[0].msg["state"] == "arrived"

    proc.signal(signal.SIGTERM)
    assert proc.p.wait(10) == 0
    assert "level=ERROR" not in proc.output()
    w.close()
