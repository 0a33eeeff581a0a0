# Generated from schemas/*.schema.json by `python -m common.messages_gen`: do not edit, rerun it.
# A message is a dict at runtime; NotRequired marks a field a sender may leave out (validation
# fills in those with a default, so a received message has them).

from __future__ import annotations

from typing import Any, Literal, TypeAlias, TypedDict

from numpy import float32, float64, int8, uint8, uint16
from numpy.typing import NDArray
from typing_extensions import NotRequired


class Collision(TypedDict):
    """Simulator: the robot footprint touched world geometry."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    x: float
    y: float
    theta: float
    what: str
    by_actor: NotRequired[bool]
    """every hit is a moving actor that walked into the robot: at the point of contact the footprint was not moving towards it (at most 0.02 m/s) while the actor was"""


class Mount(TypedDict):
    height_m: float
    """camera height above the floor"""
    forward_m: float
    """camera ahead of the rotation centre along robot +x"""
    pitch_rad: float
    """positive = looking down"""


class DepthFrame(TypedDict):
    """One depth image of the Kinect-class camera, millimetres, 0 = no return."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    seq: int
    frame_id: str
    width: int
    height: int
    fx: float
    """focal length, px"""
    fy: float
    cx: float
    """principal point, px"""
    cy: float
    depth_mm: NDArray[uint16]
    """uint16 [height, width] depth in mm, 0 = no return"""
    min_range_m: float
    max_range_m: float
    mount: Mount


ExploreStateState: TypeAlias = Literal["waiting", "exploring", "done", "failed"]
"""waiting: for a map and a pose; done: no reachable frontier left"""


class ExploreState(TypedDict):
    """The explorer's progress: the frontier it sends the robot to, and whether any reachable frontier is left."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    state: ExploreStateState
    """waiting: for a map and a pose; done: no reachable frontier left"""
    goal: list[float] | None
    """the current frontier goal (map frame, m)"""
    goals: int
    """frontier goals sent so far"""
    frontiers: int
    """reachable frontiers on the latest map"""
    map_version: int
    reason: str


class Goal(TypedDict):
    """A navigation goal in the map frame."""

    stamp_ns: NotRequired[int]
    """time of the data, ns since the Unix epoch"""
    x: float
    y: float
    theta: NotRequired[float]
    """final heading, rad; absent = any"""
    tolerance_m: NotRequired[float]
    look_around_deg: NotRequired[int]
    """on arrival, before the final heading, turn this many degrees left in place (a narrow camera sees around: the mapper's scans)"""
    id: NotRequired[str]


class LocaliseGlobal(TypedDict):
    """Forget the pose and localise again over the whole map (the robot was carried, or its estimate is not trusted). The localiser reports mode 'global', not converged, until a turn in place has found it."""

    stamp_ns: NotRequired[int]
    """time of the request, ns since the Unix epoch"""
    reason: NotRequired[str]
    """why, for the log"""


class Map(TypedDict):
    """A site's occupancy grid (ROS values: 0 free, 100 occupied, -1 unknown)."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    site: str
    version: int
    resolution_m: float
    origin: list[float]
    width: int
    height: int
    occ: NotRequired[NDArray[int8]]
    """int8 [height, width], row 0 = lowest y"""
    navigable: NotRequired[NDArray[uint8]]
    """uint8 [height, width], 1 = navigable for robot_radius_m"""
    robot_radius_m: NotRequired[float]


MapPatchOp: TypeAlias = Literal["add", "reset"]


class MapPatch(TypedDict):
    """A static obstacle to burn into the map (map frame), or a reset."""

    stamp_ns: NotRequired[int]
    """time of the data, ns since the Unix epoch"""
    robot: NotRequired[str]
    reason: NotRequired[str]
    op: NotRequired[MapPatchOp]
    polygon: NotRequired[list[list[float]]]
    points: NotRequired[NDArray[float32 | float64]]
    """float [N, 2] map-frame points"""


class MapRequest(TypedDict):
    """Query payload for a site's map."""

    robot_radius_m: NotRequired[float]
    """navigable layer for this radius"""
    layers: NotRequired[list[Literal["occ", "navigable"]]]


class MapVersion(TypedDict):
    """Announces a new version of a site's map."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    site: str
    version: int
    reason: str


MotionCommandKind: TypeAlias = Literal["forward", "left", "right", "pause", "resume", "stop"]


class MotionCommand(TypedDict):
    """A command to the wheel controller."""

    stamp_ns: NotRequired[int]
    """time of the data, ns since the Unix epoch"""
    id: NotRequired[int]
    kind: MotionCommandKind
    magnitude: NotRequired[int]
    """cm for forward, degrees for turns"""


MotorStateState: TypeAlias = Literal["idle", "moving", "paused", "done", "fault", "stopped"]


class MotorState(TypedDict):
    """State of the wheel controller and serial link."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    command_id: int
    state: MotorStateState
    reason: str
    travelled: int
    """cm or degrees of the current motion"""
    target: int
    link_ok: bool
    held_by: NotRequired[str]
    """who holds the wheels with an OperatorStop; empty when nobody does"""


NavStateState: TypeAlias = Literal[
    "idle",
    "localising",
    "planning",
    "turning",
    "driving",
    "paused",
    "replanning",
    "arrived",
    "failed",
]


class NavState(TypedDict):
    """The navigator's executive state."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    state: NavStateState
    goal: list[float] | None
    goal_id: str
    segment: int
    segments: int
    progress: float
    """fraction of the path done"""
    reason: str


ObstacleEventState: TypeAlias = Literal["clear", "blocked", "dynamic", "static", "stale"]


class ObstacleEvent(TypedDict):
    """What the obstacle watch sees in the corridor ahead."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    blocked: bool
    distance_m: float
    """along the path"""
    segment: int
    points: int
    state: ObstacleEventState
    reason: NotRequired[str]
    corridor: NotRequired[list[list[float]]]
    """the corridor checked, as a polygon [x, y] m in the map frame: the left edge of its boxes out along the path, then the right edge back (4 vertices a box, at most 16 boxes); empty without a pose or path, and in stale events"""
    blocking_points: NotRequired[list[list[float]]]
    """the points in the corridor, [x, y] m in the map frame: at most one per 10 cm cell, at most the 64 nearest the robot; empty without a pose"""


class Odometry(TypedDict):
    """Encoder dead reckoning in the odom frame (the thesis' differential-drive equations)."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    seq: int
    x: float
    y: float
    theta: float
    """rad"""
    left_m: float
    """cumulative left wheel travel"""
    right_m: float
    """cumulative right wheel travel"""
    moving: bool


class OperatorStop(TypedDict):
    """A person's stop: with hold true the motor gateway pauses the wheels and lets nothing move them (no resume from the navigator or the obstacle watch, motions wait paused) until the same key says hold false."""

    stamp_ns: NotRequired[int]
    """time of the request, ns since the Unix epoch"""
    hold: bool
    """true: stop and hold; false: release the hold"""
    by: NotRequired[str]
    """who asked (for the log and the motor state)"""


class PatchReply(TypedDict):
    """Reply to a map patch: sent only once the patch is durable."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    ok: bool
    version: int
    code: str
    reason: str


PathStatus: TypeAlias = Literal[
    "OK",
    "START_OCCUPIED",
    "GOAL_OCCUPIED",
    "OUT_OF_MAP",
    "NO_PATH",
    "NO_MAP",
    "NO_POSE",
    "SMOOTHING_VIOLATION",
    "PLAN_ERROR",
]


class Path(TypedDict):
    """A planned path: straight segments through the waypoints (map frame)."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    goal_id: str
    status: PathStatus
    message: str
    waypoints: list[list[float]]
    raw_length_m: float
    length_m: float
    map_version: int
    time_ms: float
    yield_to: NotRequired[str]
    """set on a fleet's path that gives way: the robot it waits for; the path ends at the yield spot, not at the goal, and the planner sends the path to the goal once that robot has gone by. Absent or empty: the path ends at the goal"""


PlanRequestHeuristic: TypeAlias = Literal["octile", "euclidean"]


PlanRequestSmoother: TypeAlias = Literal["los", "gradient", "none"]


class PlanRequest(TypedDict):
    """An ad-hoc planning request to the site planner."""

    start: list[float]
    goal: list[float]
    robot_radius_m: NotRequired[float]
    clearance_weight: NotRequired[float]
    snap_tolerance_m: NotRequired[float]
    heuristic: NotRequired[PlanRequestHeuristic]
    smoother: NotRequired[PlanRequestSmoother]
    goal_id: NotRequired[str]
    min_map_version: NotRequired[int]
    """plan on this map version or a newer one: the planner waits (up to its map_wait_s) for its map loader when it has an older one, and answers NO_MAP if the version does not come"""
    robot: NotRequired[str]
    """the robot that will drive the path (a fleet's navigator names itself): the site planner applies its give-way rule to it. Empty: a plain plan"""


PoseEstimateMode: TypeAlias = Literal["global", "tracking", "lost", "thesis", "hint", "slam"]


class PoseEstimate(TypedDict):
    """Localiser output in the map frame."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    x: float
    y: float
    theta: float
    """rad"""
    cov: list[float]
    """3x3 covariance of (x, y, theta), row-major"""
    converged: bool
    confidence: float
    particles: int
    mode: PoseEstimateMode


class PoseHint(TypedDict):
    """A user's initial pose for the localiser, with its spread."""

    stamp_ns: NotRequired[int]
    """time of the data, ns since the Unix epoch"""
    x: float
    y: float
    theta: float
    """rad"""
    sigma_xy_m: NotRequired[float]
    sigma_theta_rad: NotRequired[float]


class RangeScan(TypedDict):
    """Virtual laser scan derived from a depth frame; angles CCW from robot +x."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    seq: int
    frame_id: str
    angle_min: float
    """rad"""
    angle_increment: float
    """rad"""
    range_min_m: float
    range_max_m: float
    ranges_m: NDArray[float32]
    """float32 ranges, NaN = no return"""
    origin_forward_m: float
    """scan origin ahead of the rotation centre"""
    floor_m: NotRequired[NDArray[float32]]
    """float32 farthest floor seen along each beam (m from the scan origin), NaN = none: a beam without a return is clear that far"""
    obstacle_m: NotRequired[NDArray[float32]]
    """float32 nearest return along each beam from just above the floor to robot height (m from the scan origin), NaN = none"""


class SerialPort(TypedDict):
    """Simulator: the pseudo-terminal of a robot's firmware UART."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    path: str


SimControlOp: TypeAlias = Literal["teleport", "restart_actors"]


class SimControl(TypedDict):
    """Simulator control: teleport a robot (kidnap) or restart the scripted actors' clock."""

    stamp_ns: NotRequired[int]
    """time of the data, ns since the Unix epoch"""
    op: SimControlOp
    x: NotRequired[float]
    y: NotRequired[float]
    theta: NotRequired[float]


class Stats(TypedDict):
    """A service's counters, answered on its stats queryable."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    service: str
    robot: str
    uptime_s: float
    ready: NotRequired[bool]
    """the service holds its health token: it can do its job"""
    waiting_for: NotRequired[str]
    """what the service still waits for before it is ready (empty once ready)"""
    messages_in: int
    messages_out: int
    rejected: int
    errors: int
    rejected_by_reason: dict[str, int]
    """messages refused before reaching the service, by reason (codec, schema, nonfinite, stamp_ahead, ...)"""
    errors_by_kind: NotRequired[dict[str, int]]
    """exceptions while handling one message, by '<where>: <exception type>'"""
    last_latency_ms: float
    extra: NotRequired[dict[str, Any]]


class Truth(TypedDict):
    """Simulator ground-truth pose of a robot (map frame)."""

    stamp_ns: int
    """time of the data, ns since the Unix epoch"""
    x: float
    y: float
    theta: float
    """rad"""
