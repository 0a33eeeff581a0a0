"""`python -m services.explorer [bus flags]`: frontier exploration by goals to the navigator.

Inputs: the site's map (`kinbot/site/<site>/map`, followed through `map/version`), the
robot's pose (`kinbot/<robot>/pose`) and the navigator's state (`kinbot/<robot>/nav/state`).
Outputs: goals on `kinbot/<robot>/goal` (ids `explore-<n>`), `kinbot/<robot>/explore/state`
(ExploreState, on change and at `state_rate_hz`) and a queryable answering the latest.

The first goal is a look-around turn where the robot stands (the camera sees 57 degrees).
Then, each time the navigator ends a goal (arrived or failed), and whenever a new map shows
the current goal's frontier gone, the nearest reachable frontier becomes the goal, facing
the frontier, with `look_around_deg` on arrival (neither where unknown cells are within
turning reach: `Frontier.room`). A goal that ends is given up as a frontier
spot, so a frontier the camera cannot clear from there is not driven to again. With no
reachable frontier on `done_after_maps` maps in a row taken after the last goal ended, the
state is `done`; the obstacle watch's stops and the planner's re-plans are the navigator's.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from common import service
from common.bus import Publisher
from common.config import require_positive
from common.gridmap import GridMap
from common.mapclient import MapFollower
from common.messages import ExploreState, ExploreStateState, Goal, NavState, PoseEstimate
from common.service import Context
from common.waiting import Deadline

from .frontier import Frontier, FrontierParams, Point, find_frontiers


@dataclass(frozen=True)
class ExplorerConfig:
    """The `explorer:` block of deploy/params.yaml."""

    site: str = "lab"
    robot_radius_m: float = 0.30  # the planner's: a goal it would refuse is never sent
    min_frontier_cells: int = 6
    reach_m: float = 0.5
    room_reach_m: float = 1.0  # a frontier with no turning room this near it gets no goal
    turn_radius_m: float = 0.45  # goals only where the map is this clear: it turns in place
    goal_tolerance_m: float = 0.15  # it turns in place there: not much nearer a wall
    start_look_deg: int = 360  # the first goal: a turn where the robot stands
    # on arrival at a frontier: a full turn shows the 57 degree camera all round, so one stop
    # clears what a dozen stops facing one frontier each would (0: face the frontier only)
    look_around_deg: int = 360
    # a frontier whose goal is nearer than this is taken only when no other is left: one the
    # camera did not clear from here will not be cleared by creeping 20 cm towards it
    min_goal_m: float = 0.6
    done_after_maps: int = 2  # maps in a row without a reachable frontier: done
    # after a goal ends, a map this much later is taken as made after it even when its version
    # did not change (the mapper rebuilds only when keyframes were added or moved)
    settle_s: float = 2.0
    max_goals: int = 200  # then failed (a frontier that keeps coming back)
    max_off_map: int = 30  # maps in a row with the robot off the navigable part: failed
    state_rate_hz: float = 2.0
    map_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        require_positive(
            self, "state_rate_hz", "map_timeout_s", "done_after_maps", "max_goals", "max_off_map"
        )

    def params(self) -> FrontierParams:
        return FrontierParams(
            robot_radius_m=self.robot_radius_m,
            min_cells=self.min_frontier_cells,
            reach_m=self.reach_m,
            room_reach_m=self.room_reach_m,
            turn_radius_m=self.turn_radius_m,
        )


class Explorer:
    def __init__(self, cfg: ExplorerConfig, ctx: Context) -> None:
        self.cfg, self.ctx, self.bus = cfg, ctx, ctx.bus
        self.lock = threading.Lock()
        self.pose: PoseEstimate | None = None
        self.nav: NavState | None = None
        self.grid: GridMap | None = None
        self.state: ExploreStateState = "waiting"
        self.reason = "waiting for a map and a pose"
        self.goal: Goal | None = None
        self.target: Frontier | None = None
        self.goals = 0
        self.frontiers = 0
        self.given_up: list[Point] = []
        self.empty_maps = 0  # maps in a row without a reachable frontier
        self.off_map = 0  # maps in a row with the robot off the navigable part
        self.ended_version = -1  # map version when the last goal ended
        self.ended_s = 0.0  # and when (monotonic s)
        self.goal_pub: Publisher[Goal] = self.bus.publisher(self.bus.key("goal"), "Goal")
        self.state_pub: Publisher[ExploreState] = self.bus.publisher(
            self.bus.key("explore/state"), "ExploreState"
        )
        self.bus.subscribe(self.bus.key("pose"), "PoseEstimate", self._keep("pose"))
        self.bus.subscribe(self.bus.key("nav/state"), "NavState", self._keep("nav"))
        self.bus.queryable(self.bus.key("explore/state"), "ExploreState", self.on_query)

    def _keep(self, name: str) -> Any:
        def cb(msg: Any, _key: str) -> None:
            with self.lock:
                setattr(self, name, msg)

        return cb

    def on_query(self, _req: Any, _key: str, _params: dict[str, str]) -> ExploreState:
        return self.message()

    def message(self) -> ExploreState:
        with self.lock:
            goal = self.goal
            return {
                "stamp_ns": time.time_ns(),
                "state": self.state,
                "goal": None if goal is None else [goal["x"], goal["y"]],
                "goals": self.goals,
                "frontiers": self.frontiers,
                "map_version": self.grid.version if self.grid is not None else 0,
                "reason": self.reason[:2000],
            }

    # ---- the decision, on every new map and navigator state ---------------------------------
    def step(self, new_map: bool) -> None:
        with self.lock:
            grid, pose, nav, goal = self.grid, self.pose, self.nav, self.goal
        if self.state in ("done", "failed") or grid is None or pose is None:
            return
        if goal is None:
            self._send((pose["x"], pose["y"]), None, self.cfg.start_look_deg, "looking around")
            return
        ended = (
            nav is not None
            and nav.get("goal_id") == goal["id"]
            and nav["state"]
            in (
                "arrived",
                "failed",
            )
        )
        if ended:
            assert nav is not None
            if self.ended_version < 0:  # first sight of the end
                self.ended_version = grid.version
                self.ended_s = time.monotonic()
                # the spot, and the frontier it was for: a goal up to room_reach_m short of its
                # frontier that did not clear it would be sent again and again otherwise
                self.given_up.append((goal["x"], goal["y"]))
                if self.target is not None:
                    self.given_up.append(self.target.look)
                self.ctx.log.info("goal %s %s: %s", goal["id"], nav["state"], nav.get("reason", ""))
            settled = time.monotonic() - self.ended_s >= self.cfg.settle_s
            if grid.version <= self.ended_version and not settled:
                return  # decide on a map made after the end (none comes while nothing moves)
        elif not new_map:
            return
        found = find_frontiers(grid, (pose["x"], pose["y"]), self.cfg.params(), self.given_up)
        if found is None:  # off the navigable map: the next map (or a re-plan) may put it back
            self.off_map += 1
            if self.off_map >= self.cfg.max_off_map:
                self._set("failed", f"the robot is off the navigable map on {self.off_map} maps")
            return
        self.off_map = 0
        with self.lock:
            self.frontiers = len(found)
        if ended:
            self._after_goal(found, grid.version)
        elif self.target is not None and not _still_there(self.target, found):
            self._go(found, "the frontier was explored on the way")

    def _after_goal(self, found: list[Frontier], version: int) -> None:
        if found:
            self.empty_maps = 0
            self._go(found, "")
            return
        self.empty_maps += 1
        self.ended_version = version
        self.ended_s = time.monotonic()
        if self.empty_maps >= self.cfg.done_after_maps:
            self._set("done", f"no reachable frontier left after {self.goals} goals")

    def _go(self, found: list[Frontier], why: str) -> None:
        if not found:
            return  # the current goal runs to its end, then the map decides
        if self.goals >= self.cfg.max_goals:
            self._set("failed", f"{self.goals} goals and frontiers are still left")
            return
        f = next((f for f in found if f.path_m >= self.cfg.min_goal_m), found[0])
        note = f"frontier of {f.cells} cells {f.path_m:.1f} m away" + (f" ({why})" if why else "")
        if not f.room:  # unknown cells within turning reach: no turn there but the next path's
            self._send(f.goal, None, 0, note + " (no room to turn)", f)
            return
        theta = math.atan2(f.look[1] - f.goal[1], f.look[0] - f.goal[0])
        self._send(f.goal, theta, self.cfg.look_around_deg, note, f)

    def _send(
        self,
        xy: Point,
        theta: float | None,
        look_deg: int,
        note: str,
        target: Frontier | None = None,
    ) -> None:
        goal: Goal = {
            "stamp_ns": time.time_ns(),
            "x": float(xy[0]),
            "y": float(xy[1]),
            "tolerance_m": self.cfg.goal_tolerance_m,
            "id": f"explore-{self.goals}",
            "look_around_deg": int(look_deg),
        }
        if theta is not None:
            goal["theta"] = float(theta)
        with self.lock:
            self.goal, self.target = goal, target
            self.goals += 1
            self.ended_version = -1
        self.goal_pub.put(goal)
        self._set("exploring", note)
        self.ctx.log.info("goal %s at (%.2f, %.2f): %s", goal["id"], xy[0], xy[1], note)

    def _set(self, state: ExploreStateState, reason: str) -> None:
        with self.lock:
            changed = state != self.state
            self.state, self.reason = state, reason
        if changed and state in ("done", "failed"):
            self.ctx.log.info("exploring %s: %s", state, reason)
        self.state_pub.put(self.message())


def _still_there(target: Frontier, found: list[Frontier], near_m: float = 0.6) -> bool:
    """Whether a frontier of `found` still has its goal near the target's."""
    return any(math.dist(f.goal, target.goal) <= near_m for f in found)


def run(cfg: ExplorerConfig, ctx: Context) -> None:
    ex = Explorer(cfg, ctx)
    ctx.extra_stats = lambda: {"goals": ex.goals, "frontiers": ex.frontiers, "state": ex.state}
    maps = MapFollower(ctx.bus, cfg.site, ctx.stop, ctx.log, cfg.map_timeout_s)

    def follow() -> None:
        while (grid := maps.next_map()) is not None:
            with ex.lock:
                ex.grid = grid
            ctx.ready()

    loader = threading.Thread(target=follow, name="explorer-map", daemon=True)
    ctx.waiting_for(f"map from kinbot/site/{cfg.site}/map")
    loader.start()
    seen = -1
    period = 1.0 / cfg.state_rate_hz
    last_state = 0.0
    while not ctx.wait(0.1):
        version = ex.grid.version if ex.grid is not None else -1
        try:
            ex.step(version != seen)
        except Exception as e:  # noqa: BLE001 - one bad map must not end the explorer
            ctx.bus.counters.error("explorer step", e)
        seen = version
        if time.monotonic() - last_state >= period:
            last_state = time.monotonic()
            ex.state_pub.put(ex.message())
    loader.join(Deadline(1.2).remaining())


def main(argv: list[str] | None = None) -> int:
    return service.main("explorer", ExplorerConfig, run, argv)
