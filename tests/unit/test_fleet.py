"""A fleet on one site: robot names, where the simulator starts each robot, every robot visible
to the others' cameras and solid to their footprints, the launch's per-robot instances and the
ACL that keeps each robot's nodes to that robot's keys."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from common.errors import ConfigError
from common.fleet import parse_robots
from services.launch.acl import EGRESS, INGRESS, access_control, allowed, users_rights
from services.launch.bringup import children
from services.launch.graph import load_profile
from services.sim.actors import RobotBody
from services.sim.fleet import fleet_poses
from services.sim.kinect import Intrinsics, VirtualKinect
from services.sim.world import WorldError, build_world, load_world
from services.sim.world_collision import CollisionChecker

VALUES = {
    "router": "tcp/127.0.0.1:7447",
    "robot": "r1",
    "site": "lab",
    "world": "w.yaml",
    "map": "maps/m",
    "state": "runs/state",
    "recording": "runs/up.mcap",
}


def test_robot_names_from_a_list_or_a_count_and_bad_ones_refused():
    assert parse_robots("r1,r2, r3") == ["r1", "r2", "r3"]
    assert parse_robots("3") == ["r1", "r2", "r3"]
    for bad in ("", "0", "r1,r1", "R1", "sim", "site", "r-1"):
        with pytest.raises(ConfigError):
            parse_robots(bad)


def test_a_world_lists_its_robots_and_a_world_without_a_list_has_none():
    fleet = load_world("fleet")
    assert [n for n, _ in fleet.robots] == ["r1", "r2", "r3"]
    assert fleet.robots[1][1] == pytest.approx((6.5, 2.6, math.radians(-90)))
    assert load_world("default").robots == ()


def test_robots_the_world_does_not_place_start_one_ahead_of_the_other():
    w = load_world("default")
    placed = fleet_poses(w, ["r1", "r2", "r3"], w.start_pose)  # type: ignore[arg-type]
    assert [p for _, p in placed] == [(1.0, 0.8, 0.0), (1.8, 0.8, 0.0), (2.6, 0.8, 0.0)]
    fleet = load_world("fleet")
    assert dict(fleet_poses(fleet, ["r3"], (0, 0, 0)))["r3"] == pytest.approx((9.0, 0.8, 0.0))


def test_robots_starting_on_each_other_are_a_world_error():
    w = load_world("default")
    with pytest.raises(WorldError, match=r"robot r1 starts at \(1.00, 0.80\) touching robot r2"):
        fleet_poses(w, ["r1", "r2"], w.start_pose, spacing_m=0.2)  # type: ignore[arg-type]
    data = {
        "floor": {"outline": [[0, 0], [4, 0], [4, 4], [0, 4]]},
        "robots": [{"name": "sim", "start_pose": [1, 1, 0]}],
    }
    with pytest.raises(WorldError, match="'sim' is taken"):
        build_world(data)


def test_another_robot_is_seen_by_the_camera_and_touching_it_is_a_collision():
    w = load_world("default")
    r2 = (2.0, 0.8, math.pi)  # facing r1, 1 m ahead of it
    view = dataclasses.replace(w, actors=(RobotBody("r2", lambda: r2),))
    kinect = VirtualKinect(view, Intrinsics.kinect(160), seed=0)
    alone = VirtualKinect(w, Intrinsics.kinect(160), seed=0)
    # the centre pixel, at the camera's height (0.25 m) below r2's top (0.28 m)
    seen = kinect.render(1.0, 0.8, 0.0, 0.0)["depth_mm"][60, 80]
    empty = alone.render(1.0, 0.8, 0.0, 0.0)["depth_mm"][60, 80]
    # r2's front edge is 0.30 m ahead of its centre, towards r1: 0.70 m away
    assert seen == pytest.approx(700, abs=15), seen
    assert empty == 0 or empty > 4000, empty  # the corridor's far end, or beyond range
    checker = CollisionChecker(view)
    assert [h.group for h in checker.check(1.5, 0.8, 0.0, 0.0)] == ["robot"]
    assert checker.check(1.0, 0.8, 0.0, 0.0) == []


def test_one_robot_launches_every_node_once_under_its_own_name():
    kids = children(load_profile("all-in-one"), VALUES)
    assert [c.name for c in kids] == [n.name for n in load_profile("all-in-one").start_order()]
    nav = next(c for c in kids if c.name == "navigator")
    assert "state_dir=runs/state/navigator" in nav.argv and "--robots" not in " ".join(nav.argv)


def test_a_fleet_runs_each_per_robot_node_once_per_robot_with_its_own_keys_and_state():
    kids = {c.name: c for c in children(load_profile("all-in-one"), {**VALUES, "robots": "r1,r2"})}
    per_robot = ("depth_capture", "motor_gateway", "localiser", "obstacle_watch", "navigator")
    for node in per_robot:
        assert node not in kids
        for r in ("r1", "r2"):
            argv = kids[f"{node}@{r}"].argv
            assert argv[argv.index("--robot") + 1] == r
    assert "state_dir=runs/state/r2/navigator" in kids["navigator@r2"].argv
    assert set(kids["navigator@r2"].needs) == {
        "planner",
        "localiser@r2",
        "motor_gateway@r2",
        "obstacle_watch@r2",
    }
    # each robot's localiser told the others, and capped to 5 Hz of their poses
    for me, peer in (("r1", "r2"), ("r2", "r1")):
        argv = kids[f"localiser@{me}"].argv
        assert f"peers={json.dumps([peer])}" in argv
        assert f'"key_expr": "kinbot/{peer}/pose", "freq": 5' in " ".join(argv)
    # one robot: no peers, no peer's key
    one = {c.name: c for c in children(load_profile("all-in-one"), VALUES)}
    assert not any(a.startswith("peers=") for a in one["localiser"].argv)
    assert "/pose" not in " ".join(one["localiser"].argv)
    # the site's nodes once, told the fleet
    for site in ("sim", "planner"):
        assert f"robots={json.dumps(['r1', 'r2'])}" in kids[site].argv
    exclude = [a for a in kids["recorder"].argv if a.startswith("exclude=")][-1]
    assert json.loads(exclude.removeprefix("exclude=")) == [
        "kinbot/sim/r1/depth",
        "kinbot/sim/r2/depth",
    ]
    # and subscribes to every robot's keys, so no robot's raw depth reaches it
    subscribe = [a for a in kids["recorder"].argv if a.startswith("subscribe=")][-1]
    exprs = json.loads(subscribe.removeprefix("subscribe="))
    for r in ("r1", "r2"):
        assert f"kinbot/{r}/**" in exprs and f"kinbot/sim/{r}/truth/**" in exprs
    assert not any("depth" in e and "sim" in e for e in exprs)


def test_a_fleets_acl_keeps_each_robots_nodes_to_that_robots_keys():
    users = ["navigator", "planner", "sim", "localiser"]
    acl = access_control(
        users_rights(users, {"robot": "r1", "site": "lab"}, ["r1", "r2", "r3"]), None, None
    )
    put = "put"
    # a localiser reads the other robots' poses (to leave them out of its scans), writes its own
    sub = "declare_subscriber"
    assert allowed(acl, "localiser@r1", sub, INGRESS, "kinbot/r2/pose")
    assert allowed(acl, "localiser@r1", sub, INGRESS, "kinbot/r3/pose")
    assert not allowed(acl, "localiser@r1", sub, INGRESS, "kinbot/r2/scan")
    assert allowed(acl, "localiser@r1", put, INGRESS, "kinbot/r1/pose")
    assert not allowed(acl, "localiser@r1", put, INGRESS, "kinbot/r2/pose")
    assert allowed(acl, "navigator@r2", put, INGRESS, "kinbot/r2/motor/cmd")
    assert not allowed(acl, "navigator@r2", put, INGRESS, "kinbot/r1/motor/cmd")
    assert allowed(acl, "navigator@r2", "liveliness_token", INGRESS, "kinbot/r2/health/navigator")
    assert not allowed(acl, "navigator", put, INGRESS, "kinbot/r1/motor/cmd")  # no such user
    for r in ("r1", "r2"):
        assert allowed(acl, "planner", "declare_subscriber", INGRESS, f"kinbot/{r}/goal")
        assert allowed(acl, "planner", put, INGRESS, f"kinbot/{r}/path")
        assert allowed(acl, "sim", put, INGRESS, f"kinbot/sim/{r}/truth")
    assert allowed(acl, "planner", "liveliness_token", INGRESS, "kinbot/r1/health/planner")
    assert not allowed(acl, "planner", "liveliness_token", INGRESS, "kinbot/r2/health/planner")
    assert not allowed(acl, "planner", put, EGRESS, "kinbot/r2/motor/cmd")
