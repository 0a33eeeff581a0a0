"""`plan()`: from a GridMap, a start and a goal in metres to a checked, smoothed path.

Steps: navigable cells for the robot radius (`GridMap.navigable`), start/goal checks (optionally
snapped to the nearest navigable cell), clearance penalty (`costmap`), A* (`astar`, or the
plain Python `reference`), then a smoother: the thesis' line of sight (`lineofsight`, default),
the gradient descent of thesis 2.2.3.1 (`gradient`, checked against the map) or none.

Path points are cell centres, except that the path starts exactly at the start and ends exactly
at the goal (unless one was snapped, then it starts or ends at the snapped cell's centre).
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, TypedDict

import numpy as np

from common.gridmap import OCCUPIED, GridMap
from common.messages import PathStatus

from . import errors
from .astar import HEURISTICS, astar
from .costmap import clearance_m, clearance_penalty
from .gradient import gradient_smooth
from .lineofsight import bad_segments, keep_turn_room, los_smooth, segment_ok, touched_cells
from .reference import astar_reference

SMOOTHERS = ("los", "gradient", "none")
SEARCHES = ("fast", "reference")
SNAP_CANDIDATES = 2000  # cells a snap tries, nearest first


@dataclass(frozen=True)
class PlanOptions:
    """Planner parameters. Lengths in metres."""

    robot_radius_m: float = 0.20  # half the robot's 0.40 m width; it turns in place
    # the footprint's farthest corner from the rotation centre: turning points of the smoothed
    # path are kept where there is that much room (0 = turn anywhere, as the thesis did)
    turn_radius_m: float = 0.0
    clearance_weight: float = 1.0  # 0 = the thesis' pure shortest path
    clearance_range_m: float = 0.5  # clearance beyond which a cell costs nothing extra
    heuristic: str = "octile"  # or "euclidean" (the thesis')
    smoother: str = "los"  # "los" | "gradient" | "none"
    keep_clearance: bool = True  # line of sight keeps (most of) the clearance of the search
    clearance_slack: float = 0.5  # penalty a shortcut may add over the stretch it replaces
    snap_tolerance_m: float = 0.0  # move a blocked start/goal to a navigable cell this close
    goal_snap_tolerance_m: float | None = None  # for the goal if set (e.g. Goal.tolerance_m)
    search: str = "fast"  # "fast" (compiled) | "reference" (plain Python)
    gradient_data_weight: float = 0.5  # A in thesis 2.2.3.1
    gradient_smooth_weight: float = 0.1  # B in thesis 2.2.3.1
    gradient_tolerance_m: float = 1e-5
    gradient_max_iterations: int = 5000

    def __post_init__(self) -> None:
        for name in (
            "robot_radius_m",
            "turn_radius_m",
            "clearance_weight",
            "clearance_range_m",
            "snap_tolerance_m",
            "clearance_slack",
            "gradient_data_weight",
            "gradient_smooth_weight",
            "gradient_tolerance_m",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"PlanOptions.{name} must be a finite number >= 0, got {value!r}")
        g = self.goal_snap_tolerance_m
        if g is not None and not (isinstance(g, (int, float)) and math.isfinite(g) and g >= 0):
            raise ValueError(
                f"PlanOptions.goal_snap_tolerance_m must be None or a finite number >= 0, got {g!r}"
            )
        if self.heuristic not in HEURISTICS:
            raise ValueError(
                f"PlanOptions.heuristic must be one of {sorted(HEURISTICS)}, got {self.heuristic!r}"
            )
        if self.smoother not in SMOOTHERS:
            raise ValueError(
                f"PlanOptions.smoother must be one of {SMOOTHERS}, got {self.smoother!r}"
            )
        if self.search not in SEARCHES:
            raise ValueError(f"PlanOptions.search must be one of {SEARCHES}, got {self.search!r}")
        if int(self.gradient_max_iterations) < 1:
            raise ValueError("PlanOptions.gradient_max_iterations must be >= 1")


class PathFields(TypedDict):
    """The planner's fields of a Path message: all but `stamp_ns` and `goal_id`, which the
    service adds (mypy checks the whole against common.messages.Path there)."""

    status: PathStatus
    message: str
    waypoints: list[list[float]]
    raw_length_m: float
    length_m: float
    map_version: int
    time_ms: float


@dataclass
class PlanResult:
    """A path on the map. Waypoints in metres (map frame); cells as (ix, iy)."""

    waypoints: list[list[float]]  # smoothed path, start first, goal last
    raw_waypoints: list[list[float]]  # the search's path (cell centres, exact end points)
    raw_cells: np.ndarray  # int64 [n, 2] cells of the A* path
    raw_length_m: float
    length_m: float
    cost: float  # the search's cost, metres weighted by clearance
    time_ms: float  # search + smoothing (+ penalty map); no JIT compilation
    expansions: int
    start_xy: tuple[float, float]  # where the path starts (the snapped point if snapped)
    goal_xy: tuple[float, float]
    start_snapped: bool = False
    goal_snapped: bool = False
    map_version: int = 0
    smoother: str = "los"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> PathFields:
        """The planner's fields of a Path message (status OK), JSON/msgpack friendly."""
        return {
            "status": "OK",
            "message": "",
            "waypoints": [[float(x), float(y)] for x, y in self.waypoints],
            "raw_length_m": float(self.raw_length_m),
            "length_m": float(self.length_m),
            "map_version": int(self.map_version),
            "time_ms": float(self.time_ms),
        }


def error_dict(err: errors.PlanError, map_version: int = 0, time_ms: float = 0.0) -> PathFields:
    """The planner's fields of a Path message for a failed plan."""
    return {
        "status": err.code,
        "message": err.message,
        "waypoints": [],
        "raw_length_m": 0.0,
        "length_m": 0.0,
        "map_version": int(map_version),
        "time_ms": float(time_ms),
    }


@functools.cache
def warm_up() -> None:
    """Compile (or load from the on-disk cache) every compiled function once per process."""
    nav = np.ones((3, 3), np.bool_)
    nav.setflags(write=False)  # GridMap.navigable() hands out read-only arrays
    pen = np.zeros((3, 3))
    astar(nav, pen, 1.0, 0, 0, 2, 2, 0)
    pts = np.array([[0.5, 0.5], [1.5, 1.5], [2.5, 2.5]])
    los_smooth(nav, pen, pts, True, 0.5)
    bad_segments(nav, pen, pts)
    segment_ok(nav, pen, 0.5, 0.5, 2.5, 1.5, np.inf)
    gradient_smooth(pts, 0.5, 0.1, 1e-3, 10)


_PEN_CACHE: OrderedDict[tuple[int, float, float], tuple[np.ndarray, np.ndarray]] = OrderedDict()
_PEN_CACHE_SIZE = 4  # a few map versions x radii; a map's layers are some MB at most
_PEN_LOCK = threading.Lock()


def clearance_cost(nav: np.ndarray, resolution_m: float, range_m: float) -> np.ndarray:
    """`costmap.clearance_penalty`, cached for the last few read-only navigable layers.

    `GridMap.navigable` hands out one read-only array per map and radius, so a map version
    keeps its penalty across plans and a new version (a new GridMap) gets a new one. The entry
    holds the layer itself, so its `id` cannot be reused while cached. Do not write to the
    returned array.
    """
    if nav.flags.writeable:  # may change under us: never cache
        return clearance_penalty(nav, resolution_m, range_m)
    key = (id(nav), float(resolution_m), float(range_m))
    with _PEN_LOCK:
        hit = _PEN_CACHE.get(key)
        if hit is not None and hit[0] is nav:
            _PEN_CACHE.move_to_end(key)
            return hit[1]
    pen = clearance_penalty(nav, resolution_m, range_m)
    with _PEN_LOCK:
        _PEN_CACHE[key] = (nav, pen)
        while len(_PEN_CACHE) > _PEN_CACHE_SIZE:
            _PEN_CACHE.popitem(last=False)
    return pen


def prepare(grid: GridMap, options: PlanOptions | None = None) -> np.ndarray:
    """Compute (and cache) the navigable layer and clearance cost `plan` will use on `grid`,
    so the first plan on a new map version does not pay for them; returns the layer."""
    opts = options or PlanOptions()
    nav = grid.navigable(opts.robot_radius_m)
    if opts.clearance_weight > 0:
        clearance_cost(nav, grid.resolution_m, opts.clearance_range_m)
    return nav


def plan(
    grid: GridMap,
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    options: PlanOptions | None = None,
) -> PlanResult:
    """Plan from start_xy to goal_xy (metres, map frame).

    Raises OutOfMap, StartOccupied, GoalOccupied, NoPath, or SmoothingViolation (gradient
    smoother only); all are `errors.PlanError` with `code` and `message`.
    """
    opts = options or PlanOptions()
    if opts.search == "fast":
        warm_up()
    t0 = time.perf_counter_ns()
    res = grid.resolution_m
    nav = grid.navigable(opts.robot_radius_m)
    s_cell = _cell_of(grid, start_xy, "start")
    g_cell = _cell_of(grid, goal_xy, "goal")
    s_cell, s_snapped = _check_or_snap(grid, nav, start_xy, s_cell, opts, "start")
    g_cell, g_snapped = _check_or_snap(grid, nav, goal_xy, g_cell, opts, "goal")

    if opts.clearance_weight > 0:
        pen = clearance_cost(nav, res, opts.clearance_range_m)
    else:
        pen = np.zeros(nav.shape, np.float64)
    search = astar if opts.search == "fast" else astar_reference
    cells, cost_cells, expansions = search(
        nav,
        pen,
        float(opts.clearance_weight),
        s_cell[0],
        s_cell[1],
        g_cell[0],
        g_cell[1],
        HEURISTICS[opts.heuristic],
    )
    if len(cells) == 0:
        raise errors.NoPath(
            f"no navigable route from ({start_xy[0]:.2f}, {start_xy[1]:.2f}) to "
            f"({goal_xy[0]:.2f}, {goal_xy[1]:.2f}) for robot radius {opts.robot_radius_m} m "
            f"({expansions} cells searched)"
        )

    # path points in cell units: centres, with the exact start and goal unless snapped
    pts = cells.astype(np.float64) + 0.5
    if len(pts) == 1:  # start and goal in one cell: still a segment from one to the other
        pts = np.repeat(pts, 2, axis=0)
    origin = np.asarray(grid.origin_xy_m, np.float64)
    if not s_snapped:
        pts[0] = (np.asarray(start_xy, np.float64) - origin) / res
    if not g_snapped:
        pts[-1] = (np.asarray(goal_xy, np.float64) - origin) / res
    raw_xy = pts * res + origin
    if not s_snapped:
        raw_xy[0] = start_xy  # exactly, not through the round trip to cell units
    if not g_snapped:
        raw_xy[-1] = goal_xy
    result = PlanResult(
        waypoints=raw_xy.tolist(),
        raw_waypoints=raw_xy.tolist(),
        raw_cells=cells,
        raw_length_m=_length(raw_xy),
        length_m=_length(raw_xy),
        cost=float(cost_cells) * res,
        time_ms=0.0,
        expansions=int(expansions),
        start_xy=(float(raw_xy[0, 0]), float(raw_xy[0, 1])),
        goal_xy=(float(raw_xy[-1, 0]), float(raw_xy[-1, 1])),
        start_snapped=s_snapped,
        goal_snapped=g_snapped,
        map_version=int(grid.version),
        smoother=opts.smoother,
    )
    if opts.smoother == "los":
        keep = los_smooth(
            nav,
            pen,
            pts,
            bool(opts.keep_clearance and opts.clearance_weight > 0),
            float(opts.clearance_slack),
        )
        out_xy = raw_xy[keep]
        if opts.turn_radius_m > opts.robot_radius_m and len(keep) > 2:
            turnable = clearance_m(nav, res) >= opts.turn_radius_m - opts.robot_radius_m
            moved = keep_turn_room(nav, pts[keep], turnable, math.ceil(0.5 / res))
            out_xy[1:-1] = moved[1:-1] * res + origin
    elif opts.smoother == "gradient":
        q, sweeps = gradient_smooth(
            raw_xy,
            opts.gradient_data_weight,
            opts.gradient_smooth_weight,
            opts.gradient_tolerance_m,
            int(opts.gradient_max_iterations),
        )
        result.extra["gradient_sweeps"] = int(sweeps)
        q_cells = (q - origin) / res
        bad = bad_segments(nav, pen, q_cells)
        if len(bad):
            result.time_ms = (time.perf_counter_ns() - t0) / 1e6
            raise _violation(nav, q, q_cells, bad, result)
        out_xy = q
    else:
        out_xy = raw_xy
    result.waypoints = out_xy.tolist()
    result.length_m = _length(out_xy)
    result.time_ms = (time.perf_counter_ns() - t0) / 1e6
    return result


def _cell_of(grid: GridMap, xy: tuple[float, float], what: str) -> tuple[int, int]:
    x, y = float(xy[0]), float(xy[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise errors.OutOfMap(f"{what} ({x}, {y}) is not a finite point")
    ix, iy = grid.world_to_cell(x, y)
    if not grid.in_bounds(ix, iy):
        ox, oy = grid.origin_xy_m
        raise errors.OutOfMap(
            f"{what} ({metres(x)}, {metres(y)}) is outside the map, which spans x "
            f"{metres(ox)}...{metres(ox + grid.width_m)} m, y {metres(oy)}..."
            f"{metres(oy + grid.height_m)} m"
        )
    return ix, iy


def metres(v: float) -> str:
    """A coordinate for a message: 2 decimals, or 3 significant digits when huge (1e308 m
    written out in full would be 300 digits)."""
    return f"{v:.2f}" if abs(v) < 1e6 else f"{v:.3g}"


def _check_or_snap(
    grid: GridMap,
    nav: np.ndarray,
    xy: tuple[float, float],
    cell: tuple[int, int],
    opts: PlanOptions,
    what: str,
) -> tuple[tuple[int, int], bool]:
    ix, iy = cell
    if nav[iy, ix]:
        return cell, False
    tolerance = opts.snap_tolerance_m
    if what == "goal" and opts.goal_snap_tolerance_m is not None:
        tolerance = opts.goal_snap_tolerance_m
    snapped = nearest_navigable(grid, nav, xy, tolerance)
    if snapped is not None:
        return snapped, True
    occ = int(grid.occ[iy, ix])
    state = {
        0: "free but within the robot radius of an obstacle",
        100: "occupied",
        -1: "unknown",
    }.get(occ, f"value {occ}")
    within = (
        f"; no navigable cell within {tolerance} m that can be reached without crossing an obstacle"
        if tolerance > 0
        else ""
    )
    cls = errors.StartOccupied if what == "start" else errors.GoalOccupied
    raise cls(
        f"{what} ({xy[0]:.2f}, {xy[1]:.2f}) is in cell ({ix}, {iy}), which is {state} "
        f"(robot radius {opts.robot_radius_m} m){within}"
    )


def nearest_navigable(
    grid: GridMap, nav: np.ndarray, xy: tuple[float, float], tolerance_m: float
) -> tuple[int, int] | None:
    """The navigable cell whose centre is nearest to xy within tolerance_m, among those the
    robot can reach in a straight line without going through an obstacle; else None.

    The straight line may leave the obstacle xy is in (a pose estimate a little inside a wall
    or a box), but once out it may not enter an occupied cell again: a snap never jumps
    through a thin wall into the next room, since the robot has to get to where the path
    starts.
    """
    if tolerance_m <= 0:
        return None
    res = grid.resolution_m
    ix, iy = grid.world_to_cell(xy[0], xy[1])
    tolerance_m = min(tolerance_m, math.hypot(grid.width_m, grid.height_m))  # no farther cell
    r = math.ceil(tolerance_m / res) + 1
    x0, x1 = max(ix - r, 0), min(ix + r + 1, nav.shape[1])
    y0, y1 = max(iy - r, 0), min(iy + r + 1, nav.shape[0])
    if x0 >= x1 or y0 >= y1:
        return None
    cy, cx = np.nonzero(nav[y0:y1, x0:x1])
    cx, cy = cx + x0, cy + y0
    d = np.hypot(
        grid.origin_xy_m[0] + (cx + 0.5) * res - xy[0],
        grid.origin_xy_m[1] + (cy + 0.5) * res - xy[1],
    )
    px = (xy[0] - grid.origin_xy_m[0]) / res
    py = (xy[1] - grid.origin_xy_m[1]) / res
    # a point walled in would try every cell of the map: the nearest few are enough to find
    # the way out of the obstacle it is in
    for k in np.argsort(d, kind="stable")[:SNAP_CANDIDATES]:
        if d[k] > tolerance_m:
            break
        if _reachable(grid, px, py, int(cx[k]), int(cy[k])):
            return int(cx[k]), int(cy[k])
    return None


def _reachable(grid: GridMap, px: float, py: float, cx: int, cy: int) -> bool:
    """Straight from point (px, py) (cell units) to the centre of cell (cx, cy) without
    entering an occupied cell after leaving the obstacle the point starts in."""
    out = False
    for ix, iy in touched_cells(px, py, cx + 0.5, cy + 0.5):
        if not grid.in_bounds(ix, iy):
            return False
        occupied = grid.occ[iy, ix] == OCCUPIED
        if occupied and out:
            return False
        out = out or not occupied
    return True


def _length(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def _violation(
    nav: np.ndarray, q_xy: np.ndarray, q_cells: np.ndarray, bad: np.ndarray, raw: PlanResult
) -> errors.SmoothingViolation:
    cells: list[tuple[int, int]] = []
    for i in bad:
        for ix, iy in touched_cells(*q_cells[i], *q_cells[i + 1]):
            inside = 0 <= iy < nav.shape[0] and 0 <= ix < nav.shape[1]
            if (not inside or not nav[iy, ix]) and (ix, iy) not in cells:
                cells.append((ix, iy))
    x, y = q_xy[bad[0]]
    return errors.SmoothingViolation(
        f"gradient-descent smoothing moved {len(bad)} of {len(q_xy) - 1} segments onto "
        f"{len(cells)} non-navigable cells, first near ({x:.2f}, {y:.2f}); use the "
        "line-of-sight smoother",
        cells,
        q_xy.tolist(),
        raw,
    )
