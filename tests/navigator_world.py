"""Stand-ins for the navigator's peers (localiser, motor gateway, planner) on a loopback router,
and the navigator itself as a real process."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from tests.support import PY, bus_args, motor_state, open_bus, tracked_pose, wait_until


class World:
    """A robot that does what the motor commands say, a localiser publishing its pose at 10 Hz,
    and (once `serve_plans()` is called) a planner answering a path through `via`. Every
    motor command, NavState and Path the navigator sends, and every plan request, is kept."""

    def __init__(self, router: str) -> None:
        self.bus = open_bus(router)
        self.lock = threading.Lock()
        self.robot = {"x": 1.0, "y": 1.0, "theta": 0.0}
        self.commands: list[dict[str, Any]] = []
        self.states: list[dict[str, Any]] = []
        self.paths: list[dict[str, Any]] = []
        self.requests: list[dict[str, Any]] = []
        self.hold_forward = False  # acknowledge forwards but never finish them
        self.stop = threading.Event()
        self.bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", self.on_cmd)
        self.bus.subscribe("kinbot/r1/nav/state", "NavState", self._keep(self.states))
        self.bus.subscribe("kinbot/r1/path", "Path", self._keep(self.paths))
        threading.Thread(target=self.localiser, daemon=True).start()

    def _keep(self, into: list[dict[str, Any]]) -> Any:
        def cb(msg: dict[str, Any], _key: str) -> None:
            with self.lock:
                into.append(msg)

        return cb

    def navigator_stats(self) -> dict[str, Any]:
        """The navigator's own figures (`extra` of its stats reply), {} when it does not answer."""
        replies = self.bus.get("kinbot/r1/navigator/stats", "Stats", timeout_s=2.0)
        return next((r.msg["extra"] for r in replies if r.msg is not None), {})

    def last_state(self) -> dict[str, Any]:
        with self.lock:
            return self.states[-1] if self.states else {"state": "", "reason": ""}

    def motor_state(self, ident: int, state: str) -> None:
        self.bus.publish("kinbot/r1/motor/state", "MotorState", motor_state(ident, state))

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
                pose = tracked_pose(**self.robot)
            self.bus.publish("kinbot/r1/pose", "PoseEstimate", pose)
            self.stop.wait(0.1)

    def serve_plans(self, via: tuple[list[float], ...] = (), length_m: float = 1.0) -> None:
        """Answer plan requests with start, `via`, goal (`length_m` is what the reply says)."""

        def plan(req: dict[str, Any] | None, _key: str, _params: dict[str, str]) -> dict[str, Any]:
            assert req is not None
            with self.lock:
                self.requests.append(req)
            return {
                "stamp_ns": time.time_ns(),
                "goal_id": req["goal_id"],
                "status": "OK",
                "message": "",
                "waypoints": [req["start"], *via, req["goal"]],
                "raw_length_m": length_m,
                "length_m": length_m,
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


def navigator(procs: Any, router: str, *extra: str, pose_settle_s: float = 0.15) -> Any:
    """The navigator for site lab, once it says it is ready."""
    settle = f"pose_settle_s={pose_settle_s}"
    p = procs(
        PY,
        "-m",
        "services.navigator",
        *bus_args(router),
        "--set",
        "site=lab",
        "--set",
        settle,
        *extra,
    )
    p.wait_for("navigator ready", 60)
    return p
