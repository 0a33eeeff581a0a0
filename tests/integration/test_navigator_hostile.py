"""The navigator as a real process with the real planner process, whose plan raises for one
goal: the goal fails at once with the planner's reason (no silent `planning`), a goal far
outside the map fails with OUT_OF_MAP, and the next goal is driven to."""

from __future__ import annotations

import signal
from typing import Any

from tests.integration.test_navigator_peers import World, navigator
from tests.integration.test_planner_hostile import FAULTY, RAISES_AT_X
from tests.integration.test_planner_service import SITE, MapServer, ring
from tests.support import PY, bus_args


def test_navigator_says_why_when_the_planner_fails(router, procs):
    w = World(router)
    MapServer(w.bus, ring(1))
    planner = procs(PY, "-c", FAULTY, "serve", *bus_args(router), "--set", f"site={SITE}")
    planner.wait_for("map version 1 loaded", 30)
    nav = navigator(procs, router)

    def ended(gid: str) -> Any:
        def pred() -> bool:
            st = w.last_state()
            return st.get("goal_id") == gid and st["state"] in ("arrived", "failed")

        return pred

    # the plan raises inside the planner: failed with its reason within seconds, not a wait
    assert w.send_goal_until(
        {"x": RAISES_AT_X, "y": 1.0, "tolerance_m": 0.1, "id": "bad"}, ended("bad")
    )
    st = w.last_state()
    assert st["state"] == "failed" and st["reason"].startswith("PLAN_ERROR"), st
    assert "ZeroDivisionError" in st["reason"], st

    assert w.send_goal_until(
        {"x": 99999.0, "y": -99999.0, "tolerance_m": 0.1, "id": "far"}, ended("far")
    )
    st = w.last_state()
    assert st["state"] == "failed" and "OUT_OF_MAP" in st["reason"], st

    assert w.send_goal_until({"x": 3.0, "y": 1.0, "tolerance_m": 0.1, "id": "ok"}, ended("ok"))
    assert w.last_state()["state"] == "arrived", w.last_state()
    with w.lock:
        assert all(s["reason"] for s in w.states), [s for s in w.states if not s["reason"]]

    nav.signal(signal.SIGTERM)
    assert nav.p.wait(10) == 0
    assert "level=ERROR" not in nav.output()
    planner.signal(signal.SIGTERM)
    assert planner.p.wait(10) == 0
    w.close()
