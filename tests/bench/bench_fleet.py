"""A fleet's shared site services. Real processes over a loopback router, each robot its own bus
session:

- the planner: plan queries per second and their latency with 1, 3 and 10 robots asking
  `kinbot/site/lab/plan` back to back for seeded random start/goal pairs across the site (the
  default world's ground-truth map served from here); then the same with each query naming
  its robot, every robot driving a path of its own (its pose, nav state and path published),
  so the give-way rule checks each answer against the higher-ranked robots' paths and sends
  some robots to yield spots;
- the map store: the patch round trip (query to durable reply) with 3 robots patching at once,
  small boxes at seeded random free places of the default map (maps/default, built if missing);
- `make up` with 1 and with 3 robots standing still: CPU and memory of the site's processes
  (router, recorder, simulator, map store, planner, console), and what each robot adds.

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
from tests.bench.bench_footprint import Launch
from tests.bench.report import record, section
from tests.footprint import cpu_percent, find_nodes, memory_mb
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


def drive(bus: Any, robot: str, start: list[float], goal: list[float]) -> None:
    """Make the planner see `robot` driving a path of its own from `start` to `goal`."""
    req = {"start": start, "goal": goal, "robot_radius_m": 0.0, "goal_id": robot}
    (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", 10.0)
    assert r.msg is not None and r.msg["status"] == "OK", (r.error, r.msg)
    x, y = start
    pose = {"stamp_ns": time.time_ns(), "x": x, "y": y, "theta": 0.0, "cov": [0.0] * 9}
    pose |= {"converged": True, "confidence": 1.0, "particles": 1, "mode": "tracking"}
    bus.publish(f"kinbot/{robot}/pose", "PoseEstimate", pose)
    nav = {"stamp_ns": time.time_ns(), "state": "driving", "goal": goal, "goal_id": robot}
    nav |= {"segment": 0, "segments": 1, "progress": 0.0, "reason": "bench"}
    bus.publish(f"kinbot/{robot}/nav/state", "NavState", nav)
    bus.publish(f"kinbot/{robot}/path", "Path", r.msg)


def ask(
    router: str,
    robot: str,
    todo: list[tuple[list[float], list[float]]],
    out: list[float],
    named: bool = False,
) -> None:
    bus = open_bus(router, robot)
    try:
        if named:
            drive(bus, robot, *todo[0])
            time.sleep(0.5)  # the others' paths reach the planner before the timed queries
        for start, goal in todo:
            req = {"start": start, "goal": goal, "robot_radius_m": 0.0, "goal_id": robot}
            if named:
                req["robot"] = robot
            t0 = time.perf_counter()
            (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", 10.0)
            out.append(time.perf_counter() - t0)
            assert r.msg is not None and r.msg["status"] == "OK", (r.error, r.msg)
    finally:
        bus.close()


def run_fleet(router: str, grid: Any, n: int, named: bool = False) -> None:
    lat: dict[str, list[float]] = {f"r{i}": [] for i in range(1, n + 1)}
    threads = [
        threading.Thread(
            target=ask, args=(router, r, pairs(grid, QUERIES_PER_ROBOT, i), lat[r], named)
        )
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
    what = f"fleet planner {n} robots{' giving way' if named else ''}"
    record(f"{what} queries/s", len(every) / wall, "1/s", "one planner worker")
    record(f"{what} p50", float(np.percentile(every, 50)), "ms", "query->path")
    record(f"{what} p99", float(np.percentile(every, 99)), "ms", "query->path")


def planner_counts(bus: Any) -> dict[str, int]:
    (r,) = bus.get("kinbot/r1/planner/stats", "Stats", timeout_s=5.0)
    extra = r.msg["extra"] if r.msg is not None else {}
    return {k: extra.get(k, 0) for k in ("queries", "give_way", "gone_by")}


def patch(router: str, robot: str, boxes: list[list[list[float]]], out: list[float]) -> None:
    bus = open_bus(router, robot)
    try:
        for poly in boxes:
            req = {"robot": robot, "op": "add", "reason": "bench", "polygon": poly}
            t0 = time.perf_counter()
            (r,) = bus.get(f"kinbot/site/{SITE}/map/patch", "PatchReply", req, "MapPatch", 10.0)
            out.append(time.perf_counter() - t0)
            assert r.msg is not None and r.msg["ok"], (r.error, r.msg)
    finally:
        bus.close()


def bench_patches(tmp: Path, robots: int = 3, per_robot: int = 20) -> None:
    from services.map_store.default_map import ensure_map
    from services.map_store.mapfolder import load_map_folder

    map_dir = ensure_map(ROOT / "maps" / "default", lambda _s: None)
    grid = load_map_folder(map_dir).grid
    router = f"tcp/127.0.0.1:{free_port()}"
    names = [f"r{i}" for i in range(1, robots + 1)]
    procs = [Proc([PY, "-m", "common.router", "--listen", router], tmp / "router2.log")]
    try:
        procs[0].wait_for("listening", 20)
        store = [PY, "-m", "services.map_store", "serve", "--map", str(map_dir)]
        store += ["--state", str(tmp / "state"), *bus_args(router), "--set", f"site={SITE}"]
        store += ["--set", f"robots={json.dumps(names)}"]
        procs.append(Proc(store, tmp / "map_store.log"))
        procs[1].wait_for("serving", 60)
        lat: dict[str, list[float]] = {r: [] for r in names}
        threads = []
        for i, r in enumerate(names):
            spots = [s for s, _ in pairs(grid, per_robot, 100 + i)]
            boxes = [[[x, y], [x + 0.2, y], [x + 0.2, y + 0.2], [x, y + 0.2]] for x, y in spots]
            threads.append(threading.Thread(target=patch, args=(router, r, boxes, lat[r])))
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        every = np.array([x for v in lat.values() for x in v]) * 1e3
        assert len(every) == robots * per_robot, len(every)
        ref = "journal fsync per patch"
        record(f"fleet map patch {robots} robots p50", float(np.percentile(every, 50)), "ms", ref)
        record(f"fleet map patch {robots} robots p99", float(np.percentile(every, 99)), "ms", ref)
    finally:
        for p in reversed(procs):
            p.stop()


SITE_NODES = ("router", "recorder", "sim", "map_store", "planner", "console")


def site_footprint(
    runs: Path, robots: int, window_s: float = 15.0
) -> tuple[dict[str, float], dict[str, float], float]:
    """CPU % (of one core) and PSS MB of each site process of `make up ROBOTS=<robots>`, and the
    simulator's depth frames per second per robot."""
    launch = Launch(runs / f"fleet{robots}", ("--robots", str(robots)))
    try:
        launch.wait_ready()
        time.sleep(3.0)  # past the start-up
        nodes = {n: p for n, p in find_nodes(ROOT, parent=launch.pid).items() if n in SITE_NODES}
        bus = open_bus(launch.router)
        try:
            f0, t0 = sim_frames(bus), time.monotonic()
            cpu = cpu_percent(nodes, window_s)
            rate = (sim_frames(bus) - f0) / (time.monotonic() - t0) / robots
        finally:
            bus.close()
        mem = {n: m.pss for n, m in memory_mb(nodes).items()}
        return cpu, mem, rate
    finally:
        launch.stop()


def sim_frames(bus: Any) -> int:
    """Depth frames the simulator rendered so far, every robot's."""
    (r,) = bus.get("kinbot/r1/sim/stats", "Stats", timeout_s=3.0)
    assert r.msg is not None, r.error
    extra = r.msg["extra"]
    return sum(p["frames"] for p in extra.get("robots", {"r1": extra}).values())


def bench_site(tmp: Path) -> None:
    (cpu1, mem1, fps1), (cpu3, mem3, fps3) = site_footprint(tmp, 1), site_footprint(tmp, 3)
    # a 2-core machine: with 3 robots the whole stack saturates it, and the simulator renders
    # fewer frames than asked (frames/s below), so its CPU share does not grow with the robots
    for n in SITE_NODES:
        print(
            f"  {n:<12} cpu {cpu1[n]:5.1f} -> {cpu3[n]:5.1f} %, PSS {mem1[n]:4.0f} ->"
            f" {mem3[n]:4.0f} MB (1 -> 3 robots, standing still)"
        )
    for what, one, three, unit in (("cpu", cpu1, cpu3, "%"), ("PSS", mem1, mem3, "MB")):
        added = (sum(three.values()) - sum(one.values())) / 2
        ref = f"site processes, 1 robot: {sum(one.values()):.0f} {unit}"
        record(f"fleet site {what} per robot added", added, unit, ref)
    sim = (cpu3["sim"] - cpu1["sim"]) / 2
    record("fleet sim cpu per robot added", sim, "%", "its camera and plant, standing still")
    record("fleet sim 1 robot frames/s", fps1, "1/s", "30 asked")
    record("fleet sim 3 robots frames/s per robot", fps3, "1/s", "30 asked")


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
            for n in FLEETS[1:]:
                run_fleet(router, grid, n, named=True)
            print(f"  planner stats: {planner_counts(bus)}", flush=True)
            bus.close()
        finally:
            for p in reversed(procs):
                p.stop()
        section("fleet: one map store, several robots patching at once")
        bench_patches(Path(tmp))
        section("fleet: the site's processes with 1 and 3 robots (make up ROBOTS=3)")
        bench_site(Path(tmp))


if __name__ == "__main__":
    main()
