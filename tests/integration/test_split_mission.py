"""The split deployment as people start it, on one loopback: `services.launch --profile
split-robot` and `--profile split-offboard`, each with its own router, linked over mutual TLS
with the generated ACL, drive a whole mission to a goal set by the operator."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from common.bus import open_bus
from common.recording import summarise
from common.waiting import Deadline
from services.launch import certs
from services.launch.zconfig import client_path
from services.sim.frames import Rigid2D
from tests.support import PY, Proc, free_port, wait_until

pytestmark = [pytest.mark.slow, pytest.mark.alone]

GOAL_WORLD = (5.0, 0.8)  # the free-path scenario's goal in worlds/default.yaml (m)


def _launch(
    profile: str,
    router: str,
    link: str,
    runs: Path,
    robot: str,
    secrets: Path,
    site_map: Path,
    *extra: str,
    log: Path,
) -> Proc:
    return Proc(
        [
            PY,
            "-m",
            "services.launch",
            "--profile",
            profile,
            "--router",
            router,
            "--link",
            link,
            "--robot",
            robot,
            "--secrets",
            str(secrets),
            "--world",
            "worlds/default.yaml",
            "--map",
            str(site_map),
            "--runs",
            str(runs),
            *extra,
        ],
        log,
    )


def test_a_split_stack_on_two_loopback_routers_drives_a_whole_mission(
    site_map: Path, tmp_path: Path
) -> None:
    secrets = tmp_path / "secrets"
    certs.init(secrets, robot_addresses=["127.0.0.1"])
    robot = f"s{os.getpid()}"  # its own keys, beside other runs on this machine
    local_robot, link, local_offboard = (f"tls/127.0.0.1:{free_port()}" for _ in range(3))
    runs = tmp_path / "runs"
    up: list[Proc] = []
    try:
        up.append(
            _launch(
                "split-robot",
                local_robot,
                link,
                runs / "robot",
                robot,
                secrets,
                site_map,
                log=tmp_path / "robot.log",
            )
        )
        up.append(
            _launch(
                "split-offboard",
                local_offboard,
                link,
                runs / "offboard",
                robot,
                secrets,
                site_map,
                "--console-port",
                str(free_port()),
                log=tmp_path / "offboard.log",
            )
        )
        for p in up:
            p.wait_for("every node ready after", 300)
        people = open_bus(local_offboard, robot, client_path(secrets, "operator"))
        nav: list[str] = []
        truth: list[dict[str, Any]] = []
        people.subscribe(
            f"kinbot/{robot}/nav/state", "NavState", lambda m, _k: nav.append(m["state"])
        )
        people.subscribe(f"kinbot/sim/{robot}/truth", "Truth", lambda m, _k: truth.append(m))
        assert wait_until(lambda: bool(truth), 30), "the simulator's truth never crossed the link"
        gx, gy, _ = Rigid2D.world_to_map(site_map).apply(*GOAL_WORLD)
        people.publish(
            f"kinbot/{robot}/goal",
            "Goal",
            {"stamp_ns": time.time_ns(), "x": gx, "y": gy, "id": "split"},
        )
        took = Deadline(60)
        while not nav or nav[-1] == "idle":  # until the navigator has taken the goal
            assert not took.expired(), f"the goal never reached the navigator: {nav}"
            time.sleep(0.1)
        assert wait_until(lambda: nav[-1] in ("arrived", "failed"), 300), nav
        assert nav[-1] == "arrived", nav
        assert math.dist((truth[-1]["x"], truth[-1]["y"]), (gx, gy)) <= 0.15, truth[-1]
        people.close()
        for p in reversed(up):
            p.signal(signal.SIGINT)
        for p in reversed(up):
            assert p.p.wait(120) == 0, p.output()[-3000:]
    except (AssertionError, subprocess.TimeoutExpired):
        for p in up:
            print(p.output()[-6000:])
        raise
    finally:
        for p in reversed(up):
            p.stop()
    # the offboard recorder saw the robot's side across the link, and finalised its file
    (recording,) = (runs / "offboard").glob("up-*.mcap")
    info = summarise(recording)
    assert not info["notes"], info["notes"]
    keys = {c["key"] for c in info["channels"]}
    assert {f"kinbot/{robot}/scan", f"kinbot/{robot}/odom", f"kinbot/{robot}/motor/cmd"} <= keys
    # depth stays on the robot: its recorder has it; nothing offboard asked for it
    assert f"kinbot/{robot}/depth" not in keys
    (robot_rec,) = (runs / "robot").glob("up-*.mcap")
    assert f"kinbot/{robot}/depth" in {c["key"] for c in summarise(robot_rec)["channels"]}
    for log in ("robot.log", "offboard.log"):
        assert "access control refused" not in (tmp_path / log).read_text(), log
