"""A split fleet on one loopback: two robot laptops (`--profile split-robot --robot rN`, each its
own router, simulator and certificates) and one offboard PC (`--profile split-offboard
--robots ...`, its router linked to both robot routers). Both robots' state reaches the
offboard side, a goal goes to the robot it names, and one robot's certificate is refused on
the other robot's keys."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from common.bus import Bus, open_bus
from common.waiting import wait_until
from services.launch.zconfig import client_path
from services.sim.frames import Rigid2D
from tests.split_fleet import OFFBOARD, SplitFleet

pytestmark = [pytest.mark.slow, pytest.mark.alone]

# what the test needs of each machine: no recorders, no console (2 cores for 14 processes)
ROBOT_NODES = ("sim", "depth_capture", "motor_gateway", "obstacle_watch")
OFFBOARD_NODES = ("map_store", "planner", "localiser", "navigator")
GOAL_WORLD = (5.0, 0.8)  # down the default world's free corridor (m)
CROSSING = {  # robot-side keys, heard offboard
    "kinbot/{r}/odom": "Odometry",
    "kinbot/{r}/motor/state": "MotorState",
    "kinbot/sim/{r}/truth": "Truth",
    "kinbot/{r}/pose": "PoseEstimate",  # offboard's, from the robot's scan and odometry
}
FORGED_ID = 987654321


def _cmd() -> dict[str, Any]:
    return {"stamp_ns": time.time_ns(), "id": FORGED_ID, "kind": "forward", "magnitude": 30}


def refused(fleet: SplitFleet, role: str, tx: Bus, key: str, user: str) -> bool:
    """Put a forged motor command from tx; True once the router of `role` logged its refusal
    for `user` (the launcher prints its router's log)."""
    proc = fleet.procs[role]
    line = f"access control refused Put (ingress) on {key} for {user} "
    before = proc.output().count(line)
    tx.publish(key, "MotionCommand", _cmd())
    return bool(wait_until(lambda: proc.output().count(line) > before, timeout_s=10.0))


def test_two_split_robots_and_one_offboard_pc(site_map: Path, tmp_path: Path) -> None:
    t0 = time.monotonic()
    a, b = f"f{os.getpid()}a", f"f{os.getpid()}b"  # keys of their own, beside other runs
    fleet = SplitFleet(
        tmp_path, site_map, [a, b], only_robot=ROBOT_NODES, only_offboard=OFFBOARD_NODES
    )
    robot_b = fleet.roles[b]
    buses: list[Bus] = []

    def login(role: str, user: str) -> Bus:
        bus = open_bus(fleet.local[role], a, client_path(fleet.secrets, user))
        buses.append(bus)
        return bus

    try:
        fleet.start()
        fleet.wait_ready(120)
        people = login(OFFBOARD, "operator")
        heard: dict[str, list[dict[str, Any]]] = {}
        for r in (a, b):
            for key, schema in CROSSING.items():
                k = key.format(r=r)
                heard[k] = []
                people.subscribe(k, schema, lambda m, k_: heard[k_].append(m))
            heard[f"kinbot/{r}/nav/state"] = []
            people.subscribe(f"kinbot/{r}/nav/state", "NavState", lambda m, k_: heard[k_].append(m))
        crossed = [k.format(r=r) for k in CROSSING for r in (a, b)]
        assert wait_until(lambda: all(heard[k] for k in crossed), 30), {
            k: len(v) for k, v in heard.items()
        }
        # on robot b's own router: the motor commands that reach b's wheels
        cmds: list[int] = []
        login(robot_b, f"operator@{b}").subscribe(
            f"kinbot/{b}/motor/cmd", "MotionCommand", lambda m, _k: cmds.append(m["id"])
        )
        gx, gy, _ = Rigid2D.world_to_map(site_map).apply(*GOAL_WORLD)
        goal = {"stamp_ns": time.time_ns(), "x": gx, "y": gy, "id": "fleet"}
        people.publish(f"kinbot/{b}/goal", "Goal", goal)
        start = dict(heard[f"kinbot/sim/{b}/truth"][-1])

        def moved() -> float:
            last = heard[f"kinbot/sim/{b}/truth"][-1]
            return math.dist((last["x"], last["y"]), (start["x"], start["y"]))

        assert wait_until(lambda: bool(cmds) and moved() > 0.1, 40), (cmds[-3:], moved())
        states = {r: {m["state"] for m in heard[f"kinbot/{r}/nav/state"]} for r in (a, b)}
        assert states[a] <= {"idle"}, states  # a never took b's goal
        assert states[b] - {"idle"}, states
        first, last = heard[f"kinbot/sim/{a}/truth"][0], heard[f"kinbot/sim/{a}/truth"][-1]
        assert math.dist((first["x"], first["y"]), (last["x"], last["y"])) < 0.02  # a stood

        # a's certificates on b's keys: the offboard router refuses a's navigator, a's router
        # a's obstacle watch; robot b's router knows no subject of a's (zenoh says so as the
        # session opens, and denies it everything): b's wheels never see the forged command
        key = f"kinbot/{b}/motor/cmd"
        assert refused(fleet, OFFBOARD, login(OFFBOARD, f"navigator@{a}"), key, f"navigator@{a}")
        robot_a = fleet.roles[a]
        user = f"obstacle_watch@{a}"
        assert refused(fleet, robot_a, login(robot_a, user), key, user)
        stranger = "did not match any configured ACL subject"
        assert stranger not in fleet.procs[robot_b].output()
        forger = login(robot_b, user)
        assert wait_until(lambda: stranger in fleet.procs[robot_b].output(), 10)
        for _ in range(5):
            forger.publish(key, "MotionCommand", _cmd())
            time.sleep(0.2)
        assert FORGED_ID not in cmds, cmds
        for bus in buses:
            bus.close()
        buses.clear()
        for p in fleet.procs.values():
            p.signal(signal.SIGINT)
        for role, p in fleet.procs.items():
            assert p.p.wait(60) == 0, (role, p.output()[-3000:])
    except (AssertionError, subprocess.TimeoutExpired):
        print(fleet.log())
        raise
    finally:
        for bus in buses:
            bus.close()
        fleet.stop()
    print(f"split fleet: {time.monotonic() - t0:.1f} s")
