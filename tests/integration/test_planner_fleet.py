"""One site planner for a fleet, as a real process over a loopback router: each robot's goal is
planned from that robot's own pose and published on that robot's path key; a robot it does not
serve gets nothing."""

from __future__ import annotations

import json
import threading
from typing import Any

from common.bus import Bus
from common.gridmap import load_map_server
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
