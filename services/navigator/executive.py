"""The navigator's executive: the thesis' flow chart (fig. 4-34) as a state machine.

    idle ─goal─▶ localising ─converged─▶ planning ─Path OK─▶ turning ⇄ driving ─last─▶ arrived
                     │ turn 360°, drive,        │ status != OK          │ ▲
                     │ ... up to a limit        ▼                       ▼ │ dynamic / clear
                     └──────────────────────▶ failed ◀── motor fault  paused
                                                                        │ static (+ map version)
                                              replanning ◀──────────────┘ or off the path

It is a plain object driven by messages and a clock (`now`, seconds of any monotonic clock)
and knows nothing of the bus: inputs are `on_goal`, `on_pose`, `on_path`, `on_plan_failed`,
`on_obstacle`, `on_motor`, `on_map_version` and `tick`; outputs are collected and drained with
`take()`: MotionCommands, plan requests (the service asks the planner's queryable and feeds
the reply back through `on_path(..., token=)`), and paths to republish so that the obstacle
watch watches the path being driven. `nav_state()` is the NavState message.

A path is executed segment by segment as turn-in-place + straight drive, like the thesis. Before
each motion the heading and distance are recomputed from the localiser's latest pose (waiting
up to `pose_wait_s` after a motion for a pose that saw its end), so errors do not accumulate
along the path. Who stops and who resumes: the obstacle watch pauses the motor itself; the
navigator follows the motor into `paused` and decides: "dynamic"/"clear" → resume; "static" →
stop the paused motion, wait for the patched map's new version, re-plan. A person's stop
(OperatorStop; the gateway reports it in MotorState.held_by) outranks both: the navigator stays
paused, sends no resume and does not time out, until the gateway resumes on the release.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, get_args

from common.geometry import wrap_angle
from common.messages import (
    Goal,
    MapVersion,
    MotionCommand,
    MotionCommandKind,
    MotorState,
    NavState,
    NavStateState,
    ObstacleEvent,
    Path,
    PlanRequest,
    PoseEstimate,
)

STATES: tuple[NavStateState, ...] = get_args(NavStateState)
MOVING = ("turning", "driving")
ACTIVE = ("localising", "planning", "turning", "driving", "paused", "replanning")
# planner answers that say a peer of the planner is late (map store, localiser): ask again
WAIT_STATUS = ("NO_MAP", "NO_POSE")
MAX_ID = 128  # NavState.goal_id, PlanRequest.goal_id
MAX_REASON = 2000  # NavState.reason


def clip(text: str, limit: int = MAX_REASON) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass(frozen=True)
class NavParams:
    heading_tolerance_deg: float = 2.0  # no turn for a smaller heading error
    max_turns_per_segment: int = 2  # then drive anyway (turns are not exact)
    min_forward_cm: int = 2  # a shorter drive is skipped
    # a longer straight is driven in parts, re-aimed from the pose after each: a 1 deg heading
    # error over a 9 m corridor would put the robot 16 cm off the plan, into a wall
    max_drive_m: float = 2.0
    max_offpath_m: float = 0.30  # pose farther than this from the segment: re-plan
    pose_settle_s: float = 0.3  # after a motion, use a pose received at least this much later
    pose_wait_s: float = 2.0  # ... or the latest one after this long
    localise_wait_s: float = 3.0  # wait this long for a converged pose before (each) motion
    localise_turn_deg: int = 360  # the localiser wants a full turn of scans
    localise_drive_cm: int = 30  # then a short drive (thesis: 30 cm) and try again
    localise_attempts: int = 3  # turns before giving up
    plan_timeout_s: float = 10.0  # no answer to a plan request this long: ask again
    # a plan query with no answer (planner absent, restarting) or NO_MAP / NO_POSE is asked
    # again after this pause, doubled each time up to plan_retry_max_s, until the goal's deadline
    plan_retry_s: float = 0.5
    plan_retry_max_s: float = 4.0
    goal_timeout_s: float = 600.0  # a goal not reached this long after it came fails
    # no pose this long while the robot moves: pause the motion until a pose comes again
    pose_timeout_s: float = 1.5
    # no ObstacleEvent this long while the robot moves (the obstacle watch is gone): pause the
    # motion until the watch reports a clear corridor again
    watch_timeout_s: float = 1.0
    robot_radius_m: float = 0.27  # sent with plan requests
    # a robot stopped a little inside the inflated border (drift, a patch just ahead) still
    # gets a plan: it starts from the nearest navigable cell this close
    start_snap_tolerance_m: float = 0.25
    map_wait_s: float = 5.0  # after a static obstacle, wait this long for the new map version
    pause_timeout_s: float = 30.0  # paused this long: re-plan
    # the motor gateway's link to the firmware down (no reply) this long during a motion: fail;
    # a shorter gap (a stalled simulator, a slow serial line) pauses, and the goal is re-planned
    # from where the robot stands once the link is back
    link_wait_s: float = 5.0
    ack_timeout_s: float = 3.0  # the motor gateway must report on a command this soon
    goal_corrections: int = 2  # extra turn+drive moves when the end pose misses the goal
    # an end pose farther than this share of the goal's tolerance gets a correction move while
    # corrections remain: the pose is an estimate a few cm off, so arriving at the tolerance's
    # edge by the estimate may be outside it in truth
    goal_correct_share: float = 0.5
    max_replans: int = 5
    # at the end of a path that gives way to another robot (Path.yield_to), ask the planner
    # again this often while it has not sent the path on (it sends it once the other is by)
    yield_poll_s: float = 2.0
    # a give-way path ending this close to the robot (the planner's answer to a poll, from
    # where it waits) is not driven: the robot stays where it waits
    yield_near_m: float = 0.15


@dataclass
class Motion:
    id: int
    kind: str
    magnitude: int
    purpose: (
        str  # turn | drive | drive_part | final_turn | look_turn | localise_turn | localise_drive
    )
    sent_s: float
    acked: bool = False
    done_s: float | None = None


@dataclass
class Outputs:
    commands: list[MotionCommand] = field(default_factory=list)
    plan_requests: list[tuple[int, PlanRequest]] = field(default_factory=list)
    paths: list[Path] = field(default_factory=list)  # adopted from a query: republish


class Executive:
    def __init__(self, params: NavParams | None = None, first_id: int = 1, robot: str = "") -> None:
        self.p = params or NavParams()
        self.robot = robot  # named in plan requests: a fleet's planner makes robots give way
        self.state: NavStateState = "idle"
        self.reason = ""
        self.goal: Goal | None = None
        self.waypoints: list[tuple[float, float]] = []
        self.segment = 0
        self.pose: PoseEstimate | None = None
        self.pose_s = -1e18
        self.obstacle_s = -1e18  # when the latest ObstacleEvent came
        self.motion: Motion | None = None
        self.obstacle: ObstacleEvent | None = None
        self.map_version = -1
        self._next_id = first_id
        self._out = Outputs()
        self._since = 0.0  # entered the current state
        self._resume_to: NavStateState = "driving"
        self.held_by = ""  # a person's stop holds the wheels (MotorState.held_by)
        self._loc_steps = 0
        self._plan_token = 0
        self._plan_next_s: float | None = None  # when to ask the planner again
        self._plan_backoff_s = self.p.plan_retry_s
        self._deadline_s = math.inf  # of the current goal
        self._pose_hold: str | None = None  # paused for want of a pose: "resume" | "next"
        self._link_hold = False  # paused while the motor link is down (no reply from firmware)
        self._plan_on_stop = False  # re-planning: ask once the stop sent is reported
        self._accept_pushed = False
        self._waiting_map_above: int | None = None
        self._turns = 0
        self._corrections = 0
        self._replans = 0
        self._looked = False  # the goal's look-around turn is done
        self._stopping = False
        self._path_version = -1  # map version of the path being driven
        self._yield_to = ""  # the path being driven gives way to this robot (ends short)
        self._holding = False  # at the end of such a path, waiting for the planner's next
        self._asked_version = -1  # min_map_version of the latest plan request
        self._len_key: tuple[Any, ...] = ()
        self._len_val: tuple[list[float], float] = ([], 0.0)
        self.transitions: list[str] = []

    # ================================================================ outputs
    def take(self) -> Outputs:
        out, self._out = self._out, Outputs()
        return out

    def nav_state(self, stamp_ns: int = 0) -> NavState:
        g = self.goal
        reason = self.reason or self._what_now()
        return {
            "stamp_ns": int(stamp_ns),
            "state": self.state,
            "goal": None if g is None else [float(g["x"]), float(g["y"])],
            "goal_id": "" if g is None else str(g.get("id", ""))[:MAX_ID],
            "segment": int(self.segment),
            "segments": max(0, len(self.waypoints) - 1),
            "progress": self.progress(),
            "reason": clip(reason),
        }

    def _what_now(self) -> str:
        """A reason for a state entered without one: NavState never says nothing."""
        n = max(0, len(self.waypoints) - 1)
        k = min(self.segment + 1, n)
        return {
            "idle": "no goal",
            "turning": f"turning towards waypoint {k} of {n}",
            "driving": f"driving to waypoint {k} of {n}",
        }.get(self.state, self.state)

    def progress(self) -> float:
        if self.state == "arrived":
            return 1.0
        wp = self.waypoints
        if len(wp) < 2:
            return 0.0
        lengths, total = self._lengths()
        if not (0 < total < math.inf):
            return 0.0
        i = min(self.segment, len(lengths) - 1)
        done = sum(lengths[:i])
        if self.pose is not None and lengths[i] > 0:
            (ax, ay), (bx, by) = wp[i], wp[i + 1]
            t = ((self.pose["x"] - ax) * (bx - ax) + (self.pose["y"] - ay) * (by - ay)) / lengths[i]
            done += min(max(t, 0.0), lengths[i])
        if self.segment >= len(lengths):
            done = total
        frac = done / total
        return float(min(max(frac, 0.0), 1.0)) if math.isfinite(frac) else 0.0

    def _lengths(self) -> tuple[list[float], float]:
        """Segment lengths (m) and their sum, cached: NavState asks many times a second and a
        path may have 100000 points."""
        wp = self.waypoints
        key = (id(wp), len(wp), wp[-2], wp[-1])  # _at_end appends and moves the last but one
        if self._len_key != key:
            lengths = [math.dist(wp[k], wp[k + 1]) for k in range(len(wp) - 1)]
            self._len_key, self._len_val = key, (lengths, sum(lengths))
        return self._len_val

    def _enter(self, state: NavStateState, now: float, reason: str = "") -> None:
        if state != self.state:
            self.transitions.append(state)
        if state != "paused":
            self._pose_hold = None
            self._link_hold = False
        if state != "replanning":
            self._holding = False
        self.state, self.reason, self._since = state, reason, now

    def _send(self, kind: MotionCommandKind, magnitude: int = 0) -> int:
        ident = self._next_id
        self._next_id += 1
        self._out.commands.append({"id": ident, "kind": kind, "magnitude": int(magnitude)})
        return ident

    def _move(self, kind: MotionCommandKind, magnitude: int, purpose: str, now: float) -> None:
        ident = self._send(kind, magnitude)
        self.motion = Motion(ident, kind, int(magnitude), purpose, now)

    def halt(self) -> None:
        """Stop the motion under way, if any (the navigator is shutting down)."""
        self._halt()

    def _halt(self) -> None:
        """Stop whatever motion is under way (it is not resumed)."""
        if self.motion is not None:
            self._send("stop")
            self._stopping = True
        self.motion = None

    def _fail(self, now: float, reason: str) -> None:
        """Failed, with the robot stopped (a stop is sent even if no motion is known)."""
        self._send("stop")
        self._stopping = True
        self.motion = None
        self._enter("failed", now, reason)

    # ================================================================ inputs
    def on_goal(self, goal: Goal, now: float, age_s: float = 0.0) -> None:
        """A new goal cancels the current one (its motion is stopped first). `age_s`: time
        already spent on it (a goal resumed after a restart keeps its deadline)."""
        self._halt()
        self.goal = goal.copy()
        self._deadline_s = now - max(0.0, age_s) + self.p.goal_timeout_s
        self._pose_hold = None
        by_name: Mapping[str, Any] = goal
        bad = [
            k
            for k in ("x", "y", "theta", "tolerance_m")
            if by_name.get(k) is not None and not math.isfinite(float(by_name[k]))
        ]
        if bad:
            self.goal = None
            self.waypoints, self.segment = [], 0
            self._fail(now, f"bad goal: {', '.join(bad)} not finite")
            return
        self.waypoints, self.segment, self._yield_to = [], 0, ""
        self._loc_steps = self._corrections = self._replans = 0
        self._looked = False
        if self._converged():
            self._plan(now, "planning", accept_pushed=True)
        else:
            self._enter("localising", now, "waiting for a converged pose")

    def on_pose(self, pose: PoseEstimate, now: float) -> None:
        self.pose, self.pose_s = pose, now
        if self._pose_hold is not None and self.state == "paused":
            self._pose_back(now)
        elif self.state == "localising" and self.motion is None and self._converged():
            self._plan(now, "planning")
        elif self.state in MOVING and self.motion is not None and self.motion.done_s is not None:
            if now - self.motion.done_s >= self.p.pose_settle_s:
                self._after_motion(now)
        elif self.state == "driving" and self.motion is not None and self._off_path() is not None:
            off = self._off_path()
            self._halt()
            self._replan(now, f"{off:.2f} m off the path")

    def on_path(self, path: Path, now: float, token: int | None = None) -> None:
        """A Path: the reply to plan request `token`, or (token None) one seen on the topic.

        While a path is being driven, the planner's own re-plan of this goal on a newer map
        (it re-plans when a new map version blocks the path ahead) replaces it."""
        if self.goal is None:
            return
        if (
            token is None
            and self.state in (*MOVING, "paused")
            and not self._link_hold
            and path.get("goal_id", "") == str(self.goal.get("id", ""))
            and (
                int(path.get("map_version", -1)) > self._path_version
                or path.get("yield_to", "") != self._yield_to  # told to give way, or to go on
                or self._new_spot(path)
            )
        ):
            self._halt()
            self._enter("replanning", now, f"planner re-planned on map {path['map_version']}")
            self._accept_pushed, self._waiting_map_above = True, None
        if self.state not in ("planning", "replanning"):
            return
        if path.get("goal_id", "") != str(self.goal.get("id", "")):
            return
        if token is None and not self._accept_pushed:
            return
        if token is not None and token != self._plan_token:
            return  # the answer to an older request
        if self._waiting_map_above is not None and token is None:
            return  # computed before the patched map
        if path["status"] in WAIT_STATUS:
            if token is not None:  # the planner is up but its own peers are not: ask again
                have = int(path.get("map_version", 0))
                if path["status"] == "NO_MAP" and 0 < have < self._asked_version:
                    # the version we asked for did not come (a patch that never got served, a
                    # bad announcement): the next request takes the map the planner has
                    self.map_version = have
                self._wait_planner(now, f"{path['status']}: {path.get('message', '')}")
            return
        if path["status"] == "OK" and not path["waypoints"]:
            if token is not None:  # an answer we cannot drive: ask again
                self._wait_planner(now, "the planner's path has no waypoints")
            return
        self._plan_token += 1  # any later reply to this round is stale
        if path["status"] != "OK":
            self._fail(now, f"{path['status']}: {path.get('message', '')}".rstrip(": "))
            return
        if token is not None:
            self._out.paths.append(path)
        self._path_version = int(path.get("map_version", -1))
        self._yield_to = str(path.get("yield_to", ""))
        self.waypoints = [(float(x), float(y)) for x, y in path["waypoints"]]
        self.segment, self._turns, self._corrections = 0, 0, 0
        if self._yield_to and self._near_end():
            self.segment = len(self.waypoints) - 1
            self._hold(now)
            return
        self._next_move(now)

    def on_plan_failed(self, token: int, reason: str, now: float, final: bool = False) -> None:
        """No answer to request `token`; `final`: it can never get one (the request itself was
        refused), so the goal fails instead of asking again."""
        if token != self._plan_token or self.state not in ("planning", "replanning"):
            return
        if final:
            self._fail(now, f"cannot ask the planner: {reason}")
            return
        self._wait_planner(now, reason)

    def on_obstacle(self, event: ObstacleEvent, now: float) -> None:
        self.obstacle, self.obstacle_s = event, now
        st = event["state"]
        paused_moving = self.state == "paused" and self._resume_to in MOVING
        if self._link_hold:
            return  # nothing moves until the link is back (then the goal is re-planned)
        if st == "static" and (self.state in MOVING or paused_moving):
            self._halt()
            self._waiting_map_above = self.map_version
            self._replan(now, f"static obstacle {event['distance_m']:.2f} m ahead", wait_map=True)
        elif (
            self.state == "paused"
            and st in ("dynamic", "clear")
            and self._pose_hold is None
            and not self.held_by
        ):
            self._resume(now)
        elif self.state == "paused" and st == "stale":
            self.reason = f"depth data stale: {event.get('reason', '')}".strip()

    def on_motor(self, ms: MotorState, now: float) -> None:
        m = self.motion
        st = ms["state"]
        released = bool(self.held_by) and not ms.get("held_by", "")
        self.held_by = ms.get("held_by", "")
        if released and m is not None and not m.acked:
            m.sent_s = now  # a motion queued behind the person's stop gets its report from now
        if self._link_hold:
            self._on_link(ms, now)
            return
        if released and self.state == "paused" and st == "moving" and self._pose_hold is None:
            self._enter(self._resume_to, now)  # the gateway resumed on the release
        if self._stopping and st in ("stopped", "idle") and (m is None or ms["command_id"] != m.id):
            self._stopping = False  # the end of a motion we stopped
            if self._plan_on_stop and self.state == "replanning":
                self._request_plan(now, accept_pushed=False)
            return
        if m is None:
            return
        if ms["command_id"] == m.id and st != "idle":
            m.acked = True
            if st in ("moving", "paused", "done"):
                # the gateway runs commands in order: a motion of ours under way means the stop
                # we sent before it is done, even if its report was lost (a cut link)
                self._stopping = False
        elif m.acked and m.done_s is None and st == "idle" and ms["command_id"] < m.id:
            # a restarted motor gateway knows nothing of our motion (the firmware stopped it)
            self.motion = None
            if self.state == "localising":
                self._since = now
            else:
                self._pose_hold = None
                self._replan(now, "motor gateway restarted: motion lost")
            return
        if st == "fault":
            self._fail(now, f"motor: {ms.get('reason') or st}")
            return
        if not ms.get("link_ok", True):
            # the motion's fate is unknown (the firmware's watchdog stops the wheels if the
            # gap lasts): wait for the link, then stop and plan again from the pose
            self.motion, self._pose_hold = None, None
            self._enter("paused", now, f"motor link lost: {ms.get('reason') or 'no reply'}")
            self._link_hold = True
            return
        if ms["command_id"] != m.id:
            return
        if st == "done" and m.done_s is None:
            # done while paused (the target was reached while braking): the gateway still holds
            # every further motion until a resume, so stay paused; the resume moves on
            m.done_s = now
            if self.state == "localising":
                self.motion = None
                self._since = now
        elif st == "paused" and self.state in (*MOVING, "localising"):
            self._resume_to = self.state
            why = f"stopped by {self.held_by}" if self.held_by else self._watch_reason()
            self._enter("paused", now, why)
        elif st == "stopped" and not self._stopping:
            # not our stop (the gateway stops a motion when it loses sight of the navigator,
            # e.g. across a router restart): the robot stands, plan again from where it is
            self.motion = None
            self._replan(now, f"motion stopped: {ms.get('reason', '')}".rstrip(": "))

    def _on_link(self, ms: MotorState, now: float) -> None:
        """A MotorState while paused for a lost link: a fault fails the goal; the link back
        stops whatever the firmware still does and re-plans from the pose."""
        if ms["state"] == "fault":
            self._fail(now, f"motor: {ms.get('reason') or 'fault'}")
        elif ms.get("link_ok", True):
            self._send("stop")
            self._stopping = True
            if not self._converged():  # it was localising: again, from the start
                self._loc_steps = 0
                self._enter("localising", now, "waiting for a converged pose")
                return
            # asked once the stop is reported: a motion sent before the gateway takes the stop
            # would be dropped by it
            self._replan(now, "motor link back", wait_map=True)
            self._waiting_map_above, self._plan_on_stop = None, True
            self._plan_next_s = now + self.p.ack_timeout_s  # the report lost: ask anyway

    def on_map_version(self, msg: MapVersion, now: float) -> None:
        self.map_version = max(self.map_version, int(msg["version"]))
        if (
            self.state == "replanning"
            and self._waiting_map_above is not None
            and self.map_version > self._waiting_map_above
        ):
            self._waiting_map_above = None
            self._request_plan(now, accept_pushed=True)

    def tick(self, now: float) -> None:
        p, m = self.p, self.motion
        if self.state in ACTIVE and now >= self._deadline_s:
            why = f" ({self.reason})" if self.reason else ""
            self._fail(now, f"goal not reached within {p.goal_timeout_s:g} s{why}")
            return
        unreported = m is not None and not m.acked and m.done_s is None and not self.held_by
        if unreported and m is not None and now - m.sent_s > p.ack_timeout_s:
            self.motion = None
            self._fail(now, f"motor gateway did not report on command {m.id}")
            return
        st = self.state
        if st in MOVING and m is not None and m.done_s is None and self._pose_stale(now):
            self._send("pause")  # the robot must not drive blind while the localiser is away
            self._hold_for_pose(now, "resume")
            return
        if st in MOVING and m is not None and m.done_s is None and self._watch_stale(now, m.sent_s):
            self._send("pause")  # nor while nobody watches the corridor
            self._resume_to = st
            self._enter("paused", now, "waiting for the obstacle watch")
            return
        if st == "localising" and self.motion is None and now - self._since >= p.localise_wait_s:
            if self._pose_stale(now):
                self.reason = "waiting for a pose from the localiser"
            else:
                self._localise_step(now)
        elif st in MOVING and m is not None and m.done_s is not None:
            if now - m.done_s >= p.pose_wait_s:
                self._after_motion(now)
        elif st == "replanning" and self._holding:
            if now - self._since >= self.p.yield_poll_s:
                self._hold(now)  # the planner's answer may be the way on
                self._request_plan(now, accept_pushed=True)
        elif st in ("planning", "replanning"):
            if self._waiting_map_above is not None:
                if now - self._since >= p.map_wait_s:
                    self._waiting_map_above = None
                    self._request_plan(now, accept_pushed=False)
            elif self._plan_next_s is not None:
                if now >= self._plan_next_s:
                    self._request_plan(now, accept_pushed=False)
            elif now - self._since >= p.plan_timeout_s:
                self._wait_planner(now, f"no path within {p.plan_timeout_s:g} s")
        elif st == "paused" and self._link_hold:
            if now - self._since >= p.link_wait_s:
                self._fail(now, f"motor: link down for {p.link_wait_s:g} s ({self.reason})")
        elif st == "paused" and self._pose_hold is not None:
            pass  # waits for a pose until the goal's deadline
        elif st == "paused" and not self.held_by and now - self._since >= p.pause_timeout_s:
            self._halt()
            self._replan(now, f"paused for {p.pause_timeout_s:g} s")

    # ================================================================ behaviour
    def _converged(self) -> bool:
        return self.pose is not None and bool(self.pose.get("converged"))

    def _localise_step(self, now: float) -> None:
        if self._loc_steps >= 2 * self.p.localise_attempts:
            self._fail(now, f"not localised after {self.p.localise_attempts} turns")
            return
        if self._loc_steps % 2 == 0:
            self._move("left", self.p.localise_turn_deg, "localise_turn", now)
            self.reason = f"turning to localise ({self._loc_steps // 2 + 1})"
        else:
            self._move("forward", self.p.localise_drive_cm, "localise_drive", now)
            self.reason = "driving to localise"
        self._loc_steps += 1

    def _plan(self, now: float, state: NavStateState, accept_pushed: bool = False) -> None:
        self._plan_backoff_s = self.p.plan_retry_s
        self._enter(state, now, "asking the planner for a path")
        self._request_plan(now, accept_pushed)

    def _replan(self, now: float, reason: str, wait_map: bool = False) -> None:
        self._replans += 1
        if self._replans > self.p.max_replans:
            self._fail(now, f"gave up after {self.p.max_replans} re-plans ({reason})")
            return
        self._plan_backoff_s = self.p.plan_retry_s
        self._enter("replanning", now, reason)
        if not wait_map:
            self._waiting_map_above = None
            self._request_plan(now, accept_pushed=False)

    def _request_plan(self, now: float, accept_pushed: bool) -> None:
        assert self.goal is not None
        if self.pose is None:
            self._fail(now, "no pose to plan from")
            return
        self._plan_token += 1
        self._accept_pushed = accept_pushed
        self._since = now
        self._plan_next_s = None
        self._plan_on_stop = False
        req: PlanRequest = {
            "start": [float(self.pose["x"]), float(self.pose["y"])],
            "goal": [float(self.goal["x"]), float(self.goal["y"])],
            "robot_radius_m": self.p.robot_radius_m,
            "snap_tolerance_m": self.p.start_snap_tolerance_m,
            "goal_id": str(self.goal.get("id", ""))[:MAX_ID],
            "min_map_version": self.map_version,
        }
        if self.robot:
            req["robot"] = self.robot
        self._asked_version = self.map_version
        self._out.plan_requests.append((self._plan_token, req))

    def _wait_planner(self, now: float, reason: str) -> None:
        """No usable answer yet: ask again after a back-off (the goal's deadline ends it)."""
        self.reason = f"waiting for planner: {reason}".rstrip(": ")
        self._plan_next_s = now + self._plan_backoff_s
        self._plan_backoff_s = min(2 * self._plan_backoff_s, self.p.plan_retry_max_s)

    def _watch_stale(self, now: float, since: float) -> bool:
        return now - max(self.obstacle_s, since) > self.p.watch_timeout_s

    def _pose_stale(self, now: float) -> bool:
        return self.pose is None or now - self.pose_s > self.p.pose_timeout_s

    def _hold_for_pose(self, now: float, how: str) -> None:
        """Paused until a pose comes: then `resume` the paused motion or plan the `next` one."""
        if self.state in MOVING:
            self._resume_to = self.state
        self._enter("paused", now, "waiting for a pose from the localiser")
        self._pose_hold = how

    def _pose_back(self, now: float) -> None:
        how, self._pose_hold = self._pose_hold, None
        if not self._converged():  # a localiser restarted from nothing: localise again first
            self._halt()
            self._loc_steps = 0
            self._enter("localising", now, "waiting for a converged pose")
        elif how == "next":
            self._next_move(now)
        elif self.obstacle is not None and self.obstacle["state"] in ("blocked", "stale"):
            self.reason = self._watch_reason()  # the obstacle's own clear/dynamic resumes it
        else:
            self._resume(now)

    def _watch_reason(self) -> str:
        ev = self.obstacle
        return (ev.get("reason") if ev is not None else None) or "paused by the obstacle watch"

    def _resume(self, now: float) -> None:
        self._send("resume")
        self._enter(self._resume_to, now)

    def _off_path(self) -> float | None:
        """Distance of the pose from the current segment when more than max_offpath_m."""
        if self.pose is None or self.segment + 1 >= len(self.waypoints):
            return None
        (ax, ay), (bx, by) = self.waypoints[self.segment], self.waypoints[self.segment + 1]
        px, py = self.pose["x"], self.pose["y"]
        L2 = (bx - ax) ** 2 + (by - ay) ** 2
        t = (
            0.0
            if L2 == 0
            else min(1.0, max(0.0, ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / L2))
        )
        d = math.hypot(ax + t * (bx - ax) - px, ay + t * (by - ay) - py)
        return d if d > self.p.max_offpath_m else None

    def _after_motion(self, now: float) -> None:
        m = self.motion
        self.motion = None
        if m is None:
            return
        if m.purpose == "drive":
            self.segment += 1
            self._turns = 0
        elif m.purpose == "drive_part":
            self._turns = 0  # the rest of the segment is aimed afresh from the new pose
        elif m.purpose == "final_turn":
            self._enter("arrived", now, self._arrival_note())
            return
        self._next_move(now)

    def _arrival_note(self) -> str:
        assert self.goal is not None and self.pose is not None
        d = math.hypot(self.goal["x"] - self.pose["x"], self.goal["y"] - self.pose["y"])
        return f"{d:.2f} m from the goal"

    def _next_move(self, now: float) -> None:
        """Turn towards, or drive to, the end of the current segment from the current pose."""
        assert self.goal is not None
        if self._pose_stale(now):
            self._hold_for_pose(now, "next")
            return
        assert self.pose is not None
        px, py, th = float(self.pose["x"]), float(self.pose["y"]), float(self.pose["theta"])
        while True:
            if self.segment + 1 >= len(self.waypoints):
                self._at_end(now, px, py, th)
                return
            off = self._off_path()
            if off is not None:
                self._replan(now, f"{off:.2f} m off the path")
                return
            tx, ty = self.waypoints[self.segment + 1]
            dist = math.hypot(tx - px, ty - py)
            if dist * 100 >= self.p.min_forward_cm:
                break
            self.segment += 1
            self._turns = 0
        err = wrap_angle(math.atan2(ty - py, tx - px) - th)
        deg = round(math.degrees(abs(err)))
        if deg > self.p.heading_tolerance_deg and self._turns < self.p.max_turns_per_segment:
            self._turns += 1
            self._enter("turning", now)
            self._move("left" if err > 0 else "right", deg, "turn", now)
        elif dist > self.p.max_drive_m + 0.5:  # a last part shorter than 0.5 m is not worth a stop
            self._enter("driving", now)
            self._move("forward", round(self.p.max_drive_m * 100), "drive_part", now)
        else:
            self._enter("driving", now)
            self._move("forward", round(dist * 100), "drive", now)

    def _new_spot(self, path: Path) -> bool:
        """A give-way path to another spot than the one being driven to."""
        if not path.get("yield_to") or not path["waypoints"] or not self.waypoints:
            return False
        (x, y), (u, v) = path["waypoints"][-1], self.waypoints[-1]
        return math.hypot(x - u, y - v) > self.p.yield_near_m

    def _near_end(self) -> bool:
        if self.pose is None or not self.waypoints:
            return False
        x, y = self.waypoints[-1]
        return math.hypot(x - self.pose["x"], y - self.pose["y"]) <= self.p.yield_near_m

    def _hold(self, now: float) -> None:
        """At the end of a path that gives way: wait for the planner's path on (pushed once
        the other robot is by; asked for every `yield_poll_s`)."""
        self._enter("replanning", now, f"giving way to {self._yield_to}")
        self._holding, self._accept_pushed, self._waiting_map_above = True, True, None

    def _at_end(self, now: float, px: float, py: float, th: float) -> None:
        assert self.goal is not None
        if self._yield_to:
            self._hold(now)
            return
        g = self.goal
        d = math.hypot(g["x"] - px, g["y"] - py)
        tol = float(g.get("tolerance_m", 0.1))
        spent = self._corrections >= self.p.goal_corrections
        if d > tol and spent:
            self._fail(now, f"stopped {d:.2f} m from the goal (tolerance {tol:.2f} m)")
            return
        if d > tol * self.p.goal_correct_share and not spent:
            self._corrections += 1
            self.waypoints.append((float(g["x"]), float(g["y"])))
            self.waypoints[-2] = (px, py)  # a short extra segment from where it stands
            self._turns = 0
            self._next_move(now)
            return
        look = int(g.get("look_around_deg") or 0)
        if look and not self._looked:
            self._looked = True
            self._enter("turning", now, "looking around")
            self._move("left", look, "look_turn", now)
            return
        if "theta" in g and g["theta"] is not None:
            err = wrap_angle(float(g["theta"]) - th)
            deg = round(math.degrees(abs(err)))
            if deg > self.p.heading_tolerance_deg:
                self._enter("turning", now, "final heading")
                self._move("left" if err > 0 else "right", deg, "final_turn", now)
                return
        self._enter("arrived", now, f"{d:.2f} m from the goal")
