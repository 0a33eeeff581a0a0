"""The navigator as a real process with late or restarting peers: it waits for a planner that is
not there yet ("waiting for planner") and drives once one answers; killed with SIGKILL mid-drive
and restarted, it resumes the goal; stopped cleanly, it forgets it. The localiser, motor gateway
and planner are stand-ins run by the test on the same loopback router."""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

from tests.support import PY, bus_args, open_bus, wait_until


class World:
    """A robot that does what the motor commands say, a localiser publishing its pose at 10 Hz,
    and (once `serve_plans()` is called) a planner answering a straight path."""

    def __init__(self, router: str) -> None:
        self.bus = open_bus(router)
        self.lock = threading.Lock()
        self.robot = {"x": 1.0, "y": 1.0, "theta": 0.0}
        self.commands: list[dict[str, Any]] = []
        self.states: list[dict[str, Any]] = []
        self.requests: list[dict[str, Any]] = []
        self.hold_forward = False  # acknowledge forwards but never finish them
        self.stop = threading.Event()
        self.bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", self.on_cmd)
        self.bus.subscribe("kinbot/r1/nav/state", "NavState", self.on_state)
        threading.Thread(target=self.localiser, daemon=True).start()

    def on_state(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            self.states.append(msg)

    def navigator_stats(self) -> dict[str, Any]:
        """The navigator's own figures (`extra` of its stats reply), {} when it does not answer."""
        replies = self.bus.get("kinbot/r1/navigator/stats", "Stats", timeout_s=2.0)
        return next((r.msg["extra"] for r in replies if r.msg is not None), {})

    def last_state(self) -> dict[str, Any]:
        with self.lock:
            return self.states[-1] if self.states else {"state": "", "reason": ""}

    def motor_state(self, ident: int, state: str) -> None:
        self.bus.publish(
            "kinbot/r1/motor/state",
            "MotorState",
            {
                "stamp_ns": time.time_ns(),
                "command_id": ident,
                "state": state,
                "reason": "",
                "travelled": 0,
                "target": 0,
                "link_ok": True,
            },
        )

    def execute(self, cmd: dict[str, Any]) -> None:
        self.motor_state(cmd["id"], "moving")
        if cmd["kind"] == "forward" and self.hold_forward:
            return
        time.sleep(0.1)
        with self.lock:
            m, r = cmd["magnitude"], self.robot
            if cmd["kind"] == "forward":
                r["x"] += m / 100 * math.cos(r["theta"])
                r["y"] += m / 100 * math.sin(r["theta"])
            else:
                r["theta"] += math.radians(m) * (1 if cmd["kind"] == "left" else -1)
        self.motor_state(cmd["id"], "done")

    def on_cmd(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            self.commands.append(msg)
        if msg["kind"] in ("forward", "left", "right"):
            threading.Thread(target=self.execute, args=(msg,), daemon=True).start()

    def localiser(self) -> None:
        while not self.stop.is_set():
            with self.lock:
                pose = {
                    "stamp_ns": time.time_ns(),
                    **self.robot,
                    "cov": [0.0] * 9,
                    "converged": True,
                    "confidence": 0.9,
                    "particles": 100,
                    "mode": "tracking",
                }
            self.bus.publish("kinbot/r1/pose", "PoseEstimate", pose)
            self.stop.wait(0.1)

    def serve_plans(self) -> None:
        def plan(req: dict[str, Any] | None, _key: str, _params: dict[str, str]) -> dict[str, Any]:
            assert req is not None
            with self.lock:
                self.requests.append(req)
            return {
                "stamp_ns": time.time_ns(),
                "goal_id": req["goal_id"],
                "status": "OK",
                "message": "",
                "waypoints": [req["start"], req["goal"]],
                "raw_length_m": 1.0,
                "length_m": 1.0,
                "map_version": 1,
                "time_ms": 1.0,
            }

        self.bus.queryable("kinbot/site/lab/plan", "Path", plan, request_schema="PlanRequest")

    def send_goal_until(self, goal: dict[str, Any], pred: Any) -> bool:
        """The goal again until `pred()` (the navigator's subscription may not be routed yet)."""

        def sent() -> bool:
            if pred():
                return True
            self.bus.publish("kinbot/r1/goal", "Goal", {"stamp_ns": time.time_ns(), **goal})
            return False

        return bool(wait_until(sent, 30, interval_s=0.5))

    def close(self) -> None:
        self.stop.set()
        self.bus.close()


def navigator(procs: Any, router: str, *extra: str) -> Any:
    p = procs(
        PY,
        "-m",
        "services.navigator",
        *bus_args(router),
        "--set",
        "site=lab",
        "--set",
        "pose_settle_s=0.15",
        *extra,
    )
    p.wait_for("navigator ready", 60)
    return p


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
