"""The split deployment on loopback: the robot and offboard routers (services.launch.router: the
templates of deploy/zenoh/ + generated certificates + the ACL generated from the graph), linked
over mutual TLS, exercised through our own bus and config path.

A refused message is told apart from a late one by the router's log: zenoh decides at the
router the message enters, and the router logs each refusal (common/acl_log.py) before it drops
the message, so once the line is there the message can never arrive.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from common.bus import DEPLOY_ZENOH, Bus, ZenohTransport, open_bus, zenoh_config
from common.errors import BusError
from services.launch import certs
from services.launch.zconfig import CLIENT_TEMPLATE, client_path, router_path, write_configs
from tests.support import PY, Proc, free_port, wait_until

# a refused client retries until its connect timeout (10 s in the client template): fail after 1 s
GIVE_UP = "connect/timeout_ms:1000"


@dataclass
class Split:
    robot: str  # the robot router's local endpoint (robot services)
    robot_lan: str  # its link endpoint (the offboard router connects here)
    offboard: str  # the offboard router's local endpoint (offboard services, people)
    secrets: Path
    routers: dict[str, Proc]  # "robot", "offboard"

    def router_of(self, endpoint: str) -> Proc:
        return self.routers["robot" if endpoint in (self.robot, self.robot_lan) else "offboard"]


def _tls(endpoint: str) -> str:
    return f"tls/127.0.0.1:{endpoint}"


@pytest.fixture(scope="module")
def secrets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("secrets")
    certs.init(root, robot_addresses=["127.0.0.1"])
    write_configs(root)
    return root


@pytest.fixture(scope="module")
def split(secrets: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Split]:
    logs = tmp_path_factory.mktemp("split")
    robot, lan, off = (_tls(str(free_port())) for _ in range(3))
    router = [PY, "-m", "services.launch.router"]
    started: dict[str, Proc] = {}
    try:
        started["robot"] = Proc(
            [*router, "robot", "--secrets", str(secrets), "--listen", robot, "--listen", lan],
            logs / "robot.log",
        )
        started["robot"].wait_for("router listening", 20)
        started["offboard"] = Proc(
            [*router, "offboard", "--secrets", str(secrets), "--listen", off, "--connect", lan],
            logs / "offboard.log",
        )
        started["offboard"].wait_for("router listening", 20)
        split = Split(robot, lan, off, secrets, started)
        # the link is up once a robot service's health token is seen from the offboard PC
        probe, people = login(split, "sim", robot), login(split, "operator", off)
        token = probe.token("kinbot/r1/health/sim")
        assert wait_until(lambda: people.alive("kinbot/r1/health/sim") != [], 20)
        token.undeclare()
        probe.close()
        people.close()
        yield split
    finally:
        for p in reversed(started.values()):
            p.stop()


def login(split: Split, user: str, endpoint: str, *cfg: str) -> Bus:
    """A bus opened like a service's: `--config <secrets>/clients/<user>.json5 --connect ...`."""
    return open_bus(endpoint, "r1", client_path(split.secrets, user), overrides=cfg)


@pytest.fixture
def logins(split: Split) -> Iterator[Callable[..., Bus]]:
    opened: list[Bus] = []

    def open_(user: str, endpoint: str, *cfg: str) -> Bus:
        b = login(split, user, endpoint, *cfg)
        opened.append(b)
        return b

    yield open_
    for b in opened:
        b.close()


def arrives(tx: Bus, rx: Bus, key: str, schema: str, msg: dict[str, Any], field: str) -> bool:
    """Does `msg`, put by tx on `key` (again until it is seen, as rx's subscription may take a
    moment to be routed), reach a subscriber of rx within 10 s?"""
    got: list[Any] = []
    seen = threading.Event()

    def on(m: dict[str, Any], _k: str) -> None:
        got.append(m[field])
        if m[field] == msg[field]:
            seen.set()

    rx.subscribe(key, schema, on)
    for _ in range(100):
        tx.publish(key, schema, msg)
        if seen.wait(0.1):
            return True
    return False


def refused(
    split: Split,
    user: str,
    endpoint: str,
    tx: Bus,
    rx: Bus,
    key: str,
    schema: str,
    msg: dict[str, Any],
    field: str,
) -> bool:
    """Put `msg` from tx; True once the router tx is connected to logged the refusal (its log
    names `user`), with rx's subscriber never having seen it."""
    got: list[Any] = []
    rx.subscribe(key, schema, lambda m, _k: got.append(m[field]))
    router = split.router_of(endpoint)
    line = f"access control refused Put (ingress) on {key} for {user} "
    before = router.output().count(line)
    tx.publish(key, schema, msg)
    logged = wait_until(lambda: router.output().count(line) > before, timeout_s=10.0)
    return bool(logged) and msg[field] not in got


def _cmd(n: int) -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "id": n, "kind": "forward", "magnitude": 30}


def _goal(name: str) -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "x": 6.0, "y": 3.5, "tolerance_m": 0.2, "id": name}


def _pose(particles: int) -> dict[str, Any]:
    return {
        "stamp_ns": time.time_ns(),
        "x": 1.0,
        "y": 2.0,
        "theta": 0.5,
        "cov": [0.0] * 9,
        "converged": True,
        "confidence": 0.9,
        "particles": particles,
        "mode": "tracking",
    }


# ---------------------------------------------------------------- configs


def test_every_zenoh_config_opens(split: Split) -> None:
    for template in ("robot.json5", "offboard.json5", "router.json5", "client.json5"):
        assert (DEPLOY_ZENOH / template).exists(), template
    assert CLIENT_TEMPLATE.exists()
    zenoh.Config.from_file(str(DEPLOY_ZENOH / "client.json5"))  # the all-in-one client
    for side in certs.ROUTERS:
        conf = zenoh.Config.from_file(str(router_path(split.secrets, side)))
        # the router itself, on a free port and without its upstream link
        conf.insert_json5("listen/endpoints", json.dumps([_tls(str(free_port()))]))
        conf.insert_json5("connect/endpoints", "[]")
        zenoh.open(conf).close()
        assert json.loads(conf.get_json("access_control/enabled"))
        for user in certs.side_users(side):
            ep = split.robot if side == "robot" else split.offboard
            login(split, user, ep).close()


def test_secret_files_are_private_and_not_in_the_repository(split: Split) -> None:
    for path in split.secrets.rglob("*"):
        if path.is_file():
            assert path.stat().st_mode & 0o077 == 0, path
    assert "/deploy/secrets/" in (DEPLOY_ZENOH.parents[1] / ".gitignore").read_text()
    for f in DEPLOY_ZENOH.rglob("*"):
        if f.is_file():
            assert "password" not in f.read_text().lower(), f


# ---------------------------------------------------------------- authentication


def test_a_client_without_a_certificate_or_of_another_ca_cannot_connect(
    split: Split, tmp_path: Path
) -> None:
    no_cert = [  # a client that offers none (mTLS off on its side): the router must refuse it
        "transport/link/tls/enable_mtls:false",
        "transport/link/tls/connect_certificate:null",
        "transport/link/tls/connect_private_key:null",
    ]
    rogue = tmp_path / "rogue"
    certs.init(rogue, robot_addresses=["127.0.0.1"])
    write_configs(rogue)
    for ep in (split.robot_lan, split.robot, split.offboard):
        attempts = {
            # the CA's root but no certificate of its own: the TLS handshake is refused
            "no certificate": zenoh_config(
                client_path(split.secrets, "operator"), ep, overrides=[GIVE_UP, *no_cert]
            ),
            # a well-formed certificate and key, signed by another CA
            "another CA": zenoh_config(client_path(rogue, "operator"), ep, overrides=[GIVE_UP]),
            # plain tcp/ on a TLS listener
            "plain tcp": zenoh_config(
                DEPLOY_ZENOH / "client.json5", ep.replace("tls/", "tcp/"), overrides=[GIVE_UP]
            ),
        }
        for what, conf in attempts.items():  # each config is valid: only the session fails
            with pytest.raises(BusError):
                ZenohTransport(conf).close()
                pytest.fail(f"{what} connected to {ep}")
    # the real operator logs in everywhere
    for ep in (split.robot_lan, split.robot, split.offboard):
        login(split, "operator", ep).close()


def test_the_robot_router_refuses_a_router_of_another_ca(split: Split, tmp_path: Path) -> None:
    rogue = tmp_path / "rogue"
    certs.init(rogue, robot_addresses=["127.0.0.1"])
    write_configs(rogue)

    def link(root: Path) -> None:
        open_bus(
            split.robot_lan,
            config=router_path(root, "offboard"),
            overrides=["listen/endpoints:[]", GIVE_UP],
            mode="client",
        ).close()

    link(split.secrets)
    with pytest.raises(BusError):
        link(rogue)


# ---------------------------------------------------------------- data across the link


def test_robot_data_reaches_offboard_and_back(split: Split, logins: Callable[..., Bus]) -> None:
    depth_capture = logins("depth_capture", split.robot)
    motor_gateway = logins("motor_gateway", split.robot)
    obstacle_watch = logins("obstacle_watch", split.robot)
    localiser = logins("localiser", split.offboard)
    people = logins("operator", split.offboard)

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
    people.subscribe("kinbot/r1/depth", "DepthFrame", lambda m, _k: frames.append(m))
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
    assert arrives(depth_capture, people, "kinbot/r1/depth", "DepthFrame", frame, "seq")
    assert wait_until(lambda: bool(frames), timeout_s=5.0)
    assert np.array_equal(frames[0]["depth_mm"], depth)
    assert arrives(motor_gateway, localiser, "kinbot/r1/odom", "Odometry", odom, "seq")
    assert arrives(
        localiser, obstacle_watch, "kinbot/r1/pose", "PoseEstimate", _pose(7), "particles"
    )

    # a robot service's stats queryable and health token, seen by people on the offboard PC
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

    def asked() -> list[int]:
        replies = people.get("kinbot/r1/motor_gateway/stats", "Stats", timeout_s=1.0)
        return [r.msg["messages_in"] for r in replies if r.msg]

    assert wait_until(lambda: asked() == [3], timeout_s=10.0)
    assert wait_until(
        lambda: people.alive("kinbot/r1/health/*") == ["kinbot/r1/health/motor_gateway"]
    )
    token.undeclare()


# ---------------------------------------------------------------- access control


def test_a_user_cannot_put_a_key_its_node_does_not_produce(
    split: Split, logins: Callable[..., Bus]
) -> None:
    localiser = logins("localiser", split.offboard)
    obstacle_watch = logins("obstacle_watch", split.robot)
    depth_capture = logins("depth_capture", split.robot)
    # a fake pose from the depth capture is refused by the robot router and never crosses
    assert refused(
        split,
        "depth_capture",
        split.robot,
        depth_capture,
        localiser,
        "kinbot/r1/pose",
        "PoseEstimate",
        _pose(13),
        "particles",
    )
    # while the localiser's own pose reaches the robot
    assert arrives(
        localiser, obstacle_watch, "kinbot/r1/pose", "PoseEstimate", _pose(14), "particles"
    )


def test_only_the_navigator_and_the_obstacle_watch_drive_the_motors(
    split: Split, logins: Callable[..., Bus]
) -> None:
    motor_gateway = logins("motor_gateway", split.robot)
    key = "kinbot/r1/motor/cmd"
    for n, (user, ep) in enumerate(
        [("navigator", split.offboard), ("obstacle_watch", split.robot)]
    ):
        assert arrives(logins(user, ep), motor_gateway, key, "MotionCommand", _cmd(n), "id"), user
    for n, (user, ep) in enumerate(
        [
            ("operator", split.offboard),
            ("planner", split.offboard),
            ("depth_capture", split.robot),
            ("operator", split.robot),
            ("console", split.offboard),  # its Stop is the stop key, not a motor command
        ],
        start=10,
    ):
        tx = logins(user, ep)
        assert refused(split, user, ep, tx, motor_gateway, key, "MotionCommand", _cmd(n), "id"), (
            f"{user}@{ep}"
        )


def test_people_set_goals_and_nobody_else(split: Split, logins: Callable[..., Bus]) -> None:
    planner = logins("planner", split.offboard)
    key = "kinbot/r1/goal"
    for user, ep in [("operator", split.offboard), ("operator", split.robot)]:
        assert arrives(logins(user, ep), planner, key, "Goal", _goal(f"{user}@{ep}"), "id")
    for user, ep in [
        ("navigator", split.offboard),
        ("map_store", split.offboard),
        ("motor_gateway", split.robot),
    ]:
        tx = logins(user, ep)
        assert refused(split, user, ep, tx, planner, key, "Goal", _goal(f"{user}@{ep}"), "id")


def test_people_and_the_console_stop_the_robot_and_nobody_else(
    split: Split, logins: Callable[..., Bus]
) -> None:
    motor_gateway = logins("motor_gateway", split.robot)
    key = "kinbot/r1/stop"

    def stop(by: str) -> dict:
        return {"hold": True, "by": by}

    for user, ep in [("operator", split.offboard), ("console", split.offboard)]:
        assert arrives(logins(user, ep), motor_gateway, key, "OperatorStop", stop(user), "by"), user
    for user, ep in [("planner", split.offboard), ("depth_capture", split.robot)]:
        tx = logins(user, ep)
        assert refused(split, user, ep, tx, motor_gateway, key, "OperatorStop", stop(user), "by")


def test_people_cannot_publish_sensor_data_or_poses(
    split: Split, logins: Callable[..., Bus]
) -> None:
    localiser = logins("localiser", split.offboard)
    people = logins("operator", split.robot)
    odom = {
        "stamp_ns": time.time_ns(),
        "seq": 5,
        "x": 0.0,
        "y": 0.0,
        "theta": 0.0,
        "left_m": 0.0,
        "right_m": 0.0,
        "moving": False,
    }
    assert refused(
        split, "operator", split.robot, people, localiser, "kinbot/r1/odom", "Odometry", odom, "seq"
    )
    assert refused(
        split,
        "operator",
        split.robot,
        people,
        localiser,
        "kinbot/r1/pose",
        "PoseEstimate",
        _pose(21),
        "particles",
    )


def test_a_rotated_user_connects_with_its_new_key_and_the_others_keep_working(
    split: Split, logins: Callable[..., Bus]
) -> None:
    old_key = certs.Files(split.secrets).key("planner").read_bytes()
    certs.rotate(split.secrets, "planner")  # the routers keep running: same CA
    assert certs.Files(split.secrets).key("planner").read_bytes() != old_key
    planner = logins("planner", split.offboard)
    people = logins("operator", split.robot)
    assert arrives(people, planner, "kinbot/r1/goal", "Goal", _goal("after rotation"), "id")
    logins("navigator", split.offboard)  # untouched users log in as before
    logins("motor_gateway", split.robot)
