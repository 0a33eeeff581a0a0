"""The navigator as a real process on a loopback router, against a stand-in planner (the plan
queryable), motor gateway and localiser run by the test: a goal is planned, driven segment by
segment and arrived at; NavState is published and answered; SIGTERM exits cleanly."""

from __future__ import annotations

import math
import signal
import threading
import time
from typing import Any

from tests.support import PY, bus_args, open_bus, wait_until


def test_navigator_service_drives_a_planned_path_to_the_goal(router, procs):
    bus = open_bus(router)
    lock = threading.Lock()
    robot = {"x": 1.0, "y": 1.0, "theta": 0.0}
    commands: list[dict[str, Any]] = []
    states: list[dict[str, Any]] = []
    paths: list[dict[str, Any]] = []
    requests: list[dict[str, Any]] = []
    stop = threading.Event()

    def pose() -> dict[str, Any]:
        with lock:
            return {
                "stamp_ns": time.time_ns(),
                **robot,
                "cov": [0.0] * 9,
                "converged": True,
                "confidence": 0.9,
                "particles": 100,
                "mode": "tracking",
            }

    def motor_state(ident: int, state: str) -> None:
        bus.publish(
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

    def execute(cmd: dict[str, Any]) -> None:
        motor_state(cmd["id"], "moving")
        time.sleep(0.1)
        with lock:
            m = cmd["magnitude"]
            if cmd["kind"] == "forward":
                robot["x"] += m / 100 * math.cos(robot["theta"])
                robot["y"] += m / 100 * math.sin(robot["theta"])
            elif cmd["kind"] in ("left", "right"):
                robot["theta"] += math.radians(m) * (1 if cmd["kind"] == "left" else -1)
        motor_state(cmd["id"], "done")

    def on_cmd(msg: dict[str, Any], _key: str) -> None:
        with lock:
            commands.append(msg)
        if msg["kind"] in ("forward", "left", "right"):
            threading.Thread(target=execute, args=(msg,), daemon=True).start()

    def plan(req: dict[str, Any] | None, _key: str, _params: dict[str, str]) -> dict[str, Any]:
        assert req is not None
        with lock:
            requests.append(req)
        return {
            "stamp_ns": time.time_ns(),
            "goal_id": req["goal_id"],
            "status": "OK",
            "message": "",
            "waypoints": [req["start"], [3.0, 1.0], req["goal"]],
            "raw_length_m": 3.0,
            "length_m": 3.0,
            "map_version": 1,
            "time_ms": 1.0,
        }

    def localiser() -> None:
        while not stop.is_set():
            bus.publish("kinbot/r1/pose", "PoseEstimate", pose())
            stop.wait(0.1)

    def keep(into: list) -> Any:
        def cb(msg: dict[str, Any], _key: str) -> None:
            with lock:
                into.append(msg)

        return cb

    bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", on_cmd)
    bus.subscribe("kinbot/r1/nav/state", "NavState", keep(states))
    bus.subscribe("kinbot/r1/path", "Path", keep(paths))
    bus.queryable("kinbot/site/lab/plan", "Path", plan, request_schema="PlanRequest")
    threading.Thread(target=localiser, daemon=True).start()

    proc = procs(
        PY,
        "-m",
        "services.navigator",
        *bus_args(router),
        "--set",
        "site=lab",
        "--set",
        "pose_settle_s=0.15",
    )
    proc.wait_for("navigator ready", 30)
    # NavState at >= 2 Hz even when idle: its arrival shows our subscriptions are routed
    assert wait_until(lambda: len(states) >= 2, 10)
    with lock:
        assert states[-1]["state"] == "idle"
    goal = {"stamp_ns": time.time_ns(), "x": 3.0, "y": 2.0, "tolerance_m": 0.1, "id": "g7"}

    def planned() -> bool:  # the goal again until the navigator has asked for a plan
        if requests:
            return True
        bus.publish("kinbot/r1/goal", "Goal", goal)
        return False

    assert wait_until(planned, 10, interval_s=0.5)
    assert wait_until(lambda: states and states[-1]["state"] in ("arrived", "failed"), 20)
    with lock:
        final = states[-1]
        kinds = [(c["kind"], c["magnitude"]) for c in commands]
        seen = [s["state"] for s in states]
    assert final["state"] == "arrived", final
    assert final["goal"] == [3.0, 2.0] and final["goal_id"] == "g7" and final["progress"] == 1.0
    assert kinds == [("forward", 200), ("left", 90), ("forward", 100)]
    assert {"planning", "driving", "turning"} <= set(seen)
    assert requests[0]["start"] == [1.0, 1.0] and requests[0]["goal"] == [3.0, 2.0]
    assert paths and paths[0]["goal_id"] == "g7"  # republished for the obstacle watch
    replies = bus.get("kinbot/r1/nav/state", "NavState")
    assert replies and replies[0].msg is not None and replies[0].msg["state"] == "arrived"

    stop.set()
    proc.signal(signal.SIGTERM)
    assert proc.p.wait(10) == 0
    assert "level=ERROR" not in proc.output()
    bus.close()
