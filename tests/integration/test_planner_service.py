"""The planner service as a real process over a loopback router: the map from a queryable served
here (the real Willow Garage office map, and a synthetic ring corridor), poses and goals in,
paths out; re-planning on a new map version; the ad-hoc plan queryable; bad goals; SIGTERM."""

from __future__ import annotations

import itertools
import signal
import threading
import time
from typing import Any

import numpy as np
import pytest
from scipy import ndimage

from common import codec, config
from common.bus import Bus
from common.gridmap import FREE, OCCUPIED, GridMap, load_map_server
from services.planner import PlanOptions, plan
from services.planner.costmap import clearance_m
from services.planner.lineofsight import touched_cells
from services.planner.main import PlannerConfig
from services.planner.pathcheck import first_blocked, remaining_path
from tests.support import DATA, PY, bus_args, map_reply, wait_until

SITE = "lab"
SHIPPED = config.load(PlannerConfig, "planner")  # the parameters the service runs with
RADIUS_M = SHIPPED.robot_radius_m
WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"


class MapServer:
    """The map store's queryable and version announcements, in the test process."""

    def __init__(self, bus: Bus, grid: GridMap) -> None:
        self.bus = bus
        self.grid = grid
        self.requests: list[dict[str, Any] | None] = []
        self.delay_s = 0.0  # a slow store
        bus.queryable(f"kinbot/site/{SITE}/map", "Map", self.answer, request_schema="MapRequest")

    def answer(
        self, req: dict[str, Any] | None, _key: str, _params: dict[str, str]
    ) -> dict[str, Any]:
        self.requests.append(req)
        time.sleep(self.delay_s)
        return map_reply(self.grid, SITE, self.grid.version)

    def publish(self, grid: GridMap) -> None:
        self.grid = grid
        self.bus.publish(
            f"kinbot/site/{SITE}/map/version",
            "MapVersion",
            {
                "stamp_ns": time.time_ns(),
                "site": SITE,
                "version": grid.version,
                "reason": "test patch",
            },
        )


class Paths:
    def __init__(self, bus: Bus) -> None:
        self.got: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        bus.subscribe(bus.key("path"), "Path", self.on_path)

    def on_path(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            self.got.append(msg)

    def of(self, goal_id: str) -> list[dict[str, Any]]:
        with self.lock:
            return [m for m in self.got if m["goal_id"] == goal_id]

    def latest(self, goal_id: str) -> dict[str, Any] | None:
        ps = self.of(goal_id)
        return ps[-1] if ps else None


def pose(x: float, y: float) -> dict[str, Any]:
    return {
        "stamp_ns": time.time_ns(),
        "x": x,
        "y": y,
        "theta": 0.0,
        "cov": [0.0] * 9,
        "converged": True,
        "confidence": 0.9,
        "particles": 400,
        "mode": "tracking",
    }


def goal(goal_id: str, x: float, y: float) -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "x": x, "y": y, "tolerance_m": 0.1, "id": goal_id}


def send_goal(
    bus: Bus,
    paths: Paths,
    msg: dict[str, Any],
    status: str | None = None,
    n_before: int | None = None,
) -> dict[str, Any]:
    """Publish `msg` until a new Path for it arrives (the first goals may beat the routing)."""
    n0 = len(paths.of(msg["id"])) if n_before is None else n_before

    def arrived() -> bool:
        if len(paths.of(msg["id"])) <= n0:
            bus.publish(bus.key("goal"), "Goal", msg)
            return False
        return status is None or paths.of(msg["id"])[-1]["status"] == status

    assert wait_until(arrived, 20, 0.1), (msg, paths.of(msg["id"]))
    out = paths.latest(msg["id"])
    assert out is not None
    return out


def put_pose(bus: Bus, xy: tuple[float, float]) -> None:
    """Publish a pose until the planner has it (its pose count grows)."""
    n0 = stats(bus)["extra"]["poses"]

    def arrived() -> bool:
        bus.publish(bus.key("pose"), "PoseEstimate", pose(*xy))
        return bool(stats(bus)["extra"]["poses"] > n0)

    assert wait_until(arrived, 20, 0.1)


def stats(bus: Bus) -> dict[str, Any]:
    (r,) = bus.get(bus.key("planner/stats"), "Stats")
    assert r.msg is not None, r.error
    return r.msg


def assert_navigable(grid: GridMap, waypoints: list[list[float]]) -> None:
    """Every cell every segment touches is navigable for the robot radius."""
    nav = grid.navigable(RADIUS_M)
    res, (ox, oy) = grid.resolution_m, grid.origin_xy_m
    for (x0, y0), (x1, y1) in itertools.pairwise(waypoints):
        for ix, iy in touched_cells(
            (x0 - ox) / res, (y0 - oy) / res, (x1 - ox) / res, (y1 - oy) / res
        ):
            assert grid.in_bounds(ix, iy) and nav[iy, ix], ((x0, y0), (x1, y1), (ix, iy))


def assert_valid_path(
    grid: GridMap, path: dict[str, Any], start: tuple[float, float], end: tuple[float, float]
) -> None:
    assert path["status"] == "OK", path
    wps = path["waypoints"]
    assert len(wps) >= 2
    assert wps[0] == pytest.approx(list(start)) and wps[-1] == pytest.approx(list(end))
    assert_navigable(grid, wps)
    seg = float(np.hypot(*np.diff(np.asarray(wps), axis=0).T).sum())
    assert path["length_m"] == pytest.approx(seg, rel=1e-6)
    straight = float(np.hypot(end[0] - start[0], end[1] - start[1]))
    assert straight - 1e-9 <= path["length_m"] <= path["raw_length_m"] + 1e-9


def willow_points(grid: GridMap) -> dict[str, tuple[float, float]]:
    """Start and goal far apart in the main navigable area, a goal in a pocket not connected to
    it, and one inside a wall farther than the goal tolerance from any navigable cell."""
    nav = grid.navigable(RADIUS_M)
    labels, n = ndimage.label(nav, structure=np.ones((3, 3)))
    sizes = ndimage.sum(np.ones_like(labels), labels, range(1, n + 1))
    order = np.argsort(sizes)[::-1]
    main = labels == order[0] + 1
    iy, ix = np.nonzero(main & (clearance_m(nav, grid.resolution_m) > 0.4))
    a, b = np.argmin(ix + iy), np.argmax(ix + iy)
    py, px = np.nonzero(labels == order[1] + 1)
    far = ndimage.distance_transform_edt(~nav) * grid.resolution_m
    wy, wx = np.nonzero((grid.occ == OCCUPIED) & (far > 0.6))
    return {
        "start": grid.cell_to_world(ix[a], iy[a]),
        "goal": grid.cell_to_world(ix[b], iy[b]),
        "pocket": grid.cell_to_world(px[len(px) // 2], py[len(py) // 2]),
        "wall": grid.cell_to_world(wx[0], wy[0]),
    }


def start_planner(procs: Any, router: str) -> Any:
    p = procs(PY, "-m", "services.planner", "serve", *bus_args(router), "--set", f"site={SITE}")
    p.wait_for("planning for site", 30)
    return p


def test_planner_service_on_the_willow_map(router, bus, procs):
    grid = load_map_server(WILLOW)
    grid.version = 1
    pts = willow_points(grid)
    paths = Paths(bus)
    planner = start_planner(procs, router)
    planner.wait_for("waiting for the map", 20)
    (st,) = bus.get("kinbot/r1/planner/stats", "Stats")  # compiled, but no map: not ready
    assert not st.msg["ready"] and st.msg["waiting_for"] == f"map from kinbot/site/{SITE}/map"
    assert bus.alive("kinbot/r1/health/planner") == []

    # no map yet: a goal gets NO_MAP, and so does a query
    no_map = send_goal(bus, paths, goal("g1", *pts["goal"]))
    assert no_map["status"] == "NO_MAP" and SITE in no_map["message"], no_map
    (r,) = bus.get(
        f"kinbot/site/{SITE}/plan",
        "Path",
        {"start": list(pts["start"]), "goal": list(pts["goal"])},
        "PlanRequest",
    )
    assert r.msg is not None and r.msg["status"] == "NO_MAP", r

    # the map arrives: the waiting goal is planned again, but there is no pose yet
    store = MapServer(bus, grid)
    planner.wait_for("map version 1 loaded", 20)
    assert store.requests[0]["layers"] == ["occ"]  # the grid only: the planner inflates it itself
    assert wait_until(lambda: bus.alive("kinbot/r1/health/planner") == ["kinbot/r1/health/planner"])
    assert wait_until(lambda: (p := paths.latest("g1")) is not None and p["status"] == "NO_POSE")
    no_pose = paths.latest("g1")
    assert no_pose is not None and no_pose["map_version"] == 1 and "pose" in no_pose["message"]

    # the first pose: the goal is planned from it
    put_pose(bus, pts["start"])
    assert wait_until(lambda: (p := paths.latest("g1")) is not None and p["status"] == "OK")
    ok = paths.latest("g1")
    assert ok is not None and ok["map_version"] == 1 and ok["goal_id"] == "g1"
    assert_valid_path(grid, ok, pts["start"], pts["goal"])
    assert ok["length_m"] > 50.0  # across the building, not a straight line through walls
    # the same plan as the library's with the service's parameters
    opts = SHIPPED.options(goal_tolerance_m=0.1)
    mine = plan(grid, pts["start"], pts["goal"], opts)
    np.testing.assert_allclose(ok["waypoints"], mine.waypoints)

    # failures carry their code and a message; the map version they were made on
    for gid, where, status in (("g2", "pocket", "NO_PATH"), ("g3", "wall", "GOAL_OCCUPIED")):
        p = send_goal(bus, paths, goal(gid, *pts[where]))
        assert p["status"] == status and p["message"] and p["waypoints"] == [], p
        assert p["map_version"] == 1
    p = send_goal(bus, paths, goal("g4", -5.0, 3.0))
    assert p["status"] == "OUT_OF_MAP" and "outside the map" in p["message"], p

    # the ad-hoc queryable: any start, site-scoped, with its own options
    req = {
        "start": list(pts["goal"]),
        "goal": list(pts["start"]),
        "goal_id": "q1",
        "robot_radius_m": 0.2,
        "clearance_weight": 0.0,
    }
    (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", timeout_s=5)
    assert r.msg is not None, r.error
    q = r.msg
    assert q["status"] == "OK" and q["goal_id"] == "q1" and q["map_version"] == 1
    lib = plan(
        grid,
        pts["goal"],
        pts["start"],
        PlanOptions(
            robot_radius_m=0.2, clearance_weight=0, turn_radius_m=PlannerConfig().turn_radius_m
        ),
    )
    np.testing.assert_allclose(q["waypoints"], lib.waypoints)
    assert q["length_m"] < ok["length_m"]  # no clearance cost: shorter than the robot's path
    (r,) = bus.get(
        f"kinbot/site/{SITE}/plan",
        "Path",
        {"start": list(pts["start"]), "goal": list(pts["pocket"])},
        "PlanRequest",
    )
    assert r.msg is not None and r.msg["status"] == "NO_PATH", r
    # a bad request: an error reply that says why, no Path
    bad = bus.transport.get(f"kinbot/site/{SITE}/plan", codec.encode({"start": [1.0]}), 5)
    assert len(bad) == 1 and not bad[0].ok and b"PlanRequest" in bad[0].payload, bad
    # the query did not change the robot's path
    assert paths.latest("g4") == paths.got[-1]

    # malformed goals are counted and dropped; the service keeps planning
    before = stats(bus)["rejected"]
    bus.transport.put(bus.key("goal"), b"\x93garbage")
    bus.transport.put(bus.key("goal"), codec.encode({"id": "bad", "y": 2.0}))  # no x
    assert wait_until(lambda: stats(bus)["rejected"] >= before + 2)
    assert paths.of("bad") == []
    again = send_goal(bus, paths, goal("g5", *pts["goal"]))
    assert_valid_path(grid, again, pts["start"], pts["goal"])

    # goals in a burst: the latest wins; every goal is either planned once or superseded
    before = stats(bus)["extra"]
    burst = [goal(f"b{i}", *(pts["goal"] if i % 2 else pts["start"])) for i in range(6)]
    for g in burst:
        bus.publish(bus.key("goal"), "Goal", g)
    assert wait_until(lambda: paths.latest("b5") is not None, 20)
    last = paths.latest("b5")
    assert (
        last is not None and last["status"] == "OK" and last["waypoints"][-1] == list(pts["goal"])
    )
    after = stats(bus)["extra"]
    planned = sum(len(paths.of(g["id"])) for g in burst)
    assert after["goals"] - before["goals"] == 6
    assert planned + after["goals_superseded"] - before["goals_superseded"] == 6
    assert all(len(paths.of(g["id"])) <= 1 for g in burst)
    assert after["goal_id"] == "b5"

    st = stats(bus)
    extra = st["extra"]
    assert st["errors"] == 0, st
    assert st["rejected_by_reason"].get("codec", 0) >= 1
    assert extra["map_version"] == 1 and extra["map_loads"] == 1
    assert extra["by_status"]["NO_PATH"] >= 2 and extra["by_status"]["GOAL_OCCUPIED"] >= 1
    assert extra["queries"] >= 3 and extra["path_status"] == "OK"

    # SIGTERM: out within 2 s, liveliness withdrawn
    assert bus.alive("kinbot/r1/health/planner") == ["kinbot/r1/health/planner"]
    t0 = time.monotonic()
    planner.signal(signal.SIGTERM)
    rc = planner.p.wait(5)
    assert time.monotonic() - t0 < 2.0
    assert rc == 0, planner.output()
    assert wait_until(lambda: bus.alive("kinbot/r1/health/planner") == [], 5)


def ring(version: int = 1) -> GridMap:
    """12 m x 6 m at 0.1 m: a corridor loop around a 7 m x 2.4 m block; two equal ways from the
    left end to the right end, along the bottom (y < 1.8) or the top (y > 4.2)."""
    occ = np.full((60, 120), FREE, np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    occ[18:42, 25:95] = OCCUPIED
    return GridMap(occ, 0.1, (0.0, 0.0), version)


def blocked(grid: GridMap, version: int, x0_m: float, x1_m: float, top: bool) -> GridMap:
    """A copy with the top or bottom corridor walled off between x0_m and x1_m."""
    occ = grid.occ.copy()
    rows = slice(42, 59) if top else slice(1, 18)
    occ[rows, round(x0_m * 10) : round(x1_m * 10)] = OCCUPIED
    return GridMap(occ, grid.resolution_m, grid.origin_xy_m, version)


def side_of(path: dict[str, Any]) -> bool:
    """True if the path runs along the top corridor."""
    return bool(np.mean([y for _, y in path["waypoints"][1:-1]]) > 3.0)


def test_planner_service_replans_when_the_map_blocks_the_path(router, bus, procs):
    v1 = ring(1)
    store = MapServer(bus, v1)
    paths = Paths(bus)
    planner = start_planner(procs, router)
    planner.wait_for("map version 1 loaded", 20)
    start, end = (1.2, 3.0), (10.8, 3.0)
    # no pose published yet: the planner asks the localiser's pose queryable
    bus.queryable(bus.key("pose"), "PoseEstimate", lambda _r, _k, _p: pose(*start))
    p1 = send_goal(bus, paths, goal("r", *end))
    assert p1["map_version"] == 1 and stats(bus)["extra"]["poses"] == 0
    assert_valid_path(v1, p1, start, end)
    top = side_of(p1)
    n1 = len(paths.of("r"))

    # version 2 walls off the corridor the path uses, ahead of the robot: a new path the other way
    v2 = blocked(v1, 2, 4.0, 4.4, top)
    store.publish(v2)
    assert wait_until(lambda: len(paths.of("r")) > n1, 20)
    p2 = paths.latest("r")
    assert p2 is not None and p2["map_version"] == 2, p2
    assert_valid_path(v2, p2, start, end)
    assert side_of(p2) != top
    assert first_blocked(v2, v2.navigable(RADIUS_M), np.asarray(p1["waypoints"]), start) is not None
    st = stats(bus)["extra"]
    assert st["replans"] == 1 and st["map_version"] == 2

    # the robot drives along the new path; version 3 blocks the corridor *behind* it: the rest
    # of the path is still clear, so no new path
    here = (8.0, float(np.mean([y for _, y in p2["waypoints"][1:-1]])))
    rest = remaining_path(np.asarray(p2["waypoints"]), here)
    assert rest[0][0] == pytest.approx(8.0, abs=0.3)
    put_pose(bus, here)
    v3 = blocked(v2, 3, 3.0, 3.4, not top)
    store.publish(v3)
    assert wait_until(lambda: stats(bus)["extra"]["paths_still_clear"] == 1, 20)
    st = stats(bus)["extra"]
    assert st["map_version"] == 3 and st["replans"] == 1
    assert len(paths.of("r")) == n1 + 1

    # at the goal: a later map version drops the goal instead of planning for it again
    put_pose(bus, end)
    store.publish(blocked(v3, 4, 10.0, 10.4, top))
    assert wait_until(lambda: stats(bus)["extra"]["goals_reached"] == 1, 20)
    st = stats(bus)
    assert st["extra"]["goal_id"] is None and st["extra"]["replans"] == 1
    assert st["extra"]["map_version"] == 4 and st["errors"] == 0
    assert len(paths.of("r")) == n1 + 1


def test_a_plan_query_for_a_newer_map_version_waits_for_it(router, bus, procs):
    """A client that has seen version 2 announced asks for min_map_version 2: it gets a path on
    version 2 even when the map store is slow to serve it, never one on version 1; a version
    that never comes is refused with NO_MAP after map_wait_s."""
    v1 = ring(1)
    store = MapServer(bus, v1)
    p = procs(
        PY,
        "-m",
        "services.planner",
        "serve",
        *bus_args(router),
        "--set",
        f"site={SITE}",
        "--set",
        "map_wait_s=1.5",
    )
    p.wait_for("planning for site", 30)
    p.wait_for("map version 1 loaded", 20)
    start, end = (1.2, 3.0), (10.8, 3.0)
    req = {"start": list(start), "goal": list(end), "goal_id": "q"}
    (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", timeout_s=5)
    assert r.msg is not None and r.msg["status"] == "OK" and r.msg["map_version"] == 1, r
    top = side_of(r.msg)

    store.delay_s = 0.5  # the store takes a while to serve the new version
    store.publish(blocked(v1, 2, 4.0, 4.4, top))
    (r,) = bus.get(
        f"kinbot/site/{SITE}/plan",
        "Path",
        {**req, "min_map_version": 2},
        "PlanRequest",
        timeout_s=5,
    )
    assert r.msg is not None and r.msg["status"] == "OK", r
    assert r.msg["map_version"] == 2 and side_of(r.msg) != top, r.msg

    (r,) = bus.get(
        f"kinbot/site/{SITE}/plan",
        "Path",
        {**req, "min_map_version": 9},
        "PlanRequest",
        timeout_s=5,
    )
    assert r.msg is not None and r.msg["status"] == "NO_MAP", r
    assert "map version 9" in r.msg["message"] and r.msg["map_version"] == 2, r.msg


def test_planner_with_the_map_store_replans_around_a_patched_box(router, bus, procs, tmp_path):
    """The real chain: the map store serves Willow, a box patched onto the path ahead of the
    robot makes a new version, the planner fetches it and plans around the box."""
    site = "willow"
    procs(
        PY,
        "-m",
        "services.map_store",
        "serve",
        "--map",
        str(WILLOW),
        "--state",
        str(tmp_path / "state"),
        "--set",
        f"site={site}",
        *bus_args(router),
    ).wait_for("serving")
    paths = Paths(bus)
    planner = procs(
        PY, "-m", "services.planner", "serve", *bus_args(router), "--set", f"site={site}"
    )
    planner.wait_for("map version 0 loaded", 30)
    grid = load_map_server(WILLOW)
    pts = willow_points(grid)
    put_pose(bus, pts["start"])
    p0 = send_goal(bus, paths, goal("w", *pts["goal"]), "OK")
    assert p0["map_version"] == 0
    assert_valid_path(grid, p0, pts["start"], pts["goal"])

    # a 0.6 m box on the middle of the longest leg
    wps = np.asarray(p0["waypoints"])
    k = int(np.argmax(np.hypot(*np.diff(wps, axis=0).T)))
    cx, cy = (wps[k] + wps[k + 1]) / 2
    box = [[cx - 0.3, cy - 0.3], [cx + 0.3, cy - 0.3], [cx + 0.3, cy + 0.3], [cx - 0.3, cy + 0.3]]
    (r,) = bus.get(
        f"kinbot/site/{site}/map/patch",
        "PatchReply",
        {"robot": "r1", "reason": "static obstacle", "polygon": box},
        "MapPatch",
        5.0,
    )
    assert r.msg is not None and r.msg["ok"] and r.msg["version"] == 1, r
    # the re-plan on version 1 (a loaded machine may have seen the goal answered twice first)
    assert wait_until(lambda: any(p["map_version"] == 1 for p in paths.of("w")), 20), paths.of("w")
    p1 = paths.latest("w")
    assert p1 is not None and p1["status"] == "OK" and p1["map_version"] == 1, p1

    # around the box: navigable in the store's own layer of version 1
    (m,) = bus.get(f"kinbot/site/{site}/map", "Map", {"robot_radius_m": RADIUS_M}, "MapRequest")
    assert m.msg is not None and m.msg["version"] == 1
    patched = GridMap(m.msg["occ"], m.msg["resolution_m"], tuple(m.msg["origin"]), 1)
    np.testing.assert_array_equal(patched.navigable(RADIUS_M), m.msg["navigable"].astype(bool))
    assert_valid_path(patched, p1, pts["start"], pts["goal"])
    assert first_blocked(patched, patched.navigable(RADIUS_M), wps, pts["start"]) is not None
    assert stats(bus)["extra"]["replans"] == 1
