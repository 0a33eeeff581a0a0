"""The split routers' ACL against the process graph: every node's declared outputs, inputs,
queries and answers are allowed, anything undeclared is denied, people get exactly their rights,
and the link between the routers carries what crosses it."""

from __future__ import annotations

import pytest

from services.launch.acl import EGRESS, INGRESS, allowed
from services.launch.certs import PEOPLE, ROUTERS, side_users
from services.launch.graph import fill as fill_key
from services.launch.graph import load_graph
from services.launch.zconfig import router_acl

NODES, SHARED = load_graph()
VALUES = {"robot": "r1", "site": "lab"}
ACLS = {side: router_acl(side, **VALUES) for side in ROUTERS}


def fill(keys) -> set[str]:
    return {f for k in keys for f in fill_key(k, VALUES)}


def produced(name: str) -> set[str]:
    return fill([*NODES[name].outputs(), *(k for k, ns in SHARED.items() if name in ns)])


def every_user() -> list[tuple[str, str]]:
    return [(side, user) for side in ROUTERS for user in side_users(side)]


# concrete keys a wildcard declaration stands for (the recorder's and people's kinbot/**)
SAMPLE = "kinbot/r1/sample/key"


def concrete(key: str) -> str:
    return key.replace("**", "sample/key").replace("*", "sample")


@pytest.mark.parametrize(("side", "user"), every_user())
def test_every_declared_output_input_query_and_answer_is_allowed(side: str, user: str) -> None:
    acl, node = ACLS[side], NODES[user]
    for key in produced(user):
        assert allowed(acl, user, "put", INGRESS, key), (user, key)
    for key in fill(node.keys("subscribes")):
        assert allowed(acl, user, "declare_subscriber", INGRESS, key), (user, key)
        assert allowed(acl, user, "put", EGRESS, concrete(key)), (user, key)
    for key in fill(node.keys("answers")):
        assert allowed(acl, user, "declare_queryable", INGRESS, key), (user, key)
        assert allowed(acl, user, "query", EGRESS, key), (user, key)
        assert allowed(acl, user, "reply", INGRESS, key), (user, key)
    for key in fill(node.keys("queries")):
        assert allowed(acl, user, "query", INGRESS, concrete(key)), (user, key)
        assert allowed(acl, user, "reply", EGRESS, concrete(key)), (user, key)
    for key in fill(node.watches):
        assert allowed(acl, user, "declare_liveliness_subscriber", INGRESS, key), (user, key)
        assert allowed(acl, user, "liveliness_token", EGRESS, concrete(key)), (user, key)
    if not node.external:  # what every service declares (common/service.py)
        assert allowed(acl, user, "liveliness_token", INGRESS, f"kinbot/r1/health/{user}")
        assert allowed(acl, user, "declare_queryable", INGRESS, f"kinbot/r1/{user}/stats")
        # the console's and people's query of every service's stats at once reaches it
        assert allowed(acl, user, "query", EGRESS, "kinbot/r1/*/stats")


@pytest.mark.parametrize(("side", "user"), every_user())
def test_a_key_the_node_does_not_produce_is_denied(side: str, user: str) -> None:
    acl = ACLS[side]
    others = {k for n in NODES for k in produced(n)} - produced(user)
    assert others
    for key in others | {SAMPLE, "elsewhere/key"}:
        assert not allowed(acl, user, "put", INGRESS, key), (user, key)
        assert not allowed(acl, user, "delete", INGRESS, key), (user, key)
    assert not allowed(acl, user, "liveliness_token", INGRESS, "kinbot/r1/health/somebody")
    answered = {k for n in NODES.values() for k in fill(n.keys("answers"))}
    for key in answered - fill(NODES[user].keys("answers")):
        assert not allowed(acl, user, "declare_queryable", INGRESS, key), (user, key)


def test_people_set_goals_pose_hints_and_relocalise_and_read_everything_nothing_else() -> None:
    events = fill(NODES[PEOPLE].keys("events"))
    assert {"kinbot/r1/goal", "kinbot/r1/pose/hint", "kinbot/r1/pose/global"} <= events
    for acl in ACLS.values():
        for key in events:
            assert allowed(acl, PEOPLE, "put", INGRESS, key), key
        for key in [
            "kinbot/r1/depth",
            "kinbot/r1/scan",
            "kinbot/r1/odom",
            "kinbot/r1/pose",
            "kinbot/r1/motor/cmd",
            "kinbot/r1/path",
            "kinbot/site/lab/map/version",
            "kinbot/sim/r1/depth",
        ]:
            assert not allowed(acl, PEOPLE, "put", INGRESS, key), key
        # reading: every key, every health token, the read-only queryables
        assert allowed(acl, PEOPLE, "declare_subscriber", INGRESS, "kinbot/**")
        assert allowed(acl, PEOPLE, "put", EGRESS, "kinbot/r1/depth")
        assert allowed(acl, PEOPLE, "liveliness_query", INGRESS, "kinbot/r1/health/*")
        assert allowed(acl, PEOPLE, "query", INGRESS, "kinbot/r1/navigator/stats")
        assert allowed(acl, PEOPLE, "query", INGRESS, "kinbot/site/lab/map")
        # a map patch query changes the map: not people's
        assert not allowed(acl, PEOPLE, "query", INGRESS, "kinbot/site/lab/map/patch")
        for key in ["kinbot/r1/pose", "kinbot/r1/health/operator", "kinbot/r1/operator/stats"]:
            assert not allowed(acl, PEOPLE, "declare_queryable", INGRESS, key), key
            assert not allowed(acl, PEOPLE, "liveliness_token", INGRESS, key), key


def test_only_the_navigator_and_the_obstacle_watch_drive_the_motors() -> None:
    may = {
        u
        for side in ROUTERS
        for u in side_users(side)
        if allowed(ACLS[side], u, "put", INGRESS, "kinbot/r1/motor/cmd")
    }
    assert may == set(SHARED["kinbot/{robot}/motor/cmd"])


def test_the_link_carries_what_crosses_it_and_no_more() -> None:
    robot, offboard = ACLS["robot"], ACLS["offboard"]
    # into the robot router from the offboard PC: the navigator's commands, people's goals
    assert allowed(robot, "offboard", "put", INGRESS, "kinbot/r1/motor/cmd")
    assert allowed(robot, "offboard", "put", INGRESS, "kinbot/r1/goal")
    assert allowed(robot, "offboard", "put", INGRESS, "kinbot/r1/pose")
    assert not allowed(robot, "offboard", "put", INGRESS, "kinbot/r1/depth")
    assert not allowed(robot, "offboard", "put", INGRESS, "kinbot/r1/odom")
    # into the offboard router from the robot: depth, odometry; never a pose or a path
    assert allowed(offboard, "robot", "put", INGRESS, "kinbot/r1/depth")
    assert allowed(offboard, "robot", "put", INGRESS, "kinbot/r1/odom")
    assert not allowed(offboard, "robot", "put", INGRESS, "kinbot/r1/pose")
    assert not allowed(offboard, "robot", "put", INGRESS, "kinbot/r1/path")
    # and out: what this side's users send
    assert allowed(offboard, "robot", "put", EGRESS, "kinbot/r1/motor/cmd")
    assert not allowed(offboard, "robot", "put", EGRESS, "kinbot/r1/depth")


@pytest.mark.parametrize("side", ROUTERS)
def test_each_user_and_the_link_is_exactly_one_named_subject(side: str) -> None:
    acl = ACLS[side]
    other = next(s for s in ROUTERS if s != side)
    names = [cn for s in acl["subjects"] for cn in s["cert_common_names"]]
    assert sorted(names) == sorted([*side_users(side), other])
    assert all(s["cert_common_names"] for s in acl["subjects"]), "a wildcard subject"
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert not allowed(acl, "intruder", "declare_subscriber", INGRESS, "kinbot/**")


def test_the_robot_name_scopes_every_key() -> None:
    acl = router_acl("robot", robot="r2", site="lab")
    assert allowed(acl, "depth_capture", "put", INGRESS, "kinbot/r2/depth")
    assert not allowed(acl, "depth_capture", "put", INGRESS, "kinbot/r1/depth")


def test_the_keys_the_recorder_drops_still_reach_it():
    """`drops` is the recorder's choice, not a right withheld: `--record-all` records them
    under the same ACL (on the robot, where the simulator runs)."""
    acl = ACLS["robot"]
    for key in fill(NODES["recorder"].drops):
        assert allowed(acl, "recorder", "put", EGRESS, key), key


def test_a_split_fleets_routers_keep_each_robots_certificates_to_its_keys() -> None:
    robot = router_acl("robot", robot="r2", site="lab", fleet=True)
    assert allowed(robot, "depth_capture@r2", "put", INGRESS, "kinbot/r2/depth")
    assert not allowed(robot, "depth_capture@r1", "put", INGRESS, "kinbot/r1/depth")
    assert not allowed(robot, "depth_capture@r2", "put", INGRESS, "kinbot/r1/depth")
    assert not allowed(robot, "depth_capture", "put", INGRESS, "kinbot/r2/depth")
    assert allowed(robot, "offboard", "put", INGRESS, "kinbot/r2/motor/cmd")
    off = router_acl("offboard", robot="r1", site="lab", robots=["r1", "r2"], fleet=True)
    assert allowed(off, "navigator@r1", "put", INGRESS, "kinbot/r1/motor/cmd")
    assert not allowed(off, "navigator@r1", "put", INGRESS, "kinbot/r2/motor/cmd")
    # each robot router brings in its own robot's keys, and is sent only those (and the site's)
    assert allowed(off, "robot@r2", "put", INGRESS, "kinbot/r2/scan")
    assert not allowed(off, "robot@r2", "put", INGRESS, "kinbot/r1/scan")
    assert allowed(off, "robot@r2", "put", EGRESS, "kinbot/r2/motor/cmd")
    assert not allowed(off, "robot@r2", "put", EGRESS, "kinbot/r1/motor/cmd")
    assert allowed(off, "robot@r1", "put", EGRESS, "kinbot/site/lab/map/version")
    assert not allowed(off, "robot", "put", INGRESS, "kinbot/r1/scan")
