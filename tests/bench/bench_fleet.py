"""A fleet's shared planner: plan queries per second and their latency with 1, 3 and 10 robots
asking at once. Real processes over a loopback router: the site planner serving every robot,
the default world's ground-truth map served from here; each robot is its own bus session asking
`kinbot/site/lab/plan` back to back for seeded random start/goal pairs across the site.

Run: .venv/bin/python -m tests.bench.bench_fleet
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.bus import open_bus
from common.gridmap import FREE
from common.paths import ROOT
from services.sim.world import ground_truth_map, load_world
from tests.bench.report import record, section
from tests.support import PY, Proc, bus_args, free_port, map_reply

SITE = "lab"
FLEETS = (1, 3, 10)
QUERIES_PER_ROBOT = 30


def pairs(grid: Any, n: int, seed: int) -> list[tuple[list[float], list[float]]]:
    """n start/goal pairs on reachable cells at least 3 m apart."""
    rng = np.random.default_rng(seed)
    iy, ix = np.nonzero(grid.occ == FREE)
    out: list[tuple[list[float], list[float]]] = []
    while len(out) < n:
        a, b = rng.integers(len(ix), size=2)
        s, g = grid.cell_to_world(ix[a], iy[a]), grid.cell_to_world(ix[b], iy[b])
        if np.hypot(g[0] - s[0], g[1] - s[1]) >= 3.0:
            out.append((list(s), list(g)))
    return out


def ask(
    router: str, robot: str, todo: list[tuple[list[float], list[float]]], out: list[float]
) -> None:
    bus = open_bus(router, robot)
    try:
        for start, goal in todo:
            req = {"start": start, "goal": goal, "robot_radius_m": 0.0, "goal_id": robot}
            t0 = time.perf_counter()
            (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", 10.0)
            out.append(time.perf_counter() - t0)
            assert r.msg is not None and r.msg["status"] == "OK", (r.error, r.msg)
    finally:
        bus.close()


def run_fleet(router: str, grid: Any, n: int) -> None:
    lat: dict[str, list[float]] = {f"r{i}": [] for i in range(1, n + 1)}
    threads = [
        threading.Thread(target=ask, args=(router, r, pairs(grid, QUERIES_PER_ROBOT, i), lat[r]))
        for i, r in enumerate(lat)
    ]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    every = np.array([x for v in lat.values() for x in v]) * 1e3
    assert len(every) == n * QUERIES_PER_ROBOT, len(every)
    record(f"fleet planner {n} robots queries/s", len(every) / wall, "1/s", "one planner worker")
    record(f"fleet planner {n} robots p50", float(np.percentile(every, 50)), "ms", "query->path")
    record(f"fleet planner {n} robots p99", float(np.percentile(every, 99)), "ms", "query->path")


def main() -> None:
    section("fleet: one site planner, several robots asking")
    grid = ground_truth_map(load_world(ROOT / "worlds" / "default.yaml"), 0.05)
    grid.version = 1
    router = f"tcp/127.0.0.1:{free_port()}"
    robots = [f"r{i}" for i in range(1, max(FLEETS) + 1)]
    with tempfile.TemporaryDirectory() as tmp:
        procs = [Proc([PY, "-m", "common.router", "--listen", router], Path(tmp) / "router.log")]
        try:
            procs[0].wait_for("listening", 20)
            bus = open_bus(router)
            bus.queryable(
                f"kinbot/site/{SITE}/map",
                "Map",
                lambda *_: map_reply(grid, SITE, grid.version),
                request_schema="MapRequest",
            )
            args = ["--set", f"site={SITE}", "--set", f"robots={json.dumps(robots)}"]
            planner = [PY, "-m", "services.planner", "serve", *bus_args(router), *args]
            procs.append(Proc(planner, Path(tmp) / "planner.log"))
            procs[1].wait_for("map version 1 loaded", 60)
            for n in FLEETS:
                run_fleet(router, grid, n)
            bus.close()
        finally:
            for p in reversed(procs):
                p.stop()


if __name__ == "__main__":
    main()
