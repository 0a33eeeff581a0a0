"""Planner speed and path quality, side by side with the thesis, the plain Python A* baseline and
an any-angle (Theta*) yardstick.

Run: .venv/bin/python -m tests.bench.bench_planner
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from common.gridmap import FREE, OCCUPIED, GridMap, load_map_server
from common.paths import ROOT
from services.planner import PlanOptions, SmoothingViolation, plan, warm_up
from services.planner.anyangle import theta_star
from services.planner.planner import nearest_navigable
from services.planner.reference import dijkstra_costs
from tests.bench.report import record, section
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"
THESIS_S = {3: 4.0, 6: 10.0, 10: 18.0}  # thesis table 4-2: path length (m) -> planning time (s)
REPEATS = 15


def indoor_map(resolution_m: float) -> tuple[GridMap, float, str]:
    """(grid, planner robot radius, description) for the ~80 m² site.

    The default world's ground truth (already eroded by the robot radius, so the planner adds
    none) when the simulator's world module is there, else a synthetic plan of the same size.
    """
    try:
        from services.sim.world import ground_truth_map, load_world

        world = load_world(ROOT / "worlds" / "default.yaml")
        return ground_truth_map(world, resolution_m), 0.0, "worlds/default.yaml ground truth"
    except (ImportError, OSError, ValueError):  # no simulator world (yet), or not readable
        return synthetic_office(resolution_m), 0.27, "synthetic 12 x 6.6 m rooms + corridor"


def synthetic_office(resolution_m: float) -> GridMap:
    """12 x 6.6 m: a 1.6 m corridor along the south wall, three rooms north of it with doors,
    a door between two rooms, some furniture."""
    w, h = math.ceil(12.0 / resolution_m), math.ceil(6.6 / resolution_m)
    occ = np.zeros((h, w), np.int8)

    def box(x0: float, y0: float, x1: float, y1: float, value: int = OCCUPIED) -> None:
        occ[
            int(y0 / resolution_m) : max(int(y0 / resolution_m) + 1, int(y1 / resolution_m)),
            int(x0 / resolution_m) : max(int(x0 / resolution_m) + 1, int(x1 / resolution_m)),
        ] = value

    box(0, 0, 12, 0.15)
    box(0, 6.45, 12, 6.6)
    box(0, 0, 0.15, 6.6)
    box(11.85, 0, 12, 6.6)
    box(0, 1.6, 12, 1.7)
    for x in (4.0, 8.0):
        box(x, 1.6, x + 0.1, 6.6)
    for x in (2.0, 6.0, 10.0):
        box(x - 0.45, 1.6, x + 0.45, 1.7, FREE)
    box(4.0, 4.4, 4.1, 5.2, FREE)
    box(1.2, 3.95, 2.8, 4.85)  # table
    box(0.2, 5.2, 0.7, 6.4)  # cabinet
    box(5.0, 3.0, 7.0, 3.8)  # desks
    box(9.0, 4.5, 11.0, 5.3)
    return GridMap(occ, resolution_m)


def median_ms(fn, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def goals_by_length(
    grid: GridMap, nav: np.ndarray, start: tuple[int, int], lengths_m: list[float]
) -> dict[float, tuple[int, int]]:
    """For each length, a cell whose shortest 8-connected path from start is that long (within
    a cell), choosing the one nearest to the start as the crow flies: the most winding query,
    so the search cannot just run straight at the goal."""
    dist_m = dijkstra_costs(nav, np.zeros(nav.shape), 0.0, *start) * grid.resolution_m
    iy, ix = np.indices(nav.shape)
    crow_m = np.hypot(ix - start[0], iy - start[1]) * grid.resolution_m
    out = {}
    for length in lengths_m:
        near = np.isfinite(dist_m) & (np.abs(dist_m - length) <= grid.resolution_m)
        score = np.where(near, crow_m, np.inf)
        gy, gx = np.unravel_index(int(np.argmin(score)), score.shape)
        out[length] = (int(gx), int(gy))
    return out


def bench_indoor() -> None:
    for res in (0.15, 0.05):
        grid, radius, what = indoor_map(res)
        nav = grid.navigable(radius)
        section(
            f"planner, ~80 m² indoor map at {res * 100:.0f} cm cells ({what}, "
            f"{grid.shape[1]} x {grid.shape[0]} cells, {nav.sum() * res * res:.0f} m² "
            "navigable)"
        )
        s = nearest_navigable(grid, nav, (3.0, 3.0), 2.0)  # in the west room
        assert s is not None
        start = grid.cell_to_world(*s)
        for length, g in goals_by_length(grid, nav, s, [3.0, 6.0, 10.0]).items():
            goal = grid.cell_to_world(*g)
            thesis_s = THESIS_S[int(length)]
            ours = PlanOptions(robot_radius_m=radius)
            thesislike = PlanOptions(
                robot_radius_m=radius, clearance_weight=0.0, heuristic="euclidean"
            )
            slow = PlanOptions(robot_radius_m=radius, search="reference")
            r = plan(grid, start, goal, ours)
            t_ours = median_ms(lambda m=grid, a=start, b=goal, o=ours: plan(m, a, b, o))
            t_thesislike = median_ms(lambda m=grid, a=start, b=goal, o=thesislike: plan(m, a, b, o))
            t_ref = median_ms(lambda m=grid, a=start, b=goal, o=slow: plan(m, a, b, o), 3)
            tag = f"planner indoor {res * 100:.0f}cm {length:.0f}m"
            record(
                f"{tag} path length",
                r.raw_length_m,
                "m",
                f"asked {length:.0f} m (thesis table 4-2 row); smoothed {r.length_m:.2f} m, "
                f"{len(r.waypoints) - 1} segments; start-goal {math.dist(start, goal):.1f} m "
                "apart",
            )
            record(
                f"{tag} plan+smooth",
                t_ours,
                "ms",
                f"thesis {thesis_s:.0f} s -> {thesis_s * 1e3 / t_ours:.0f}x faster",
            )
            record(
                f"{tag} thesis-like (euclidean, no clearance)",
                t_thesislike,
                "ms",
                f"thesis {thesis_s:.0f} s",
            )
            record(
                f"{tag} vs plain Python A*",
                t_ref / t_ours,
                "x",
                f"plain Python A* {t_ref:.1f} ms on the same query",
            )
            if res == 0.05 and length == 10.0:
                record(f"{tag} target", t_ours, "ms", "target <= 10 ms median")


# corridor ends of the Willow Garage map (metres); the longest path between two of them is timed
WILLOW_ENDS = {
    "west": (4.95, 19.95),
    "north-west": (15.45, 55.45),
    "north-east": (54.95, 43.75),
    "south": (27.15, 1.15),
}


def willow_longest(grid: GridMap, opts: PlanOptions) -> tuple[str, str]:
    """The pair of corridor ends with the longest path between them."""
    names = list(WILLOW_ENDS)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    return max(
        pairs, key=lambda p: plan(grid, WILLOW_ENDS[p[0]], WILLOW_ENDS[p[1]], opts).raw_length_m
    )


def bench_willow() -> None:
    grid = load_map_server(WILLOW)
    opts = PlanOptions()
    nav = grid.navigable(opts.robot_radius_m)
    end_a, end_b = willow_longest(grid, opts)
    start, goal = WILLOW_ENDS[end_a], WILLOW_ENDS[end_b]
    a, b = grid.world_to_cell(*start), grid.world_to_cell(*goal)
    section(
        f"planner, Willow Garage office map ({grid.shape[1]} x {grid.shape[0]} cells of "
        f"0.10 m), longest corridor-to-corridor path: {end_a} end ({start[0]:.2f}, "
        f"{start[1]:.2f}) -> {end_b} end ({goal[0]:.2f}, {goal[1]:.2f})"
    )
    # Theta* joins cell centres; the plans below start and end off-centre, at most a cell away
    tt_m = theta_star(nav, *a, *b)[1] * grid.resolution_m
    for name, o in (("default", opts), ("no clearance", PlanOptions(clearance_weight=0.0))):
        r = plan(grid, start, goal, o)
        t = median_ms(lambda o=o: plan(grid, start, goal, o))
        tag = f"planner willow longest {name}"
        record(f"{tag} plan+smooth", t, "ms", f"target <= 50 ms; {r.expansions} cells expanded")
        record(f"{tag} raw length", r.raw_length_m, "m", f"Theta* any-angle {tt_m:.2f} m")
        record(
            f"{tag} smoothed length",
            r.length_m,
            "m",
            f"Theta* {tt_m:.2f} m (+{(r.length_m / tt_m - 1) * 100:.1f} %), "
            f"{len(r.waypoints) - 1} segments from {len(r.raw_cells)} cells",
        )
    t_ref = median_ms(lambda: plan(grid, start, goal, PlanOptions(search="reference")), 3)
    t_fast = median_ms(lambda: plan(grid, start, goal, opts))
    record(
        "planner willow longest vs plain Python A*",
        t_ref / t_fast,
        "x",
        f"plain Python A* {t_ref:.0f} ms",
    )
    t_theta = median_ms(lambda: theta_star(nav, *a, *b), 5)
    record(
        "planner willow longest Theta* (yardstick)", t_theta, "ms", f"our A*+LOS {t_fast:.1f} ms"
    )
    try:
        g = plan(grid, start, goal, PlanOptions(smoother="gradient"))
        record(
            "planner willow longest gradient smoother length",
            g.length_m,
            "m",
            f"line of sight {plan(grid, start, goal, opts).length_m:.2f} m; "
            f"{len(g.waypoints)} points, all on navigable cells",
        )
    except SmoothingViolation as e:
        record(
            "planner willow longest gradient smoother violations",
            len(e.bad_cells),
            "cells",
            "line of sight: 0 (checked)",
        )
    t0 = time.perf_counter()
    fresh = load_map_server(WILLOW)
    load_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    plan(fresh, start, goal, opts)
    first_ms = (time.perf_counter() - t0) * 1e3
    record(
        "planner willow first plan on a new map",
        first_ms,
        "ms",
        f"includes navigable cells for the radius; map load {load_ms:.0f} ms",
    )


def main() -> None:
    t0 = time.perf_counter()
    warm_up()
    section("planner start-up")
    record(
        "planner compiled-code load (warm_up)",
        (time.perf_counter() - t0) * 1e3,
        "ms",
        "cached on disk after the first run (numba cache=True)",
    )
    bench_indoor()
    bench_willow()


if __name__ == "__main__":
    main()
