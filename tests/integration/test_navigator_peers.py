"""The navigator as a real process with late or restarting peers: it waits for a planner that is
not there yet ("waiting for planner") and drives once one answers; killed with SIGKILL mid-drive
and restarted, it resumes the goal; stopped cleanly, it forgets it. The localiser, motor gateway
and planner are stand-ins run by the test on the same loopback router."""

from __future__ import annotations

import json
import signal
from pathlib import Path

from tests.navigator_world import World, navigator
from tests.support import wait_until


def test_navigator_waits_for_a_late_planner_then_drives(router, procs):
    w = World(router)
    nav = navigator(procs, router)
    goal = {"x": 3.0, "y": 1.0, "tolerance_m": 0.1, "id": "late"}
    assert w.send_goal_until(goal, lambda: w.last_state().get("goal_id") == "late")
    # no planner for a while: the goal is not failed, NavState names what it waits for
    assert wait_until(lambda: "waiting for planner" in w.last_state()["reason"], 30)
    # several back-off rounds (0.5 s doubling to 4 s): four unanswered plan queries
    assert wait_until(lambda: w.navigator_stats().get("plan_failures", 0) >= 4, 60)
    st = w.last_state()
    assert st["state"] == "planning" and "waiting for planner" in st["reason"], st
    w.serve_plans()
    assert wait_until(lambda: w.last_state()["state"] in ("arrived", "failed"), 60)
    assert w.last_state()["state"] == "arrived", w.last_state()
    with w.lock:
        assert w.requests and w.requests[0]["start"] == [1.0, 1.0]
        assert [(c["kind"], c["magnitude"]) for c in w.commands] == [("forward", 200)]
    nav.signal(signal.SIGTERM)
    assert nav.p.wait(10) == 0
    assert "level=ERROR" not in nav.output()
    w.close()


def test_navigator_killed_mid_drive_resumes_the_goal_and_a_clean_stop_forgets_it(
    router, procs, tmp_path: Path
):
    w = World(router)
    w.serve_plans()
    state_dir = tmp_path / "state"
    saved = state_dir / "navigator-r1.json"
    flags = ("--set", f"state_dir={state_dir}")
    nav = navigator(procs, router, *flags)
    w.hold_forward = True
    goal = {"x": 3.0, "y": 1.0, "tolerance_m": 0.1, "id": "resume-me"}
    assert w.send_goal_until(goal, lambda: w.last_state()["state"] == "driving")
    assert json.loads(saved.read_text())["goal"]["id"] == "resume-me"
    nav.signal(signal.SIGKILL)
    nav.p.wait(10)
    with w.lock:
        w.robot["x"] = 1.5  # the drive got this far before the wheels stopped
        sent_before = len(w.commands)
    w.hold_forward = False
    nav2 = navigator(procs, router, *flags)
    assert wait_until(lambda: w.last_state()["state"] in ("arrived", "failed"), 60)
    final = w.last_state()
    assert final["state"] == "arrived" and final["goal_id"] == "resume-me", final
    with w.lock:
        assert w.requests[-1]["start"] == [1.5, 1.0]  # planned again from where it stood
        assert [(c["kind"], c["magnitude"]) for c in w.commands[sent_before:]] == [("forward", 150)]
    assert "resuming goal resume-me" in nav2.output()
    assert not saved.exists()  # arrived: nothing left to resume

    # a goal under way when the navigator is stopped cleanly is stopped and not resumed
    w.hold_forward = True
    goal2 = {"x": 5.0, "y": 1.0, "tolerance_m": 0.1, "id": "forget-me"}
    assert w.send_goal_until(goal2, lambda: w.last_state()["state"] == "driving")
    assert saved.exists()
    nav2.signal(signal.SIGTERM)
    assert nav2.p.wait(10) == 0
    with w.lock:
        assert w.commands[-1]["kind"] == "stop"
    assert not saved.exists()
    w.hold_forward = False
    n_states = len(w.states)
    navigator(procs, router, *flags)
    assert wait_until(lambda: len(w.states) > n_states + 4, 30)
    assert w.last_state()["state"] == "idle"
    w.close()
