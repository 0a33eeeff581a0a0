"""Planner properties over seeded random maps, its error codes, and a real office map."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap, load_map_server
from services.planner import (
    GoalOccupied,
    NoPath,
    OutOfMap,
    PlanOptions,
    SmoothingViolation,
    StartOccupied,
    plan,
)
from services.planner.anyangle import theta_star
from services.planner.astar import EUCLIDEAN, OCTILE, astar
from services.planner.costmap import clearance_m, clearance_penalty
from services.planner.lineofsight import segment_ok, touched_cells
from services.planner.planner import nearest_navigable
from services.planner.reference import astar_reference, dijkstra_costs
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"
SQRT2 = math.sqrt(2.0)

PROPERTY = settings(derandomize=True, max_examples=60, deadline=None, database=None)


# ---------------------------------------------------------------- helpers


def random_map(seed: int) -> GridMap:
    """A seeded indoor-like grid: walls with gaps, boxes, unknown blobs, 0.1 m cells."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(12, 40)), int(rng.integers(12, 40))
    occ = np.zeros((h, w), np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    for _ in range(int(rng.integers(0, 4))):  # walls with a door or two
        if rng.random() < 0.5:
            x = int(rng.integers(2, w - 2))
            occ[:, x] = OCCUPIED
            for _ in range(int(rng.integers(0, 3))):
                y = int(rng.integers(1, h - 4))
                occ[y : y + int(rng.integers(2, 5)), x] = FREE
        else:
            y = int(rng.integers(2, h - 2))
            occ[y, :] = OCCUPIED
            for _ in range(int(rng.integers(0, 3))):
                x = int(rng.integers(1, w - 4))
                occ[y, x : x + int(rng.integers(2, 5))] = FREE
    for _ in range(int(rng.integers(0, 12))):  # boxes and unknown patches
        y, x = int(rng.integers(0, h)), int(rng.integers(0, w))
        dy, dx = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        occ[y : y + dy, x : x + dx] = OCCUPIED if rng.random() < 0.7 else UNKNOWN
    origin = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)))
    return GridMap(occ, 0.1, origin)


def random_point_in(grid: GridMap, nav: np.ndarray, rng: np.random.Generator) -> tuple:
    cy, cx = np.nonzero(nav)
    k = int(rng.integers(len(cx)))
    fx, fy = rng.uniform(0.05, 0.95, 2)
    return (
        grid.origin_xy_m[0] + (cx[k] + fx) * grid.resolution_m,
        grid.origin_xy_m[1] + (cy[k] + fy) * grid.resolution_m,
    )


def oracle_touched(p: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> set[tuple[int, int]]:
    """Cells whose closed square meets segment p-q (cell units), by clipping the segment
    against each square of the bounding box (Liang-Barsky): independent of the planner's walk."""
    out = set()
    for ix in range(math.floor(min(p[0], q[0])) - 1, math.floor(max(p[0], q[0])) + 2):
        for iy in range(math.floor(min(p[1], q[1])) - 1, math.floor(max(p[1], q[1])) + 2):
            t0, t1 = 0.0, 1.0
            d = q - p
            ok = True
            for axis, lo, hi in ((0, ix - tol, ix + 1 + tol), (1, iy - tol, iy + 1 + tol)):
                if abs(d[axis]) < 1e-15:
                    if not lo <= p[axis] <= hi:
                        ok = False
                    continue
                a, b = (lo - p[axis]) / d[axis], (hi - p[axis]) / d[axis]
                t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
            if ok and t0 <= t1:
                out.add((ix, iy))
    return out


def cells_of_path(grid: GridMap, waypoints: list) -> set[tuple[int, int]]:
    c = (np.asarray(waypoints) - np.asarray(grid.origin_xy_m)) / grid.resolution_m
    cells: set[tuple[int, int]] = set()
    for a, b in itertools.pairwise(c):
        cells |= oracle_touched(a, b)
    return cells


def assert_navigable(nav: np.ndarray, cells: set) -> None:
    h, w = nav.shape
    bad = [(ix, iy) for ix, iy in cells if not (0 <= ix < w and 0 <= iy < h and nav[iy, ix])]
    assert not bad, f"path touches non-navigable cells {bad[:5]}"


def step_length(cells: np.ndarray) -> float:
    d = np.abs(np.diff(cells, axis=0))
    assert np.all(d.max(axis=1) == 1), "consecutive cells must be 8-neighbours"
    return float(np.where(d.sum(axis=1) == 2, SQRT2, 1.0).sum())


def is_subsequence(sub: list, full: list) -> bool:
    it = iter(map(tuple, full))
    return all(any(p == q for q in it) for p in map(tuple, sub))


# ---------------------------------------------------------------- search


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    radius_i=st.integers(0, 2),
    weight_i=st.integers(0, 2),
    heuristic=st.sampled_from(["octile", "euclidean"]),
)
def test_paths_on_random_maps(seed: int, radius_i: int, weight_i: int, heuristic: str) -> None:
    grid = random_map(seed)
    rng = np.random.default_rng(seed + 1)
    radius = (0.0, 0.05, 0.1)[radius_i]
    weight = (0.0, 0.7, 3.0)[weight_i]
    opts = PlanOptions(robot_radius_m=radius, clearance_weight=weight, heuristic=heuristic)
    nav = grid.navigable(radius)
    if nav.sum() < 2:
        return
    start, goal = random_point_in(grid, nav, rng), random_point_in(grid, nav, rng)
    s = grid.world_to_cell(*start)
    g = grid.world_to_cell(*goal)
    pen = clearance_penalty(nav, grid.resolution_m, opts.clearance_range_m)
    best = dijkstra_costs(nav, pen, weight, s[0], s[1])[g[1], g[0]]
    if not np.isfinite(best):
        with pytest.raises(NoPath) as e:
            plan(grid, start, goal, opts)
        assert e.value.code == "NO_PATH" and "no navigable route" in e.value.message
        return
    r = plan(grid, start, goal, opts)
    # raw path: start cell to goal cell through navigable cells, no corner cutting, optimal
    assert tuple(r.raw_cells[0]) == s and tuple(r.raw_cells[-1]) == g
    assert all(nav[iy, ix] for ix, iy in r.raw_cells)
    for a, b in itertools.pairwise(r.raw_cells):
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 2:
            assert nav[a[1], b[0]] and nav[b[1], a[0]], "diagonal step cuts a blocked corner"
    assert r.cost == pytest.approx(best * grid.resolution_m, rel=1e-9)
    if weight == 0:
        assert step_length(r.raw_cells) == pytest.approx(best, rel=1e-9)
    # smoothed path: exact ends, only search points kept, never longer, touches only nav cells
    assert tuple(r.waypoints[0]) == tuple(start) and tuple(r.waypoints[-1]) == tuple(goal)
    assert is_subsequence(r.waypoints, r.raw_waypoints)
    assert r.length_m <= r.raw_length_m + 1e-9
    assert r.length_m >= math.dist(start, goal) - 1e-9
    assert_navigable(nav, cells_of_path(grid, r.waypoints))
    assert_navigable(nav, cells_of_path(grid, r.raw_waypoints))
    if weight > 0:  # keep_clearance: no shortcut much closer to walls than what it replaces
        raw = [tuple(p) for p in r.raw_waypoints]
        idx = [raw.index(tuple(p)) for p in r.waypoints[:-1]] + [len(raw) - 1]
        raw_pen = [pen[iy, ix] for ix, iy in r.raw_cells]
        if len(raw_pen) == 1:
            raw_pen *= 2
        for i, j, a, b in zip(idx[:-1], idx[1:], r.waypoints[:-1], r.waypoints[1:], strict=True):
            seg = cells_of_path(grid, [a, b])
            worst = max(pen[iy, ix] for ix, iy in seg)
            assert worst <= max(raw_pen[i : j + 1]) + opts.clearance_slack + 1e-9


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    weight=st.sampled_from([0.0, 1.5]),
    kind=st.sampled_from([OCTILE, EUCLIDEAN]),
)
def test_fast_search_agrees_with_reference(seed: int, weight: float, kind: int) -> None:
    grid = random_map(seed)
    nav = np.ascontiguousarray(grid.navigable(0.0))
    pen = clearance_penalty(nav, grid.resolution_m, 0.5)
    rng = np.random.default_rng(seed)
    cy, cx = np.nonzero(nav)
    i, j = rng.integers(len(cx), size=2)
    fast = astar(nav, pen, weight, cx[i], cy[i], cx[j], cy[j], kind)
    ref = astar_reference(nav, pen, weight, int(cx[i]), int(cy[i]), int(cx[j]), int(cy[j]), kind)
    if math.isinf(ref[1]):
        assert math.isinf(fast[1]) and len(fast[0]) == 0
        assert fast[2] == ref[2]  # both searched the whole component
    else:
        assert fast[1] == pytest.approx(ref[1], rel=1e-12)
        assert tuple(fast[0][0]) == tuple(ref[0][0]) and tuple(fast[0][-1]) == tuple(ref[0][-1])


def test_octile_expands_fewer_cells_than_euclidean_for_the_same_optimum() -> None:
    grid = GridMap(np.zeros((60, 80), np.int8), 0.1)
    grid.occ[10:50, 40] = OCCUPIED
    a = plan(grid, (0.55, 3.05), (7.55, 3.05), PlanOptions(heuristic="octile"))
    b = plan(grid, (0.55, 3.05), (7.55, 3.05), PlanOptions(heuristic="euclidean"))
    assert a.cost == pytest.approx(b.cost, rel=1e-12)
    assert a.expansions < b.expansions


def test_clearance_weight_keeps_path_off_walls_and_zero_is_shortest() -> None:
    # a 3 m wide hall with a pillar on the straight line: the shortest path hugs the pillar
    occ = np.zeros((30, 100), np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    occ[13:17, 48:52] = OCCUPIED
    grid = GridMap(occ, 0.1)
    start, goal = (1.05, 1.45), (8.95, 1.45)
    shortest = plan(grid, start, goal, PlanOptions(clearance_weight=0.0, smoother="none"))
    careful = plan(grid, start, goal, PlanOptions(clearance_weight=2.0, smoother="none"))
    assert shortest.cost == pytest.approx(shortest.raw_length_m, rel=1e-9)
    assert careful.raw_length_m > shortest.raw_length_m
    nav = grid.navigable(0.2)
    clear = clearance_m(nav, grid.resolution_m)

    def min_clearance(r):
        return min(clear[iy, ix] for ix, iy in r.raw_cells[5:-5])

    assert min_clearance(careful) >= min_clearance(shortest) + 0.2
    # smoothing with keep_clearance gives away at most part of it
    smoothed = plan(grid, start, goal, PlanOptions(clearance_weight=2.0))
    cells = cells_of_path(grid, smoothed.waypoints)
    assert min(clear[iy, ix] for ix, iy in cells if abs(ix - 50) <= 2) > 0.05


# ---------------------------------------------------------------- line of sight


@settings(derandomize=True, max_examples=300, deadline=None, database=None)
@given(st.lists(st.floats(0.0, 12.0), min_size=4, max_size=4), st.booleans())
def test_segment_walk_is_the_supercover(c: list[float], centres: bool) -> None:
    p, q = np.array(c[:2]), np.array(c[2:])
    if centres:  # centre to centre: the grid's own diagonals pass exactly through corners
        p, q = np.floor(p) + 0.5, np.floor(q) + 0.5
    else:  # an end point on a grid line belongs to one cell (floor), not to both: keep off them
        p, q = (np.floor(v) + np.clip(v - np.floor(v), 1e-3, 1 - 1e-3) for v in (p, q))
    walked = set(touched_cells(*p, *q))
    assert oracle_touched(p, q, tol=1e-9) <= walked <= oracle_touched(p, q, tol=1e-6)
    # and the compiled check agrees with the cells: blocking any touched cell blocks the segment
    nav = np.ones((16, 16), np.bool_)
    pen = np.zeros((16, 16))
    assert segment_ok(nav, pen, p[0], p[1], q[0], q[1], np.inf)
    for ix, iy in sorted(walked)[:: max(1, len(walked) // 4)]:
        nav[iy, ix] = False
        assert not segment_ok(nav, pen, p[0], p[1], q[0], q[1], np.inf)
        nav[iy, ix] = True


def test_diagonal_between_two_blocked_cells_is_not_line_of_sight() -> None:
    nav = np.ones((4, 4), np.bool_)
    nav[1, 2] = nav[2, 1] = False  # the two cells beside the corner (2, 2)
    pen = np.zeros((4, 4))
    assert not segment_ok(nav, pen, 1.5, 1.5, 2.5, 2.5, np.inf)
    nav[2, 1] = True
    assert not segment_ok(nav, pen, 1.5, 1.5, 2.5, 2.5, np.inf)
    nav[1, 2] = True
    assert segment_ok(nav, pen, 1.5, 1.5, 2.5, 2.5, np.inf)


def test_line_of_sight_turns_a_staircase_into_straight_segments() -> None:
    occ = np.zeros((30, 30), np.int8)
    occ[0:20, 15] = OCCUPIED  # one wall to go around
    grid = GridMap(occ, 0.1)
    r = plan(
        grid, (0.55, 0.55), (2.95, 0.55), PlanOptions(clearance_weight=0.0, robot_radius_m=0.0)
    )
    assert len(r.waypoints) == 4  # start, past each side of the wall's end, goal
    assert len(r.raw_waypoints) > 30
    assert r.length_m < r.raw_length_m


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1))
def test_theta_star_yardstick_is_valid_and_no_longer_than_the_grid_path(seed: int) -> None:
    grid = random_map(seed)
    nav = np.ascontiguousarray(grid.navigable(0.0))
    rng = np.random.default_rng(seed)
    cy, cx = np.nonzero(nav)
    i, j = rng.integers(len(cx), size=2)
    cells, length, _ = theta_star(nav, cx[i], cy[i], cx[j], cy[j])
    grid_cost = astar(nav, np.zeros(nav.shape), 0.0, cx[i], cy[i], cx[j], cy[j], OCTILE)[1]
    if math.isinf(grid_cost):
        assert math.isinf(length)
        return
    pts = cells + 0.5
    assert tuple(cells[0]) == (cx[i], cy[i]) and tuple(cells[-1]) == (cx[j], cy[j])
    for a, b in itertools.pairwise(pts):
        assert_navigable(nav, oracle_touched(a, b))
    assert length == pytest.approx(float(np.hypot(*np.diff(pts, axis=0).T).sum()))
    assert math.dist(pts[0], pts[-1]) - 1e-9 <= length <= grid_cost + 1e-9


# ---------------------------------------------------------------- gradient smoother


def test_gradient_smoother_is_checked_against_the_map() -> None:
    # a tight right-angle corridor: pulling the corner in cuts through the wall
    occ = np.full((40, 40), OCCUPIED, np.int8)
    occ[2:6, 2:36] = FREE  # along x
    occ[2:36, 32:36] = FREE  # then up
    grid = GridMap(occ, 0.1)
    opts = PlanOptions(
        robot_radius_m=0.0,
        clearance_weight=0.0,
        smoother="gradient",
        gradient_data_weight=0.02,
        gradient_smooth_weight=0.45,
    )
    with pytest.raises(SmoothingViolation) as e:
        plan(grid, (0.25, 0.35), (3.35, 3.45), opts)
    err = e.value
    assert err.code == "SMOOTHING_VIOLATION" and "non-navigable" in err.message
    nav = grid.navigable(0.0)
    assert err.bad_cells and all(not nav[iy, ix] for ix, iy in err.bad_cells)
    assert set(err.bad_cells) <= cells_of_path(grid, err.rejected_xy)
    assert_navigable(nav, cells_of_path(grid, err.raw.raw_waypoints))
    # the thesis' weights on a wide corridor stay inside, and the curve is checked
    ok = plan(
        grid, (0.25, 0.35), (3.35, 3.45), PlanOptions(robot_radius_m=0.0, smoother="gradient")
    )
    assert_navigable(nav, cells_of_path(grid, ok.waypoints))
    assert ok.length_m <= ok.raw_length_m
    assert ok.extra["gradient_sweeps"] > 1


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1))
def test_gradient_result_is_valid_or_reported(seed: int) -> None:
    grid = random_map(seed)
    nav = grid.navigable(0.0)
    rng = np.random.default_rng(seed)
    start, goal = random_point_in(grid, nav, rng), random_point_in(grid, nav, rng)
    opts = PlanOptions(robot_radius_m=0.0, smoother="gradient")
    try:
        r = plan(grid, start, goal, opts)
    except NoPath:
        return
    except SmoothingViolation as e:
        assert e.bad_cells
        assert all(
            not (0 <= iy < nav.shape[0] and 0 <= ix < nav.shape[1]) or not nav[iy, ix]
            for ix, iy in e.bad_cells
        )
        return
    assert_navigable(nav, cells_of_path(grid, r.waypoints))
    assert tuple(r.waypoints[0]) == tuple(start) and tuple(r.waypoints[-1]) == tuple(goal)


# ---------------------------------------------------------------- errors


def _rooms() -> GridMap:
    """Two closed rooms side by side (0.1 m cells), a box in the left one, unknown outside."""
    occ = np.full((30, 60), UNKNOWN, np.int8)
    occ[0:30, 0:60] = OCCUPIED
    occ[1:29, 1:29] = FREE
    occ[1:29, 31:59] = FREE
    occ[12:16, 12:16] = OCCUPIED
    occ[1:3, 40:44] = UNKNOWN
    return GridMap(occ, 0.1, (-1.0, -2.0))


def test_error_codes_each_for_its_case() -> None:
    g = _rooms()
    o = PlanOptions(robot_radius_m=0.1)
    left, right = (-0.4, 0.4), (3.5, 0.4)
    with pytest.raises(OutOfMap, match=r"start .* outside the map"):
        plan(g, (-1.05, 0.0), left, o)
    with pytest.raises(OutOfMap, match=r"goal .* outside the map") as e:
        plan(g, left, (9.0, 0.0), o)
    assert e.value.code == "OUT_OF_MAP"
    with pytest.raises(OutOfMap, match="not a finite point"):
        plan(g, left, (math.nan, 0.0), o)
    with pytest.raises(StartOccupied, match="occupied") as e2:
        plan(g, (0.35, -0.65), left, o)  # inside the box
    assert e2.value.code == "START_OCCUPIED"
    with pytest.raises(StartOccupied, match="within the robot radius"):
        plan(g, (0.15, -0.65), left, o)  # free, but next to the box
    with pytest.raises(GoalOccupied, match="unknown") as e3:
        plan(g, left, (3.15, -1.75), o)  # the unknown patch in the right room
    assert e3.value.code == "GOAL_OCCUPIED"
    with pytest.raises(NoPath, match="no navigable route") as e4:
        plan(g, left, right, o)
    assert e4.value.code == "NO_PATH"
    assert str(e4.value).startswith("NO_PATH: ")


def test_snapping_moves_a_blocked_start_or_goal_within_tolerance_only() -> None:
    g = _rooms()
    nav = g.navigable(0.1)
    start, goal = (0.35, -0.65), (0.5, 0.5)  # start inside the 0.4 m box
    with pytest.raises(StartOccupied, match=r"no navigable cell within 0\.2 m"):
        plan(g, start, goal, PlanOptions(robot_radius_m=0.1, snap_tolerance_m=0.2))
    r = plan(g, start, goal, PlanOptions(robot_radius_m=0.1, snap_tolerance_m=0.5))
    assert r.start_snapped and not r.goal_snapped
    assert math.dist(r.start_xy, start) <= 0.5
    ix, iy = g.world_to_cell(*r.start_xy)
    assert nav[iy, ix] and tuple(r.waypoints[0]) == r.start_xy
    assert tuple(r.waypoints[-1]) == goal
    assert_navigable(nav, cells_of_path(g, r.waypoints))
    # the goal likewise, and the snap goes to the nearest navigable cell
    r2 = plan(g, goal, start, PlanOptions(robot_radius_m=0.1, snap_tolerance_m=0.5))
    assert r2.goal_snapped
    assert math.dist(r2.goal_xy, start) == pytest.approx(math.dist(r.start_xy, start))
    # a separate tolerance for the goal (a Goal's own tolerance_m)
    with pytest.raises(GoalOccupied, match=r"within 0\.1 m"):
        plan(
            g,
            goal,
            start,
            PlanOptions(robot_radius_m=0.1, snap_tolerance_m=0.5, goal_snap_tolerance_m=0.1),
        )
    r3 = plan(g, goal, start, PlanOptions(robot_radius_m=0.1, goal_snap_tolerance_m=0.5))
    assert r3.goal_xy == r2.goal_xy
    with pytest.raises(StartOccupied):
        plan(g, start, goal, PlanOptions(robot_radius_m=0.1, goal_snap_tolerance_m=0.5))


def test_snapping_never_jumps_through_a_wall() -> None:
    # a 0.3 m niche (too narrow to be navigable) beside a one-cell wall with a room behind it
    occ = np.full((30, 40), OCCUPIED, np.int8)
    occ[11:29, 1:20] = FREE  # west room
    occ[1:11, 17:20] = FREE  # the niche going south from it
    occ[1:29, 21:39] = FREE  # east room, behind the wall at column 20
    grid = GridMap(occ, 0.1)
    nav = grid.navigable(0.2)
    start, goal = (1.95, 0.25), (1.0, 2.0)  # deep in the niche; goal in the west room
    cy, cx = np.nonzero(nav)
    d = np.hypot((cx + 0.5) * 0.1 - start[0], (cy + 0.5) * 0.1 - start[1])
    assert cx[np.argmin(d)] > 20 and d.min() < 0.5  # the nearest is behind the wall
    west = nearest_navigable(grid, nav, start, 2.0)
    assert west is not None and west[0] < 20
    with pytest.raises(StartOccupied, match="without crossing an obstacle"):
        plan(grid, start, goal, PlanOptions(snap_tolerance_m=0.5))
    r = plan(grid, start, goal, PlanOptions(snap_tolerance_m=1.5))
    assert r.start_snapped and r.start_xy[0] < 2.0
    free = grid.occ != OCCUPIED
    assert_navigable(free, oracle_touched(np.array(start) / 0.1, np.array(r.start_xy) / 0.1))


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), tolerance=st.sampled_from([0.15, 0.4, 1.0]))
def test_snapping_takes_the_nearest_cell_reachable_in_a_straight_line(
    seed: int, tolerance: float
) -> None:
    grid = random_map(seed)
    nav = grid.navigable(0.1)
    rng = np.random.default_rng(seed)
    cy, cx = np.nonzero(~nav)
    k = int(rng.integers(len(cx)))
    res = grid.resolution_m
    p = np.array([cx[k] + rng.uniform(0.05, 0.95), cy[k] + rng.uniform(0.05, 0.95)])
    start = (grid.origin_xy_m[0] + p[0] * res, grid.origin_xy_m[1] + p[1] * res)

    def blocked_on_the_way(c: tuple) -> bool:  # any occupied cell but the first
        cells = oracle_touched(p, np.array(c) + 0.5, tol=1e-6) - {(cx[k], cy[k])}
        return any(not grid.in_bounds(ix, iy) or grid.occ[iy, ix] == OCCUPIED for ix, iy in cells)

    ny, nx = np.nonzero(nav)
    dist = np.hypot(nx + 0.5 - p[0], ny + 0.5 - p[1]) * res
    snapped = nearest_navigable(grid, nav, start, tolerance)
    if snapped is None:
        assert all(
            blocked_on_the_way((x, y))
            for x, y, d in zip(nx, ny, dist, strict=True)
            if d <= tolerance
        )
        with pytest.raises(StartOccupied):
            plan(grid, start, start, PlanOptions(robot_radius_m=0.1, snap_tolerance_m=tolerance))
        return
    sx, sy = snapped
    d_snap = math.dist(start, grid.cell_to_world(sx, sy))
    assert nav[sy, sx] and d_snap <= tolerance + 1e-12
    walked = [
        grid.occ[iy, ix] == OCCUPIED for ix, iy in touched_cells(p[0], p[1], sx + 0.5, sy + 0.5)
    ]
    first_out = walked.index(False) if False in walked else len(walked)
    assert not any(walked[first_out:]), "re-entered an obstacle on the way to the snapped cell"
    assert all(
        blocked_on_the_way((x, y))
        for x, y, d in zip(nx, ny, dist, strict=True)
        if d < d_snap - 1e-9
    ), "a nearer cell was reachable"


def test_bad_options_name_the_field() -> None:
    with pytest.raises(ValueError, match="heuristic"):
        PlanOptions(heuristic="manhattan")
    with pytest.raises(ValueError, match="robot_radius_m"):
        PlanOptions(robot_radius_m=-1)
    with pytest.raises(ValueError, match="smoother"):
        PlanOptions(smoother="spline")


def test_start_and_goal_in_the_same_cell() -> None:
    g = _rooms()
    r = plan(g, (0.52, 0.51), (0.57, 0.58), PlanOptions(robot_radius_m=0.1))
    assert r.waypoints == [[0.52, 0.51], [0.57, 0.58]]
    assert r.length_m == pytest.approx(math.dist((0.52, 0.51), (0.57, 0.58)))


# ---------------------------------------------------------------- a real office map


# two corridor ends of the Willow Garage map (metres; 0.1 m cells, origin 0, 0)
WILLOW_WEST_END = (4.95, 19.95)
WILLOW_SOUTH_END = (27.15, 1.15)
WILLOW_NORTH_WEST_END = (15.45, 55.45)


@pytest.mark.parametrize("smoother", ["los", "none"])
def test_willow_corridor_ends_without_crossing_grey_or_black(smoother: str) -> None:
    grid = load_map_server(WILLOW)
    assert grid.shape == (608, 566)
    opts = PlanOptions(smoother=smoother)
    for a, b in ((WILLOW_WEST_END, WILLOW_SOUTH_END), (WILLOW_NORTH_WEST_END, WILLOW_SOUTH_END)):
        r = plan(grid, a, b, opts)
        cells = cells_of_path(grid, r.waypoints)
        assert all(grid.occ[iy, ix] == FREE for ix, iy in cells), "crossed an unknown/wall"
        assert_navigable(grid.navigable(opts.robot_radius_m), cells)
        assert r.length_m > math.dist(a, b)
        assert r.length_m <= r.raw_length_m
    assert len(r.waypoints) < len(r.raw_waypoints) / 10 or smoother == "none"


def test_turning_points_keep_room_for_the_footprint_corners():
    """An L-shaped corridor: with a turn radius the corner waypoint moves to where the robot
    can turn in place, and every interior waypoint has that much clearance."""
    from services.planner.costmap import clearance_m

    occ = np.full((60, 60), OCCUPIED, np.int8)
    occ[5:15, 5:55] = FREE  # a 0.5 m wide corridor east-west (0.05 m cells)
    occ[5:55, 45:55] = FREE  # and one north-south at its east end
    grid = GridMap(occ, 0.05)
    start, goal = (0.5, 0.5), (2.5, 2.5)
    loose = plan(grid, start, goal, PlanOptions(robot_radius_m=0.1, clearance_weight=0.0))
    tight = plan(
        grid, start, goal, PlanOptions(robot_radius_m=0.1, clearance_weight=0.0, turn_radius_m=0.2)
    )
    clear = clearance_m(grid.navigable(0.1), 0.05) + 0.1

    def room(wp):
        ix, iy = grid.world_to_cell(*wp)
        return clear[iy, ix]

    assert min(room(w) for w in loose.waypoints[1:-1]) < 0.2  # the thesis' corner hugs the wall
    assert all(room(w) >= 0.2 - 1e-6 for w in tight.waypoints[1:-1])
    assert tight.waypoints[0] == list(start) and tight.waypoints[-1] == list(goal)
