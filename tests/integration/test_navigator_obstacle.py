"""The navigator and the obstacle watch as real processes together, around a stand-in robot
(motor gateway, localiser and depth camera played by the test from a world of boxes) and a
stand-in planner and map store: a box that steps away is waited for, a box that stays is
patched into the map and driven around."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest

from evaluation.synthetic.depth_scene import box_frame
from tests.navigator_world import navigator
from tests.support import PY, bus_args, motor_state, open_bus, tracked_pose, wait_until

SPEED_M_S = 1.0
TURN_DEG_S = 180.0
BOX = ((1.85, -0.2, 0.0), (2.15, 0.2, 0.5))  # map frame, on the straight path to (3, 0)


class World:
    """The stand-in robot: executes motion commands (honouring pause/resume/stop), publishes
    motor state, odometry, a converged pose and 320x240 depth frames of the boxes."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.lock = threading.Lock()
        self.x = self.y = self.theta = 0.0
        self.boxes: list = [BOX]
        self.motion: dict[str, Any] | None = None
        self.paused = False
        self.map_version = 1
        self.patches: list[dict[str, Any]] = []
        self.commands: list[dict[str, Any]] = []
        self.states: list[str] = []
        self.stop = threading.Event()
        self.seq = 0

    def motor_state(self, ident: int, state: str, reason: str = "") -> None:
        self.bus.publish("kinbot/r1/motor/state", "MotorState", motor_state(ident, state, reason))

    def on_cmd(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            self.commands.append(msg)
            k = msg["kind"]
            if k in ("forward", "left", "right"):
                self.motion = {"id": msg["id"], "kind": k, "left": float(msg["magnitude"])}
                self.paused = False
                out = (msg["id"], "moving")
            elif k == "pause" and self.motion is not None:
                self.paused = True
                out = (self.motion["id"], "paused")
            elif k == "resume" and self.motion is not None and self.paused:
                self.paused = False
                out = (self.motion["id"], "moving")
            elif k == "stop":
                ident = self.motion["id"] if self.motion else 0
                self.motion, self.paused = None, False
                out = (ident, "stopped")
            else:
                return
        self.motor_state(*out)

    def on_nav(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            if not self.states or self.states[-1] != msg["state"]:
                self.states.append(msg["state"])

    def plan(self, req: dict[str, Any] | None, _key: str, _p: dict[str, str]) -> dict[str, Any]:
        assert req is not None
        (sx, sy), (gx, gy) = req["start"], req["goal"]
        with self.lock:
            patched = self.map_version > 1
        wp = [[sx, sy], [sx, 0.8], [3.0, 0.8], [gx, gy]] if patched else [[sx, sy], [gx, gy]]
        return {
            "stamp_ns": time.time_ns(),
            "goal_id": req["goal_id"],
            "status": "OK",
            "message": "",
            "waypoints": wp,
            "raw_length_m": 0.0,
            "length_m": 0.0,
            "map_version": self.map_version,
            "time_ms": 1.0,
        }

    def patch(self, req: dict[str, Any] | None, _key: str, _p: dict[str, str]) -> dict[str, Any]:
        assert req is not None
        with self.lock:
            self.patches.append(req)
            self.map_version += 1
            v = self.map_version
        threading.Timer(
            0.1,
            lambda: self.bus.publish(
                "kinbot/site/lab/map/version",
                "MapVersion",
                {"stamp_ns": time.time_ns(), "site": "lab", "version": v, "reason": "patch"},
            ),
        ).start()
        return {"stamp_ns": time.time_ns(), "ok": True, "version": v, "code": "OK", "reason": ""}

    def local_boxes(self) -> list:
        c, s = math.cos(self.theta), math.sin(self.theta)
        out = []
        for (x0, y0, z0), (x1, y1, z1) in self.boxes:
            pts = [
                ((x - self.x) * c + (y - self.y) * s, -(x - self.x) * s + (y - self.y) * c)
                for x in (x0, x1)
                for y in (y0, y1)
            ]
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            out.append(((min(xs), min(ys), z0), (max(xs), max(ys), z1)))
        return out

    def step(self, dt: float) -> None:
        done = None
        with self.lock:
            m = self.motion
            if m is not None and not self.paused:
                if m["kind"] == "forward":
                    d = min(m["left"] / 100, SPEED_M_S * dt)
                    self.x += d * math.cos(self.theta)
                    self.y += d * math.sin(self.theta)
                    m["left"] -= d * 100
                else:
                    a = min(m["left"], TURN_DEG_S * dt)
                    self.theta += math.radians(a) * (1 if m["kind"] == "left" else -1)
                    m["left"] -= a
                if m["left"] <= 1e-6:
                    done, self.motion = m["id"], None
            moving = self.motion is not None and not self.paused
            pose = {"x": self.x, "y": self.y, "theta": self.theta}
            boxes = self.local_boxes()
            self.seq += 1
            seq = self.seq
        if done is not None:
            self.motor_state(done, "done")
        now = time.time_ns()
        self.bus.publish(
            "kinbot/r1/odom",
            "Odometry",
            {"stamp_ns": now, "seq": seq, **pose, "left_m": 0.0, "right_m": 0.0, "moving": moving},
        )
        self.bus.publish("kinbot/r1/pose", "PoseEstimate", tracked_pose(**pose, stamp_ns=now))
        self.bus.publish(
            "kinbot/r1/depth", "DepthFrame", box_frame(boxes, width=320, stamp_ns=now, seq=seq)
        )

    def run(self) -> None:
        dt = 1 / 15
        nxt = time.monotonic()
        while not self.stop.is_set():
            self.step(dt)
            nxt += dt
            self.stop.wait(max(0.0, nxt - time.monotonic()))


@pytest.fixture
def world(router, procs):
    bus = open_bus(router)
    w = World(bus)
    bus.subscribe("kinbot/r1/motor/cmd", "MotionCommand", w.on_cmd)
    bus.subscribe("kinbot/r1/nav/state", "NavState", w.on_nav)
    bus.queryable("kinbot/site/lab/plan", "Path", w.plan, request_schema="PlanRequest")
    bus.queryable("kinbot/site/lab/map/patch", "PatchReply", w.patch, request_schema="MapPatch")
    watch = procs(
        PY,
        "-m",
        "services.obstacle_watch",
        *bus_args(router),
        "--set",
        "site=lab",
        "--set",
        "static_after_s=1.5",
    )
    nav = navigator(procs, router, pose_settle_s=0.1)
    watch.wait_for("watching kinbot/r1/depth", 30)
    sim = threading.Thread(target=w.run, daemon=True)
    sim.start()
    assert wait_until(lambda: bool(w.states), 10)  # the navigator's NavState reaches us
    yield w, bus, nav, watch
    w.stop.set()
    sim.join(2)
    bus.close()


def send_goal(w: World, bus: Any) -> None:
    goal = {"stamp_ns": time.time_ns(), "x": 3.0, "y": 0.0, "tolerance_m": 0.1, "id": "g1"}

    def moving() -> bool:  # the goal again until the navigator has sent a motion
        if w.commands:
            return True
        bus.publish("kinbot/r1/goal", "Goal", goal)
        return False

    assert wait_until(moving, 10, interval_s=0.5)


@pytest.mark.slow
def test_a_box_that_steps_away_is_waited_for_and_the_robot_resumes(world):
    w, bus, nav, watch = world
    send_goal(w, bus)
    assert wait_until(lambda: "paused" in w.states, 10)
    with w.lock:
        stopped_at = w.x
    assert 0.7 < 1.85 - stopped_at < 1.0  # paused about the stopping distance before it
    time.sleep(0.5)
    with w.lock:
        w.boxes = []  # it walks away
    assert wait_until(lambda: w.states[-1] in ("arrived", "failed"), 15)
    assert w.states[-1] == "arrived", w.states
    kinds = [c["kind"] for c in w.commands]
    assert "pause" in kinds and "resume" in kinds and not w.patches
    assert "replanning" not in w.states
    with w.lock:
        assert math.hypot(w.x - 3.0, w.y) < 0.1
    assert "level=ERROR" not in nav.output() + watch.output()


@pytest.mark.slow
def test_a_box_that_stays_is_patched_and_the_robot_goes_around_it(world):
    w, bus, nav, watch = world
    send_goal(w, bus)
    assert wait_until(lambda: w.states[-1] in ("arrived", "failed"), 30)
    assert w.states[-1] == "arrived", w.states
    assert "paused" in w.states and "replanning" in w.states
    assert len(w.patches) == 1
    xs = [p[0] for p in w.patches[0]["polygon"]]
    assert abs(min(xs) - 1.80) < 0.03  # the box's front face, grown by the margin
    with w.lock:
        assert math.hypot(w.x - 3.0, w.y) < 0.1
    assert "level=ERROR" not in nav.output() + watch.output()
