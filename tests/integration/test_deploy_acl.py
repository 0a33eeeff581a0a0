"""The split deployment on loopback: the robot and offboard routers of `deploy/zenoh/`, linked
with user/password authentication, and their ACL (only the navigator drives the motors, only
people set goals), exercised through our own bus and config path.

A message that must be dropped is told apart from a late one by a marker: the sender follows it
with a marker on an allowed key over the same links; once the marker has arrived, the message has
SETTLE_S more to show up (zenoh orders samples per key, not across keys).
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from common.bus import DEPLOY_ZENOH, Bus, open_bus
from common.errors import BusError
from common.waiting import Deadline
from tests.support import PY, Proc, free_port, wait_until

CLIENTS = DEPLOY_ZENOH / "clients"
# zenoh keeps samples in order per key, not across keys: a sample may land a little after the
# marker that followed it (seen: a few ms, up to ~0.3 s for a fragmented depth frame)
SETTLE_S = 1.0
# a refused client retries until its connect timeout (10 s in the client files): fail after 1 s
GIVE_UP = "connect/timeout_ms:1000"
ROBOT_USERS = DEPLOY_ZENOH / "robot-users.txt"
OFFBOARD_USERS = DEPLOY_ZENOH / "offboard-users.txt"


@dataclass
class Split:
    robot: str  # the robot router's local endpoint (robot services)
    robot_lan: str  # its LAN endpoint (the offboard router connects here)
    offboard: str  # the offboard router's local endpoint (offboard services, people)


def _dictionary(path: Path) -> dict[str, str]:
    users = {}
    for line in path.read_text().splitlines():
        if line.strip():
            user, sep, password = line.partition(":")
            assert sep and user and password, f"{path}: bad line {line!r}"
            users[user] = password
    return users


def login(user: str | None, endpoint: str, *cfg: str) -> Bus:
    """A bus opened like a service's: `--config deploy/zenoh/clients/<user>.json5 --connect ...`."""
    config = CLIENTS / f"{user}.json5" if user else None
    return open_bus(endpoint, "r1", config, overrides=cfg)


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Split]:
    logs = tmp_path_factory.mktemp("split")
    robot, lan, off = (f"tcp/127.0.0.1:{free_port()}" for _ in range(3))
    started: list[Proc] = []
    try:
        r = Proc(
            [
                PY,
                "-m",
                "common.router",
                "--config",
                str(DEPLOY_ZENOH / "robot.json5"),
                "--listen",
                robot,
                "--listen",
                lan,
            ],
            logs / "robot.log",
        )
        started.append(r)
        r.wait_for("router listening", 20)
        o = Proc(
            [
                PY,
                "-m",
                "common.router",
                "--config",
                str(DEPLOY_ZENOH / "offboard.json5"),
                "--listen",
                off,
                "--connect",
                lan,
            ],
            logs / "offboard.log",
        )
        started.append(o)
        o.wait_for("router listening", 20)
        yield Split(robot, lan, off)
    finally:
        for p in reversed(started):
            p.stop()


@pytest.fixture
def logins(split: Split) -> Iterator[Callable[..., Bus]]:
    opened: list[Bus] = []

    def open_(user: str | None, endpoint: str, *cfg: str) -> Bus:
        b = login(user, endpoint, *cfg)
        opened.append(b)
        return b

    yield open_
    for b in opened:
        b.close()


def _marker(tx: Bus, rx: Bus) -> Callable[[], None]:
    """Route a fresh marker key from tx to rx now; the returned call sends an end marker and
    returns once it arrived (so everything tx sent before it that rx may see has arrived)."""
    key = f"kinbot/r1/test/marker/{uuid.uuid4().hex}"
    seen = {b"probe": threading.Event(), b"end": threading.Event()}
    rx.subscribe_raw(key, lambda _k, payload: seen[payload].set())

    def until(payload: bytes) -> None:
        deadline = Deadline(15.0)
        while not seen[payload].is_set():
            assert not deadline.expired(), f"marker {payload!r} never crossed"
            tx.transport.put(key, payload)
            seen[payload].wait(0.05)

    until(b"probe")  # rx's earlier subscriptions are routed to tx now
    return lambda: until(b"end")


def arrives(
    tx: Bus, rx: Bus, key: str, schema: str, msg: dict[str, Any], field: str, expect: bool = True
) -> bool:
    """Does `msg` put by tx on `key` reach a subscriber of rx? Waits up to 10 s when it should
    (`expect`), SETTLE_S after the marker when it should not (see the top)."""
    got: list[Any] = []
    rx.subscribe(key, schema, lambda m, _k: got.append(m[field]))
    end = _marker(tx, rx)
    tx.publish(key, schema, msg)
    end()
    return bool(wait_until(lambda: msg[field] in got, timeout_s=10.0 if expect else SETTLE_S))


def _cmd(n: int) -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "id": n, "kind": "forward", "magnitude": 30}


def _goal(name: str) -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "x": 6.0, "y": 3.5, "tolerance_m": 0.2, "id": name}


# ---------------------------------------------------------------- configs


def test_every_zenoh_config_opens(split: Split, router: str) -> None:
    files = sorted(DEPLOY_ZENOH.rglob("*.json5"))
    assert {"robot.json5", "offboard.json5", "router.json5", "client.json5"} <= {
        f.name for f in files
    }
    robot_users, offboard_users = _dictionary(ROBOT_USERS), _dictionary(OFFBOARD_USERS)
    for f in files:
        conf = zenoh.Config.from_file(str(f))
        mode = json.loads(conf.get_json("mode"))
        if mode == "router":
            # the router itself, on a free port and without its upstream link
            conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
            conf.insert_json5("connect/endpoints", "[]")
            zenoh.open(conf).close()
            continue
        assert mode == "client", f
        user = json.loads(conf.get_json("transport/auth/usrpwd/user"))
        if user is None:  # the all-in-one client: the plain router
            targets = [router]
        else:
            password = json.loads(conf.get_json("transport/auth/usrpwd/password"))
            targets = [
                ep
                for ep, users in ((split.robot, robot_users), (split.offboard, offboard_users))
                if users.get(user) == password
            ]
            assert targets, f"{f}: {user}'s password is in no dictionary"
        for ep in targets:
            conf.insert_json5("connect/endpoints", json.dumps([ep]))
            zenoh.open(conf).close()


@pytest.mark.parametrize(
    "name, users", [("robot.json5", ROBOT_USERS), ("offboard.json5", OFFBOARD_USERS)]
)
def test_every_user_has_exactly_one_acl_subject(name: str, users: Path) -> None:
    # a user in no subject could do nothing (default deny); in two, it would get the union
    conf = zenoh.Config.from_file(str(DEPLOY_ZENOH / name))
    subjects = json.loads(conf.get_json("access_control/subjects"))
    named = [u for s in subjects for u in s.get("usernames") or []]
    assert sorted(named) == sorted(_dictionary(users))
    assert all(s.get("usernames") or s.get("zids") for s in subjects), "a wildcard subject"


# ---------------------------------------------------------------- authentication


def test_refuses_unknown_users_and_wrong_passwords(
    split: Split, logins: Callable[..., Bus]
) -> None:
    for ep in (split.robot, split.offboard):
        with pytest.raises(BusError):
            logins(None, ep, GIVE_UP)  # no credentials at all
        with pytest.raises(BusError):
            logins("operator", ep, GIVE_UP, "transport/auth/usrpwd/password:wrong-password")
        with pytest.raises(BusError):
            logins("operator", ep, GIVE_UP, "transport/auth/usrpwd/user:intruder")
        # the documented --cfg scheme logs in from the plain client config
        logins(
            None,
            ep,
            "transport/auth/usrpwd/user:operator",
            "transport/auth/usrpwd/password:demo-operator-not-secret",
        )
    with pytest.raises(BusError):
        logins("navigator", split.robot, GIVE_UP)  # an offboard user is not known to the robot


def test_robot_router_refuses_offboard_router_with_wrong_password(split: Split) -> None:
    # the offboard router's own login (offboard.json5), opened as a client so a refusal is an error
    def offboard_login(*cfg: str) -> Bus:
        return open_bus(
            split.robot_lan,
            config=DEPLOY_ZENOH / "offboard.json5",
            overrides=["listen/endpoints:[]", *cfg],
            mode="client",
        )

    offboard_login().close()
    with pytest.raises(BusError):
        offboard_login(GIVE_UP, "transport/auth/usrpwd/password:not-the-password")


# ---------------------------------------------------------------- data across the link


def test_robot_data_reaches_offboard_and_back(split: Split, logins: Callable[..., Bus]) -> None:
    depth_capture = logins("depth_capture", split.robot)
    motor_gateway = logins("motor_gateway", split.robot)
    obstacle_watch = logins("obstacle_watch", split.robot)
    localiser = logins("localiser", split.offboard)
    tools = logins("tools", split.offboard)

    depth = np.random.default_rng(9).integers(0, 6000, (240, 320), dtype=np.uint16)
    frame = {
        "stamp_ns": time.time_ns(),
        "seq": 4,
        "frame_id": "kinect",
        "width": 320,
        "height": 240,
        "fx": 262.5,
        "fy": 262.5,
        "cx": 160.0,
        "cy": 120.0,
        "depth_mm": depth,
        "min_range_m": 0.5,
        "max_range_m": 5.5,
        "mount": {"height_m": 0.25, "forward_m": 0.1, "pitch_rad": 0.0},
    }
    frames: list[dict[str, Any]] = []
    localiser.subscribe("kinbot/r1/depth", "DepthFrame", lambda m, _k: frames.append(m))
    odom = {
        "stamp_ns": time.time_ns(),
        "seq": 11,
        "x": 1.0,
        "y": 2.0,
        "theta": 0.5,
        "left_m": 3.0,
        "right_m": 3.1,
        "moving": True,
    }
    assert arrives(depth_capture, localiser, "kinbot/r1/depth", "DepthFrame", frame, "seq")
    # arrives() watched its own subscriber; this one's callback may run a moment later
    assert wait_until(lambda: bool(frames), timeout_s=5.0)
    assert np.array_equal(frames[0]["depth_mm"], depth)
    assert arrives(motor_gateway, localiser, "kinbot/r1/odom", "Odometry", odom, "seq")

    pose = {
        "stamp_ns": time.time_ns(),
        "x": 1.0,
        "y": 2.0,
        "theta": 0.5,
        "cov": [0.0] * 9,
        "converged": True,
        "confidence": 0.9,
        "particles": 500,
        "mode": "tracking",
    }
    assert arrives(localiser, obstacle_watch, "kinbot/r1/pose", "PoseEstimate", pose, "particles")

    # a robot service's stats queryable and liveliness token, seen from the offboard PC
    stats = {
        "stamp_ns": time.time_ns(),
        "service": "motor_gateway",
        "robot": "r1",
        "uptime_s": 1.0,
        "messages_in": 3,
        "messages_out": 2,
        "rejected": 0,
        "errors": 0,
        "rejected_by_reason": {},
        "last_latency_ms": 0.5,
    }
    motor_gateway.queryable("kinbot/r1/motor_gateway/stats", "Stats", lambda _r, _k, _p: stats)
    token = motor_gateway.token("kinbot/r1/health/motor_gateway")
    _marker(motor_gateway, tools)  # the queryable's declaration has crossed the link
    replies = tools.get("kinbot/r1/motor_gateway/stats", "Stats")
    assert [r.msg["messages_in"] for r in replies if r.msg] == [3]
    assert wait_until(
        lambda: tools.alive("kinbot/r1/health/*") == ["kinbot/r1/health/motor_gateway"]
    )
    token.undeclare()


# ---------------------------------------------------------------- access control


def test_only_the_navigator_drives_the_motors(split: Split, logins: Callable[..., Bus]) -> None:
    motor_gateway = logins("motor_gateway", split.robot)
    key = "kinbot/r1/motor/cmd"
    senders = {
        ("navigator", split.offboard): True,
        ("tools", split.offboard): False,
        ("operator", split.offboard): False,
        ("planner", split.offboard): False,
        ("obstacle_watch", split.robot): True,  # its local "pause" safety stop
        ("depth_capture", split.robot): False,
        ("tools", split.robot): False,
    }
    for n, ((user, ep), allowed) in enumerate(senders.items()):
        tx = logins(user, ep)
        got = arrives(tx, motor_gateway, key, "MotionCommand", _cmd(n), "id", allowed)
        assert got is allowed, f"{user}@{ep}"


def test_only_people_set_goals(split: Split, logins: Callable[..., Bus]) -> None:
    # (the receiver is not a sender: a session's own subscribers get its puts before any router)
    planner = logins("planner", split.offboard)
    key = "kinbot/r1/goal"
    senders = {
        ("operator", split.offboard): True,
        ("tools", split.robot): True,  # across the link
        ("navigator", split.offboard): False,
        ("map_store", split.offboard): False,
        ("motor_gateway", split.robot): False,
    }
    for (user, ep), allowed in senders.items():
        tx = logins(user, ep)
        got = arrives(tx, planner, key, "Goal", _goal(f"{user}@{ep}"), "id", allowed)
        assert got is allowed, f"{user}@{ep}"
