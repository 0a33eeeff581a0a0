"""One site planner for a fleet, as a real process over a loopback router: each robot's goal is
planned from that robot's own pose and published on that robot's path key; a robot it does not
serve gets nothing."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from common.bus import Bus
from common.gridmap import GridMap, load_map_server
from tests.integration.test_planner_service import (
    SITE,
    WILLOW,
    MapServer,
    assert_valid_path,
    goal,
    pose,
    willow_points,
)
from tests.support import PY, bus_args, wait_until

ROBOTS = ["r1", "r2", "r3"]


class FleetPaths:
    def __init__(self, bus: Bus) -> None:
        self.got: dict[str, list[dict[str, Any]]] = {}
        self.lock = threading.Lock()
        bus.subscribe("kinbot/*/path", "Path", self.on_path)

    def on_path(self, msg: dict[str, Any], key: str) -> None:
        with self.lock:
            self.got.setdefault(key.split("/")[1], []).append(msg)

    def latest(self, robot: str) -> dict[str, Any] | None:
        with self.lock:
            got = self.got.get(robot, [])
            return got[-1] if got else None


def test_one_planner_plans_each_robots_goal_from_its_own_pose(router, bus, procs):
    grid = load_map_server(WILLOW)
    grid.version = 1
    pts = willow_points(grid)
    MapServer(bus, grid)
    paths = FleetPaths(bus)
    fleet = ["--set", f"site={SITE}", "--set", f"robots={json.dumps(ROBOTS)}"]
    planner = procs(PY, "-m", "services.planner", "serve", *bus_args(router), *fleet)
    planner.wait_for("for robots r1, r2, r3", 30)
    planner.wait_for("map version 1 loaded", 20)
    (gx, gy) = pts["goal"]
    starts = {"r1": pts["start"]}

    def planned(robot: str) -> bool:
        p = paths.latest(robot)
        if p is not None and p["goal_id"] == f"g-{robot}" and p["status"] == "OK":
            return True
        bus.publish(f"kinbot/{robot}/pose", "PoseEstimate", pose(*starts[robot]))
        bus.publish(f"kinbot/{robot}/goal", "Goal", goal(f"g-{robot}", gx, gy))
        return False

    assert wait_until(lambda: planned("r1"), 30, 0.2), paths.latest("r1")
    # r2 and r3 stand on corners of r1's path, farther along it
    wps = paths.latest("r1")["waypoints"]  # type: ignore[index]
    assert len(wps) >= 4, wps
    starts |= {"r2": tuple(wps[len(wps) // 3]), "r3": tuple(wps[2 * len(wps) // 3])}
    for r in ("r2", "r3"):
        assert wait_until(lambda r=r: planned(r), 30, 0.2), (r, paths.latest(r))
    for r in ROBOTS:
        p = paths.latest(r)
        assert p is not None
        assert_valid_path(grid, p, starts[r], (gx, gy))  # from this robot's pose
    lengths = [paths.latest(r)["length_m"] for r in ROBOTS]  # type: ignore[index]
    assert lengths[0] > lengths[1] > lengths[2], lengths
    # a robot the planner does not serve
    bus.publish("kinbot/r9/pose", "PoseEstimate", pose(*starts["r1"]))
    bus.publish("kinbot/r9/goal", "Goal", goal("g-r9", gx, gy))
    (st,) = bus.get("kinbot/r1/planner/stats", "Stats")
    assert st.msg is not None
    per = st.msg["extra"]["robots"]
    assert {r: per[r]["goal_id"] for r in ROBOTS} == {r: f"g-{r}" for r in ROBOTS}, per
    assert "r9" not in per and paths.latest("r9") is None


def test_the_lower_ranked_of_two_robots_meeting_head_on_is_sent_to_the_bay_and_then_on(
    router, bus, procs
):
    """worlds/corridor_bay.yaml's corridor as a grid: r1 drives east along it (its nav state,
    pose and path published here, as its navigator and localiser would), r2 at the dead east
    end asks for a path west. r2 gets a give-way path into the bay, on its own path key too;
    a plain query (no robot named) and r1 itself are planned as always; once r1 has gone by,
    the planner sends r2 its path to the goal by itself."""
    from tests.unit.test_planner_yielding import BAY, nav_state
    from tests.unit.test_planner_yielding import path as path_msg

    grid = GridMap(BAY.occ.copy(), BAY.resolution_m, BAY.origin_xy_m, version=1)
    MapServer(bus, grid)
    paths = FleetPaths(bus)
    fleet = ["--set", f"site={SITE}", "--set", 'robots=["r1","r2"]']
    planner = procs(PY, "-m", "services.planner", "serve", *bus_args(router), *fleet)
    planner.wait_for("map version 1 loaded", 30)
    r1_way = [[0.6, 0.6], [6.2, 0.6]]

    def r1_at(x: float) -> None:
        bus.publish("kinbot/r1/pose", "PoseEstimate", pose(x, 0.6))
        bus.publish("kinbot/r1/nav/state", "NavState", nav_state("driving", "g1"))
        bus.publish("kinbot/r1/path", "Path", path_msg(r1_way, "g1"))

    def ask(robot: str, start: list[float], goal_xy: list[float]) -> dict[str, Any]:
        req = {"start": start, "goal": goal_xy, "goal_id": "g2", "robot": robot}
        (r,) = bus.get(f"kinbot/site/{SITE}/plan", "Path", req, "PlanRequest", 10.0)
        assert r.msg is not None and r.msg["status"] == "OK", (r.error, r.msg)
        return r.msg

    def gives_way() -> bool:
        r1_at(0.6)
        return bool(ask("r2", [6.4, 0.6], [0.8, 0.6]).get("yield_to"))

    assert wait_until(gives_way, 20, 0.2)  # once r1's messages have reached the planner
    p = ask("r2", [6.4, 0.6], [0.8, 0.6])
    (x, y) = p["waypoints"][-1]
    assert p["yield_to"] == "r1" and 4.2 < x < 5.7 and y >= 1.3, p
    assert "giving way to r1" in p["message"]
    assert not ask("", [6.4, 0.6], [0.8, 0.6]).get("yield_to")  # a tool's plan
    assert not ask("r1", [0.6, 0.6], [6.2, 0.6]).get("yield_to")  # r1 ranks first
    # r2's goal: the planner publishes its give-way path, r2 drives there and waits
    bus.publish("kinbot/r2/pose", "PoseEstimate", pose(6.4, 0.6))
    bus.publish("kinbot/r2/goal", "Goal", goal("g2", 0.8, 0.6))
    assert wait_until(lambda: (paths.latest("r2") or {}).get("yield_to") == "r1", 20, 0.2)
    spot = paths.latest("r2")["waypoints"][-1]  # type: ignore[index]
    bus.publish("kinbot/r2/pose", "PoseEstimate", pose(*spot))
    bus.publish("kinbot/r2/nav/state", "NavState", nav_state("replanning", "g2"))
    time.sleep(1.5)  # three give-way checks with r1 still west of the bay: r2 keeps waiting
    assert paths.latest("r2").get("yield_to") == "r1"  # type: ignore[union-attr]

    def sent_on() -> bool:
        r1_at(6.0)  # gone by
        bus.publish("kinbot/r2/nav/state", "NavState", nav_state("replanning", "g2"))
        last = paths.latest("r2")
        return last is not None and last["status"] == "OK" and not last.get("yield_to")

    assert wait_until(sent_on, 20, 0.2), paths.latest("r2")
    on = paths.latest("r2")
    assert on is not None and on["waypoints"][-1] == [0.8, 0.6]
    (st,) = bus.get("kinbot/r1/planner/stats", "Stats")
    assert st.msg is not None and st.msg["extra"]["gone_by"] >= 1, st.msg
