"""The planner service: `plan()` on the bus.

Inputs, for each robot it serves (`robots`, default: its own `--robot`): `kinbot/<robot>/goal`
(Goal), `kinbot/<robot>/pose` (PoseEstimate, the latest is kept; with none yet, a goal asks the
localiser's `kinbot/<robot>/pose` queryable),
`kinbot/site/<site>/map/version` (MapVersion). Output: `kinbot/<robot>/path` (Path). Queryable:
`kinbot/site/<site>/plan` answers a PlanRequest with a Path (site-scoped: any robot or tool).

Threads (zenoh callbacks only store the message and wake a thread):
- the map loader asks `kinbot/site/<site>/map` until the map store answers, and again whenever
  a newer version is announced; it computes the navigable layer and clearance cost of the new
  map before handing it over, so planning never waits for them;
- the worker plans: ad-hoc queries first (each one answered), then the *latest* goal of each
  robot in turn (a goal replaced before the worker got to it is dropped and counted), then the
  check of every robot's current path against a new map version.

Each robot has its own active goal, path and pose (a `Track`). The active goal is the last goal
received. It is planned again, from the current pose, when a
new map version blocks the part of its path still ahead of the robot, when a new map arrives
after a failed plan (NO_MAP, NO_PATH, ...), and when the first pose arrives after NO_POSE. It is
dropped once the robot is within the goal's tolerance of it.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, InvalidStateError
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from typing import Any

import numpy as np

from common import service
from common.bus import Bus, Publisher, Reply
from common.errors import BusError, MessageError
from common.gridmap import GridMap
from common.mapclient import MapFollower
from common.messages import Goal, NavState, Path, PathStatus, PlanRequest, PoseEstimate
from common.service import Context
from common.waiting import Deadline

from .errors import PlanError
from .giveway import GiveWay
from .pathcheck import first_blocked
from .planner import PlanOptions, error_dict, plan, prepare, warm_up
from .yielding import Other, YieldOptions, ahead_of, off_way, yield_spot


@dataclass(frozen=True)
class PlannerConfig:
    """The `planner:` block of deploy/params.yaml."""

    site: str = "lab"
    robot_radius_m: float = 0.27  # the map store's default navigable layer
    # farthest footprint corner from the rotation centre (0.30 m ahead, 0.20 m aside): where
    # the path turns in place there must be this much room
    turn_radius_m: float = 0.361
    clearance_weight: float = 1.0
    clearance_range_m: float = 0.5
    heuristic: str = "octile"
    smoother: str = "los"
    # a pose estimate a little inside the inflated border (noise, a patch near the robot)
    # still plans: the path starts at the nearest navigable cell this close
    start_snap_tolerance_m: float = 0.25
    goal_snap_from_tolerance: bool = True  # a blocked goal may move by up to Goal.tolerance_m
    map_timeout_s: float = 1.0  # one map query
    map_retry_s: float = 1.0  # pause between map queries while the map store does not answer
    query_timeout_s: float = 5.0  # an ad-hoc plan waiting for the worker
    # a query asking for a newer map version than the loaded one waits this long for the loader
    map_wait_s: float = 2.0
    pose_query_timeout_s: float = 0.3  # asking the localiser for its pose when none came yet
    # the robots whose goals it plans (a fleet's site planner); () = its own --robot
    robots: tuple[str, ...] = ()
    # a fleet's give-way rule (yielding.py): paths closer than give_way_pass_m in opposite
    # directions meet head-on; the yield spot is give_way_clear_m off the other's path and
    # give_way_margin_m nearer to the robot giving way than to the other; checked this often
    give_way_pass_m: float = 0.5
    give_way_clear_m: float = 0.7
    give_way_margin_m: float = 1.0
    give_way_check_s: float = 0.5

    def __post_init__(self) -> None:
        self.options()  # PlanOptions names the bad field
        for name in (
            "map_timeout_s",
            "query_timeout_s",
            "pose_query_timeout_s",
            "map_wait_s",
            "give_way_pass_m",
            "give_way_clear_m",
            "give_way_check_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("map_retry_s", "give_way_margin_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def yield_options(self) -> YieldOptions:
        return YieldOptions(
            pass_m=self.give_way_pass_m,
            clear_m=self.give_way_clear_m,
            margin_m=self.give_way_margin_m,
        )

    def options(self, goal_tolerance_m: float | None = None) -> PlanOptions:
        return PlanOptions(
            robot_radius_m=self.robot_radius_m,
            turn_radius_m=self.turn_radius_m,
            clearance_weight=self.clearance_weight,
            clearance_range_m=self.clearance_range_m,
            heuristic=self.heuristic,
            smoother=self.smoother,
            snap_tolerance_m=self.start_snap_tolerance_m,
            goal_snap_tolerance_m=goal_tolerance_m if self.goal_snap_from_tolerance else 0.0,
        )


class Track:
    """One robot's planning state (guarded by the node's lock)."""

    def __init__(self, bus: Bus, robot: str) -> None:
        self.robot = robot
        self.pose: PoseEstimate | None = None
        self.goal: Goal | None = None  # the active goal
        self.path: Path | None = None  # the last Path published for it
        self.pending_goal: Goal | None = None  # to plan next (latest wins)
        self.wait_pose = False  # the active goal got NO_POSE: plan on the first pose
        self.pub: Publisher[Path] = bus.publisher(f"kinbot/{robot}/path", "Path")

    def key(self, suffix: str) -> str:
        return f"kinbot/{self.robot}/{suffix}"


class PlannerNode:
    """State shared by the callbacks, the map loader and the worker."""

    def __init__(self, cfg: PlannerConfig, ctx: Context) -> None:
        self.cfg = cfg
        self.ctx = ctx
        self.bus = ctx.bus
        self.log = ctx.log
        self.lock = threading.Lock()  # guards everything below
        self.wake = threading.Condition(self.lock)
        self.grid: GridMap | None = None
        self.maps = MapFollower(
            self.bus,
            cfg.site,
            ctx.stop,
            ctx.log,
            cfg.map_timeout_s,
            cfg.map_retry_s,
            cfg.map_retry_s,
            cfg.map_wait_s,
        )
        robots = cfg.robots or (self.bus.robot,)
        self.tracks = {r: Track(self.bus, r) for r in robots}
        # a fleet's robots give way to each other; one robot plans as it always did
        self.give = GiveWay(list(robots), cfg.yield_options()) if len(robots) > 1 else None
        self.next_check_s = 0.0  # monotonic s of the next give-way check
        self.turn = 0  # the robot whose pending goal the worker looks at first
        self.map_changed = False  # a new grid to check the active path against
        self.queries: deque[tuple[PlanRequest, Future[Path]]] = deque()
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "goals",
                "goals_superseded",
                "poses",
                "goals_reached",
                "plans",
                "plans_ok",
                "plans_failed",
                "replans",
                "paths_still_clear",
                "queries",
                "map_loads",
                "give_way",
                "gone_by",
            ),
            0,
        )
        self.by_status: dict[str, int] = {}
        self.plan_ms_last = 0.0

    # ---- callbacks (zenoh threads: store and wake) -----------------------------------------
    def on_goal(self, tr: Track, msg: Goal) -> None:
        with self.wake:
            self.counts["goals"] += 1
            if tr.pending_goal is not None:
                self.counts["goals_superseded"] += 1
            tr.pending_goal = msg
            self.wake.notify_all()

    def on_pose(self, tr: Track, msg: PoseEstimate) -> None:
        if self.give is not None:
            self.give.on_pose(tr.robot, float(msg["x"]), float(msg["y"]))
        with self.wake:
            tr.pose = msg
            self.counts["poses"] += 1
            if tr.wait_pose and tr.goal is not None and tr.pending_goal is None:
                tr.wait_pose = False
                tr.pending_goal = tr.goal
                self.wake.notify_all()

    def on_nav(self, tr: Track, msg: NavState) -> None:
        if self.give is not None:
            self.give.on_nav(tr.robot, msg)

    def on_path(self, tr: Track, msg: Path) -> None:
        if self.give is not None:
            self.give.on_path(tr.robot, msg)

    def subscribe(self) -> None:
        for tr in self.tracks.values():
            self.bus.subscribe(tr.key("goal"), "Goal", self._for(tr, self.on_goal))
            self.bus.subscribe(tr.key("pose"), "PoseEstimate", self._for(tr, self.on_pose))
            # what the give-way rule knows of each robot; one robot's are taken too (a few a
            # second), as the process graph declares, and left unused
            self.bus.subscribe(tr.key("nav/state"), "NavState", self._for(tr, self.on_nav))
            self.bus.subscribe(tr.key("path"), "Path", self._for(tr, self.on_path))

    @staticmethod
    def _for(tr: Track, handler: Callable[[Track, Any], None]) -> Callable[[Any, str], None]:
        """A bus callback of one robot's key."""
        return lambda msg, _key: handler(tr, msg)

    def _next_goal(self) -> tuple[Track, Goal] | None:
        """The next robot's pending goal (taken), each robot in turn (under the lock)."""
        tracks = list(self.tracks.values())
        for i in range(len(tracks)):
            tr = tracks[(self.turn + i) % len(tracks)]
            if tr.pending_goal is not None:
                goal, tr.pending_goal = tr.pending_goal, None
                self.turn = (self.turn + i + 1) % len(tracks)
                return tr, goal
        return None

    def on_query(self, req: PlanRequest | None, _key: str, _params: dict[str, str]) -> Path:
        """Hand the request to the worker and wait for its Path."""
        if req is None:  # the bus validates a payload; an empty one has no start and goal
            raise MessageError("a plan query needs a PlanRequest payload (start, goal)")
        fut: Future[Path] = Future()
        with self.wake:
            self.counts["queries"] += 1
            self.queries.append((req, fut))
            queued = len(self.queries)
            self.wake.notify_all()
        try:
            return fut.result(timeout=self.cfg.query_timeout_s)
        except FutureTimeout:
            fut.cancel()  # the worker skips it
            raise BusError(
                f"no plan within {self.cfg.query_timeout_s:g} s: the planner's worker "
                f"is busy ({queued} queries were queued)"
            ) from None

    def stats(self) -> dict[str, Any]:
        with self.lock:
            out: dict[str, Any] = dict(self.counts)
            out["by_status"] = dict(self.by_status)
            out["map_version"] = self.grid.version if self.grid is not None else -1
            out["plan_ms_last"] = self.plan_ms_last
            per = {
                r: {
                    "goal_id": tr.goal["id"] if tr.goal is not None else None,
                    "path_status": tr.path["status"] if tr.path is not None else None,
                }
                for r, tr in self.tracks.items()
            }
        out.update(next(iter(per.values())))  # the first robot's, as a one-robot planner's
        if len(per) > 1:
            out["robots"] = per
        return out

    # ---- map loader ------------------------------------------------------------------------
    def loader(self) -> None:
        while (grid := self.maps.next_map()) is not None:
            try:
                prepare(grid, self.cfg.options())
            except Exception as e:  # noqa: BLE001 - a bad map is refused, the loader goes on
                self.bus.counters.error("planner map loader", e)
                continue
            with self.wake:
                self.grid = grid
                self.map_changed = True
                self.counts["map_loads"] += 1
                self.wake.notify_all()
            self.ctx.ready()  # compiled, plan queryable declared, map loaded
            h, w = grid.shape
            self.log.info(
                "map version %d loaded (%d x %d cells of %.3f m)",
                grid.version,
                w,
                h,
                grid.resolution_m,
            )

    # ---- worker ----------------------------------------------------------------------------
    def worker(self) -> None:
        try:
            while self.ctx.running():
                with self.wake:
                    self.wake.wait_for(
                        lambda: (
                            bool(self.queries)
                            or any(t.pending_goal is not None for t in self.tracks.values())
                            or self.map_changed
                            or self.ctx.stop.is_set()
                        ),
                        timeout=0.2,
                    )
                    query = self.queries.popleft() if self.queries else None
                    goal = self._next_goal() if query is None else None
                    changed = self.map_changed and query is None and goal is None
                    if changed:
                        self.map_changed = False
                    check = (
                        self.give is not None
                        and query is None
                        and goal is None
                        and not changed
                        and time.monotonic() >= self.next_check_s
                    )
                try:
                    if query is not None:
                        if not query[1].cancelled():  # its caller gave up waiting
                            self._answer(*query)
                    elif goal is not None:
                        self._on_goal(*goal)
                    elif changed:
                        for tr in self.tracks.values():
                            self._on_new_map(tr)
                    elif check:
                        self._give_way_check()
                except Exception as e:  # noqa: BLE001 - one bad plan must not end the worker
                    self._plan_error(e, query, goal)
        finally:
            with self.lock:
                left = list(self.queries)
                self.queries.clear()
            for _, fut in left:
                _settle(fut, error=BusError("planner stopping"))

    def _plan_error(
        self,
        e: Exception,
        query: tuple[PlanRequest, Future[Path]] | None,
        goal: tuple[Track, Goal] | None,
    ) -> None:
        """Count the exception and answer what raised it with a PLAN_ERROR Path at once."""
        what = "plan query" if query is not None else "goal" if goal is not None else "map check"
        self.bus.counters.error(f"planner {what}", e)
        with self.lock:
            self.counts["plans_failed"] += 1
            self.by_status["PLAN_ERROR"] = self.by_status.get("PLAN_ERROR", 0) + 1
            grid = self.grid
        version = grid.version if grid is not None else 0
        msg = f"internal error while planning: {type(e).__name__}: {e}"
        if query is not None:
            req, fut = query
            _settle(fut, _failed(str(req.get("goal_id", "")), "PLAN_ERROR", msg, version))
        elif goal is not None:
            tr, g = goal
            try:
                self._publish(tr, g, _failed(str(g.get("id", "")), "PLAN_ERROR", msg, version))
            except Exception as e2:  # noqa: BLE001 - nothing more to tell anyone
                self.bus.counters.error("planner error reply", e2)

    def _plan(
        self,
        grid: GridMap,
        start: tuple[float, float],
        goal: tuple[float, float],
        opts: PlanOptions,
        goal_id: str,
    ) -> Path:
        t0 = time.perf_counter_ns()
        try:
            fields = plan(grid, start, goal, opts).to_dict()
        except PlanError as e:
            fields = error_dict(e, grid.version, (time.perf_counter_ns() - t0) / 1e6)
        with self.lock:
            self.counts["plans"] += 1
            self.counts["plans_ok" if fields["status"] == "OK" else "plans_failed"] += 1
            self.by_status[fields["status"]] = self.by_status.get(fields["status"], 0) + 1
            self.plan_ms_last = float(fields["time_ms"])
        fields["message"] = _clip(fields["message"])
        return {"stamp_ns": time.time_ns(), "goal_id": goal_id[:MAX_ID], **fields}

    def _grid_at_least(self, version: int) -> GridMap | None:
        """The loaded grid, after waiting up to `map_wait_s` for the loader while it is older
        than `version`: a client that has seen a new version announced must not get a path
        planned on the map before it (the loader fetches the map when it sees the same
        announcement)."""
        deadline = Deadline(self.cfg.map_wait_s)
        # a version nobody announced (a client's bad number) gets only a moment for the
        # announcement to arrive, so it cannot hold the worker for map_wait_s
        unannounced = Deadline(min(self.cfg.map_wait_s, ANNOUNCE_WAIT_S))
        with self.wake:
            while (self.grid.version if self.grid is not None else -1) < version:
                if self.maps.announced < version and unannounced.expired():
                    break
                if deadline.expired() or self.ctx.stop.is_set():
                    break
                self.wake.wait(min(deadline.remaining(), 0.05))
            return self.grid

    def _answer(self, req: PlanRequest, fut: Future[Path]) -> None:
        want = int(req.get("min_map_version", -1))
        grid = self._grid_at_least(want)
        goal_id = str(req.get("goal_id", ""))
        if grid is None:
            _settle(fut, _failed(goal_id, "NO_MAP", self._no_map_message()))
            return
        if grid.version < want:
            seen = self.maps.announced
            msg = (
                f"map version {want} is not loaded after {self.cfg.map_wait_s:g} s (have {grid.version})"
                if want <= seen
                else f"map version {want} was never announced (newest {seen}, have {grid.version})"
            )
            _settle(fut, _failed(goal_id, "NO_MAP", msg, grid.version))
            return
        try:
            opts = PlanOptions(
                robot_radius_m=req["robot_radius_m"],
                turn_radius_m=self.cfg.turn_radius_m,
                clearance_weight=req["clearance_weight"],
                clearance_range_m=self.cfg.clearance_range_m,
                heuristic=req["heuristic"],
                smoother=req["smoother"],
                snap_tolerance_m=req["snap_tolerance_m"],
            )
        except ValueError as e:
            _settle(fut, error=MessageError(f"PlanRequest: {e}"))
            return
        start = (float(req["start"][0]), float(req["start"][1]))
        goal = (float(req["goal"][0]), float(req["goal"][1]))
        tr = self.tracks.get(str(req.get("robot", "")))
        if tr is None:  # a tool's plan, or one robot's planner: no give-way rule
            _settle(fut, self._plan(grid, start, goal, opts, goal_id))
        else:
            out = self._plan(grid, start, goal, opts, goal_id)
            _settle(fut, self._route(tr, out, grid, start, opts))

    def _on_goal(self, tr: Track, goal: Goal) -> None:
        with self.lock:
            grid, pose = self.grid, tr.pose
            tr.goal, tr.path, tr.wait_pose = goal, None, False
        if grid is None:
            self._publish(tr, goal, _failed(goal["id"], "NO_MAP", self._no_map_message()))
            return
        if pose is None:
            pose = self._ask_pose(tr)
        if pose is None:
            with self.lock:
                tr.wait_pose = True
            msg = f"no pose estimate on {tr.key('pose')} yet; planning once one arrives"
            self._publish(tr, goal, _failed(goal["id"], "NO_POSE", msg, grid.version))
            return
        opts = self.cfg.options(float(goal["tolerance_m"]))
        start = (float(pose["x"]), float(pose["y"]))
        out = self._plan(grid, start, (goal["x"], goal["y"]), opts, goal["id"])
        self._publish(tr, goal, self._route(tr, out, grid, start, opts))

    def _on_new_map(self, tr: Track) -> None:
        with self.lock:
            grid, pose, goal, path = self.grid, tr.pose, tr.goal, tr.path
        if grid is None or goal is None or path is None:
            return
        if path["status"] != "OK":
            if path["status"] != "NO_POSE":  # a map change may make a failed goal plannable
                self._on_goal(tr, goal)
            return
        if pose is None:
            return
        if math.hypot(pose["x"] - goal["x"], pose["y"] - goal["y"]) <= goal["tolerance_m"]:
            with self.lock:
                self.counts["goals_reached"] += 1
                if tr.goal is goal:
                    tr.goal = tr.path = None
            return
        nav = grid.navigable(self.cfg.robot_radius_m)
        where = first_blocked(grid, nav, np.asarray(path["waypoints"]), (pose["x"], pose["y"]))
        if where is None:
            with self.lock:
                self.counts["paths_still_clear"] += 1
            return
        self.log.info(
            "map version %d blocks the path to goal %r%s near (%.2f, %.2f): re-planning",
            grid.version,
            goal["id"],
            self._of(tr),
            *where,
        )
        with self.lock:
            self.counts["replans"] += 1
        self._on_goal(tr, goal)

    # ---- a fleet's give-way rule (yielding.py) ----------------------------------------------
    def _route(
        self, tr: Track, out: Path, grid: GridMap, start: tuple[float, float], opts: PlanOptions
    ) -> Path:
        """What robot `tr` at `start` drives: `out`, its path to the goal, or, while that meets
        a higher-ranked robot's path head-on, its path to a yield spot (`yield_to` set)."""
        goal_id = out["goal_id"]
        give = self.give
        if give is None or out["status"] != "OK":
            return out
        ahead = ahead_of(out["waypoints"], start)
        held = give.spot(tr.robot)
        if held is not None:
            other = give.still_blocked(tr.robot, ahead)
            if other is not None:
                # the other's way changed (a re-plan, a path from its first converged pose):
                # a spot on it is no place to wait
                if off_way(held[1], other) < give.opts.clear_m - SPOT_SLACK_M:
                    spot = self._spot(grid, opts, start, other)
                    if spot is not None:
                        give.wait(tr.robot, other.name, spot)
                return self._to_spot(tr, grid, start, opts, goal_id, out)
            give.release(tr.robot)
            with self.lock:
                self.counts["gone_by"] += 1
            self.log.info("%s has gone by: %s drives on to goal %r", held[0], tr.robot, goal_id)
            return out
        other = give.blocker(tr.robot, ahead)
        if other is None:
            return out
        spot = self._spot(grid, opts, start, other)
        if spot is None:  # nowhere to wait: the other one gives way, if it can
            self._gives_way(self.tracks[other.name], grid, Other(tr.robot, start, ahead))
            return out
        give.wait(tr.robot, other.name, spot)
        return self._to_spot(tr, grid, start, opts, goal_id, out)

    def _spot(
        self, grid: GridMap, opts: PlanOptions, start: tuple[float, float], other: Other
    ) -> tuple[float, float] | None:
        """A yield spot off `other`'s way, with room to turn in place there."""
        assert self.give is not None
        turn = grid.navigable(max(opts.robot_radius_m, self.cfg.turn_radius_m))
        nav = grid.navigable(opts.robot_radius_m)
        return yield_spot(grid, nav, start, [other], self.give.opts, turn)

    def _to_spot(
        self,
        tr: Track,
        grid: GridMap,
        start: tuple[float, float],
        opts: PlanOptions,
        goal_id: str,
        fallback: Path,
    ) -> Path:
        """The path from `start` to the yield spot of `tr` (`fallback` if there is none)."""
        assert self.give is not None
        held = self.give.spot(tr.robot)
        out = None if held is None else self._plan(grid, start, held[1], opts, goal_id)
        if held is None or out is None or out["status"] != "OK":
            self.give.release(tr.robot)
            return fallback
        other, (x, y) = held
        out["yield_to"] = other
        out["message"] = f"giving way to {other}: waiting at ({x:.2f}, {y:.2f})"
        with self.lock:
            self.counts["give_way"] += 1
        return out

    def _gives_way(self, tr: Track, grid: GridMap, to: Other) -> None:
        """Send `tr` to a yield spot off the path of `to` (a lower-ranked robot with none)."""
        assert self.give is not None
        with self.lock:
            goal, pose = tr.goal, tr.pose
        if goal is None or pose is None or self.give.spot(tr.robot) is not None:
            return
        opts = self.cfg.options(float(goal["tolerance_m"]))
        start = (float(pose["x"]), float(pose["y"]))
        spot = self._spot(grid, opts, start, to)
        if spot is None:
            return
        self.give.wait(tr.robot, to.name, spot)
        out = self._to_spot(tr, grid, start, opts, goal["id"], _failed(goal["id"], "NO_PATH", ""))
        if out["status"] == "OK":
            self._publish(tr, goal, out)

    def _give_way_check(self) -> None:
        """Every `give_way_check_s`: a driving robot whose path now meets a higher-ranked one's
        head-on is sent to a yield spot, and a waiting robot whose way is clear to its goal."""
        assert self.give is not None
        self.next_check_s = time.monotonic() + self.cfg.give_way_check_s
        with self.lock:
            grid = self.grid
            todo = [(tr, tr.goal, tr.pose) for tr in self.tracks.values()]
        if grid is None:
            return
        for tr, goal, pose in todo:
            ahead = self.give.ahead(tr.robot)
            if goal is None or pose is None or ahead is None:
                continue
            held = self.give.spot(tr.robot)
            if held is None and self.give.blocker(tr.robot, ahead) is None:
                continue
            opts = self.cfg.options(float(goal["tolerance_m"]))
            start = (float(pose["x"]), float(pose["y"]))
            out = self._plan(grid, start, (goal["x"], goal["y"]), opts, goal["id"])
            out = self._route(tr, out, grid, start, opts)
            if self.give.spot(tr.robot) != held:  # told to wait, to wait elsewhere, or sent on
                self._publish(tr, goal, out)

    def _of(self, tr: Track) -> str:
        """` of <robot>` in a fleet's log lines; nothing for a one-robot planner."""
        return f" of {tr.robot}" if len(self.tracks) > 1 else ""

    def _ask_pose(self, tr: Track) -> PoseEstimate | None:
        """The localiser's latest pose from its queryable (it may predate our subscription)."""
        try:
            replies: list[Reply[PoseEstimate]] = self.bus.get(
                tr.key("pose"), "PoseEstimate", timeout_s=self.cfg.pose_query_timeout_s
            )
        except BusError:
            return None
        poses = [r.msg for r in replies if r.msg is not None]
        if not poses:
            return None
        best = max(poses, key=lambda m: int(m["stamp_ns"]))
        with self.lock:
            if tr.pose is None or tr.pose["stamp_ns"] < best["stamp_ns"]:
                tr.pose = best
            return tr.pose

    def _publish(self, tr: Track, goal: Goal, path: Path) -> None:
        with self.lock:
            if tr.goal is not goal:  # a newer goal took over while this one was planned
                return
            tr.path = path
        if self.give is not None:
            self.give.on_path(tr.robot, path)
        tr.pub.put(path)
        self.log.info(
            "path for goal %r%s: %s, %.2f m, %d waypoints, %.1f ms (map version %d)%s",
            path["goal_id"],
            self._of(tr),
            path["status"],
            path["length_m"],
            len(path["waypoints"]),
            path["time_ms"],
            path["map_version"],
            f": {path['message']}" if path["message"] else "",
        )

    def _no_map_message(self) -> str:
        return f"no map of site {self.cfg.site!r} yet (kinbot/site/{self.cfg.site}/map does not answer)"


def _failed(goal_id: str, status: PathStatus, message: str, map_version: int = 0) -> Path:
    return {
        "stamp_ns": time.time_ns(),
        "goal_id": goal_id[:MAX_ID],
        "status": status,
        "message": _clip(message),
        "waypoints": [],
        "raw_length_m": 0.0,
        "length_m": 0.0,
        "map_version": int(map_version),
        "time_ms": 0.0,
    }


SPOT_SLACK_M = 0.1  # a yield spot this much nearer the other's way than clear_m is still kept
ANNOUNCE_WAIT_S = 0.3  # a query for a version not announced yet waits this long for it
MAX_ID = 128  # Path.goal_id
MAX_MESSAGE = 2000  # Path.message


def _clip(text: str, limit: int = MAX_MESSAGE) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _settle(
    fut: Future[Path],
    result: Path | None = None,
    error: BaseException | None = None,
) -> None:
    """Answer a waiting query unless its caller gave up (a cancelled future takes nothing)."""
    if fut.done():
        return
    try:
        if error is not None:
            fut.set_exception(error)
        else:
            fut.set_result(result)  # type: ignore[arg-type]
    except InvalidStateError:  # cancelled between the check and the set
        pass


def run(cfg: PlannerConfig, ctx: Context) -> None:
    # compiled code loaded before the plan queryable exists, so no query waits on numba
    ctx.waiting_for("the planner's compiled code (numba cache)")
    warm_up()
    node = PlannerNode(cfg, ctx)
    bus = ctx.bus
    node.subscribe()
    bus.queryable(
        f"kinbot/site/{cfg.site}/plan", "Path", node.on_query, request_schema="PlanRequest"
    )
    ctx.extra_stats = node.stats
    threads = [
        threading.Thread(target=node.worker, name="planner-worker", daemon=True),
        threading.Thread(target=node.loader, name="planner-map", daemon=True),
    ]
    ctx.waiting_for(f"map from kinbot/site/{cfg.site}/map")  # the loader says ready()
    for t in threads:
        t.start()
    ctx.log.info(
        "planning for site %s (robot radius %.2f m)%s",
        cfg.site,
        cfg.robot_radius_m,
        f" for robots {', '.join(node.tracks)}" if len(node.tracks) > 1 else "",
    )
    ctx.wait()
    with node.wake:
        node.wake.notify_all()
    deadline = Deadline(1.2)  # the runner closes the bus after us: a map query in
    for t in threads:  # flight then fails and the loader ends on its own
        t.join(deadline.remaining())


def main(argv: list[str] | None = None) -> int:
    return service.main("planner", PlannerConfig, run, argv, preload=warm_up)
