"""`python -m services.navigator [bus flags]`: the navigator service around `Executive`.

Inputs: kinbot/<robot>/goal (Goal), pose (PoseEstimate), path (Path), obstacle
(ObstacleEvent), motor/state (MotorState), kinbot/site/<site>/map/version (MapVersion).
Outputs: kinbot/<robot>/motor/cmd (MotionCommand), nav/state (NavState, on change and at
`state_rate_hz`), a queryable kinbot/<robot>/nav/state answering the latest NavState, plan
queries to kinbot/site/<site>/plan (PlanRequest → Path), and the path adopted from a query
republished on kinbot/<robot>/path so the obstacle watch watches it.

Every callback only queues its message; one worker thread owns the Executive, so it is never
entered from two threads. Plan queries run on their own short-lived threads and come back
through the queue.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from common import service
from common.bus import Publisher, Reply
from common.errors import KinbotError, MessageError
from common.messages import Goal, MotionCommand, NavState, Path, PlanRequest
from common.service import Context

from .executive import ACTIVE, Executive, NavParams
from .goalfile import GoalFile


@dataclass(frozen=True)
class NavigatorConfig(NavParams):
    """The `navigator:` block of deploy/params.yaml (NavParams + the service's own)."""

    site: str = "lab"
    state_rate_hz: float = 4.0  # NavState is published at least this often
    tick_s: float = 0.05  # timers of the executive are checked this often
    plan_query_timeout_s: float = 8.0
    # the active goal is kept in <state_dir>/navigator-<robot>.json and resumed after a crash;
    # "" keeps nothing
    state_dir: str = ""


class NavigatorService:
    def __init__(self, cfg: NavigatorConfig, ctx: Context) -> None:
        self.cfg, self.ctx, self.bus = cfg, ctx, ctx.bus
        # command ids start from the clock so a restart does not reuse the last run's ids
        self.ex = Executive(
            cfg, first_id=1 + (time.time_ns() // 1_000_000) % 1_000_000_000, robot=ctx.robot
        )
        self.inbox: queue.Queue[tuple[str, Any, Any]] = queue.Queue()
        self.lock = threading.Lock()
        self.latest = self.ex.nav_state(time.time_ns())
        self.plan_queries = 0
        self.plan_failures = 0
        self.commands_sent = 0
        self._last_pub = 0.0
        self._last_key: tuple[Any, ...] = ()
        self.cmd: Publisher[MotionCommand] = self.bus.publisher(
            self.bus.key("motor/cmd"), "MotionCommand", express=True
        )
        self.state_pub: Publisher[NavState] = self.bus.publisher(
            self.bus.key("nav/state"), "NavState"
        )
        self.path_pub: Publisher[Path] = self.bus.publisher(self.bus.key("path"), "Path")
        self.goal_file = GoalFile(cfg.state_dir, ctx.robot)
        self.saved = False  # the goal file holds the active goal
        self.resumed = 0

    def resume(self) -> None:
        """Take up the goal a crashed navigator was driving to (before the worker starts)."""
        try:
            saved = self.goal_file.load()
        except KinbotError as e:
            self.ctx.log.warning("saved goal ignored: %s", e)
            self.goal_file.clear()
            return
        if saved is None:
            return
        goal, age_s = saved
        if age_s >= self.cfg.goal_timeout_s:
            self.ctx.log.info("saved goal %r is %.0f s old: not resumed", goal.get("id", ""), age_s)
            self.goal_file.clear()
            return
        self.ctx.log.info(
            "resuming goal %s at (%.2f, %.2f), %.1f s old",
            goal.get("id", ""),
            goal["x"],
            goal["y"],
            age_s,
        )
        self.ex.on_goal(goal, time.monotonic(), age_s=age_s)
        self.saved, self.resumed = True, 1
        self.apply()

    def inbound(self, kind: str) -> Any:
        def cb(msg: Mapping[str, Any], _key: str) -> None:  # the executive's on_<kind> types it
            self.inbox.put((kind, msg, None))

        return cb

    def loop(self) -> None:
        ex = self.ex
        while self.ctx.running():
            try:
                kind, msg, extra = self.inbox.get(timeout=self._tick_wait_s())
            except queue.Empty:
                kind, msg, extra = "tick", None, None
            now = time.monotonic()
            try:
                if kind == "goal":
                    goal: Goal = msg
                    self.ctx.log.info(
                        "goal %s at (%.2f, %.2f)", goal.get("id", ""), goal["x"], goal["y"]
                    )
                    ex.on_goal(goal, now)
                    if ex.state in ACTIVE:
                        self.goal_file.save(goal)
                        self.saved = True
                elif kind == "pose":
                    ex.on_pose(msg, now)
                elif kind == "path":
                    ex.on_path(msg, now, token=extra)
                elif kind == "plan_failed":
                    ex.on_plan_failed(extra, msg, now)
                elif kind == "plan_refused":
                    ex.on_plan_failed(extra, msg, now, final=True)
                elif kind == "obstacle":
                    ex.on_obstacle(msg, now)
                elif kind == "motor":
                    ex.on_motor(msg, now)
                elif kind == "map_version":
                    ex.on_map_version(msg, now)
                ex.tick(now)
                self.apply()
            except Exception as e:  # noqa: BLE001 - one bad step must not end the executive
                self.bus.counters.error(f"navigator {kind}", e)

    def _tick_wait_s(self) -> float:
        """How long the worker may wait for a message: tick_s while a goal is active (its
        timers), else until the next NavState is due (nothing else happens on a tick)."""
        if self.ex.state in ACTIVE:
            return self.cfg.tick_s
        due = self._last_pub + 1.0 / self.cfg.state_rate_hz - time.monotonic()
        return max(self.cfg.tick_s, due)

    def apply(self) -> None:
        out = self.ex.take()
        if self.saved and self.ex.state not in ACTIVE:
            self.goal_file.clear()  # arrived or failed: nothing to resume
            self.saved = False
        for c in out.commands:
            self.cmd.put({"stamp_ns": time.time_ns(), **c})
            self.commands_sent += 1
        for p in out.paths:
            self.path_pub.put(p)
        for token, req in out.plan_requests:
            self.plan_queries += 1
            threading.Thread(
                target=self.ask_planner, args=(token, req), daemon=True, name="plan-query"
            ).start()
        ns = self.ex.nav_state(time.time_ns())
        key = (
            ns["state"],
            ns["goal"],
            ns["goal_id"],
            ns["segment"],
            ns["segments"],
            ns["reason"],
            round(ns["progress"], 2),
        )
        now = time.monotonic()
        if key != self._last_key or now - self._last_pub >= 1.0 / self.cfg.state_rate_hz:
            if not self._last_key or ns["state"] != self._last_key[0]:
                self.ctx.log.info(
                    "state %s",
                    ns["state"],
                    extra={"fields": {"reason": repr(ns["reason"]), "segment": ns["segment"]}},
                )
            self.state_pub.put(ns)
            self._last_key, self._last_pub = key, now
        with self.lock:
            self.latest = ns

    def ask_planner(self, token: int, req: PlanRequest) -> None:
        key = f"kinbot/site/{self.cfg.site}/plan"
        try:
            replies: list[Reply[Path]] = self.bus.get(
                key, "Path", req, "PlanRequest", self.cfg.plan_query_timeout_s
            )
        except MessageError as e:  # our request breaks its schema (a goal or pose out of
            self.plan_failures += 1  # range): asking again would not help
            self.inbox.put(("plan_refused", f"PlanRequest: {e}", token))
            return
        except Exception as e:  # noqa: BLE001 - reported to the executive as a failed plan
            self.inbox.put(("plan_failed", f"query {key} failed: {e}", token))
            return
        for r in replies:
            if r.msg is not None:
                self.inbox.put(("path", r.msg, token))
                return
        self.plan_failures += 1
        why = "; ".join(r.error or "" for r in replies) or "no reply"
        self.inbox.put(("plan_failed", f"{key}: {why}", token))

    def nav_state(self, _req: Any, _key: str, _params: dict[str, str]) -> NavState:
        with self.lock:
            return self.latest.copy()

    def stats(self) -> dict[str, Any]:
        with self.lock:
            state = self.latest["state"]
        return {
            "state": state,
            "commands_sent": self.commands_sent,
            "plan_queries": self.plan_queries,
            "plan_failures": self.plan_failures,
            "goals_resumed": self.resumed,
            "inbox": self.inbox.qsize(),
        }

    def shutdown(self) -> None:
        """A clean stop: the robot stops and the goal is not resumed at the next start."""
        self.ex.halt()
        self.apply()
        self.goal_file.clear()


def run(cfg: NavigatorConfig, ctx: Context) -> None:
    svc = NavigatorService(cfg, ctx)
    bus = ctx.bus
    bus.subscribe(bus.key("goal"), "Goal", svc.inbound("goal"))
    bus.subscribe(bus.key("pose"), "PoseEstimate", svc.inbound("pose"))
    bus.subscribe(bus.key("path"), "Path", svc.inbound("path"))
    bus.subscribe(bus.key("obstacle"), "ObstacleEvent", svc.inbound("obstacle"))
    bus.subscribe(bus.key("motor/state"), "MotorState", svc.inbound("motor"))
    bus.subscribe(f"kinbot/site/{cfg.site}/map/version", "MapVersion", svc.inbound("map_version"))
    bus.queryable(bus.key("nav/state"), "NavState", svc.nav_state)
    ctx.extra_stats = svc.stats
    svc.resume()
    worker = threading.Thread(target=svc.loop, name="navigator", daemon=True)
    worker.start()
    ctx.log.info("navigator ready (site %s)", cfg.site)
    ctx.ready()  # subscribed, nav/state answered, worker running
    ctx.wait()
    worker.join(1.0)
    if not worker.is_alive():  # the executive is ours now
        svc.shutdown()


def main(argv: list[str] | None = None) -> int:
    return service.main("navigator", NavigatorConfig, run, argv)
