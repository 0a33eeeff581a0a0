"""The obstacle watch as a real process on a loopback router: frames in, events, a pause and a
map patch out; stale depth pauses; SIGTERM exits cleanly."""

from __future__ import annotations

import signal
import threading
import time
from typing import Any

import numpy as np

from evaluation.synthetic.depth_scene import box_frame
from tests.support import PY, bus_args, motor_state, open_bus, tracked_pose, wait_until

BOX_AHEAD = ((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))  # 0.7 m ahead of the robot, in the corridor


def test_obstacle_watch_service_pauses_patches_and_stops_cleanly(router, procs):
    bus = open_bus(router)
    events: list[dict[str, Any]] = []
    commands: list[dict[str, Any]] = []
    patches: list[dict[str, Any]] = []
    lock = threading.Lock()

    def keep(into: list) -> Any:
        def cb(msg: dict[str, Any], _key: str) -> None:
            with lock:
                into.append(msg)

        return cb

    def store(req: dict[str, Any] | None, _key: str, _params: dict[str, str]) -> dict[str, Any]:
        assert req is not None
        with lock:
            patches.append(req)
        return {"stamp_ns": time.time_ns(), "ok": True, "version": 7, "code": "OK", "reason": ""}

    bus.subscribe("kinbot/r1/obstacle", "ObstacleEvent", keep(events))
    bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", keep(commands))
    bus.queryable("kinbot/site/lab/map/patch", "PatchReply", store, request_schema="MapPatch")

    proc = procs(
        PY,
        "-m",
        "services.obstacle_watch",
        *bus_args(router),
        "--set",
        "static_after_s=1.0",
        "--set",
        "site=lab",
    )
    proc.wait_for("watching kinbot/r1/depth", 30)

    path = {
        "stamp_ns": time.time_ns(),
        "goal_id": "g1",
        "status": "OK",
        "message": "",
        "waypoints": [[1.0, 1.0], [4.0, 1.0], [4.0, 3.0]],
        "raw_length_m": 5.0,
        "length_m": 5.0,
        "map_version": 6,
        "time_ms": 1.0,
    }
    pose = tracked_pose(2.0, 1.0, 0.0)

    def motor(state: str) -> None:
        bus.publish("kinbot/r1/motor/state", "MotorState", motor_state(5, state, target=100))

    seq = [0]

    def frame(boxes: list) -> None:
        seq[0] += 1
        bus.publish(
            "kinbot/r1/depth", "DepthFrame", box_frame(boxes, stamp_ns=time.time_ns(), seq=seq[0])
        )

    def latest_state() -> str | None:
        with lock:
            return events[-1]["state"] if events else None

    # until the service's subscriptions are routed, repeat the context with every frame
    def blocked_and_paused() -> bool:
        bus.publish("kinbot/r1/path", "Path", path)
        bus.publish("kinbot/r1/pose", "PoseEstimate", pose)
        motor("moving")
        frame([BOX_AHEAD])
        time.sleep(0.05)
        with lock:
            return any(e["blocked"] and e["state"] == "blocked" for e in events) and any(
                c["kind"] == "pause" for c in commands
            )

    assert wait_until(blocked_and_paused, 20, interval_s=0.05)
    with lock:
        # (a stale event, frames late on a loaded machine, is blocked too, at no distance)
        ev = next(e for e in events if e["blocked"] and e["state"] == "blocked")
    assert abs(ev["distance_m"] - 0.7) < 0.02 and ev["segment"] == 0 and ev["points"] > 1000

    # for people watching: the corridor from the robot along the path and the box's face,
    # in the map frame (once the pose has reached the watch)
    def placed() -> dict[str, Any] | None:
        bus.publish("kinbot/r1/pose", "PoseEstimate", pose)
        frame([BOX_AHEAD])
        with lock:
            return next((e for e in events if e["blocked"] and e["corridor"]), None)

    shown = wait_until(placed, 10, interval_s=0.05)
    assert shown is not None
    corridor = np.array(shown["corridor"])
    assert len(corridor) == 8 and corridor[0].tolist() == [2.0, 1.23]  # two boxes, 0.23 m wide
    face = np.array(shown["blocking_points"])
    assert 3 <= len(face) <= 64 and np.all(np.abs(face[:, 0] - 2.7) < 0.02)

    # the robot stops; the box stays: static after 1 s, patched into the map frame
    motor("paused")

    def static() -> bool:
        frame([BOX_AHEAD])
        return latest_state() == "static"

    assert wait_until(static, 10, interval_s=0.05)
    assert wait_until(lambda: bool(patches), 5)
    poly = np.array(patches[0]["polygon"])
    # the box's front face in the map: x = 2.0 + 0.7, y = 1.0 +- 0.2 (plus the 5 cm margin)
    assert abs(poly[:, 0].min() - 2.65) < 0.02
    assert abs(poly[:, 1].min() - 0.75) < 0.02 and abs(poly[:, 1].max() - 1.25) < 0.02
    assert patches[0]["robot"] == "r1"
    assert wait_until(lambda: "map patch applied, map version 7" in proc.output(), 5)

    # moving without depth frames is unsafe: stale, and a pause
    with lock:
        n_pauses = sum(c["kind"] == "pause" for c in commands)
    motor("moving")
    assert wait_until(lambda: latest_state() == "stale", 5)
    assert wait_until(lambda: sum(c["kind"] == "pause" for c in commands) > n_pauses, 5)

    proc.signal(signal.SIGTERM)
    assert proc.p.wait(10) == 0
    assert "stopped" in proc.output() and "level=ERROR" not in proc.output()
    bus.close()
