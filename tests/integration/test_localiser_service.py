"""The localiser service as a real process over a loopback router: map from a queryable, odometry
and scans from the ray-cast simulator along a seeded trajectory, poses back."""

from __future__ import annotations

import math
import signal
import threading
import time
from typing import Any

import numpy as np
import pytest

from common import codec
from common.bus import Bus
from common.geometry import wrap_angle
from common.gridmap import GridMap
from evaluation.localiser.scenarios import World, random_start
from evaluation.localiser.synthmap import rooms_and_corridor
from tests.support import PY, bus_args, map_reply, wait_until

SITE = "lab"
STEP_S = 0.05  # wall time per simulated step (the simulation advances 0.1 s per step)
Step = tuple[dict[str, Any], dict[str, Any], np.ndarray]  # odometry, scan, truth


def trajectory(grid: GridMap, seed: int) -> tuple[list[Step], list[Step]]:
    """A turn in place, then: face the freest direction and drive up to 1.5 m."""
    rng = np.random.default_rng(seed)
    world = World(grid, random_start(grid, rng), rng)
    turn = [(o, s, world.truth.copy()) for o, s in world.turn(2 * math.pi)]
    bearing, free = world.freest_bearing()
    drive = [
        (o, s, world.truth.copy())
        for o, s in world.turn(float(wrap_angle(bearing - float(world.truth[2]))))
    ]
    drive += [(o, s, world.truth.copy()) for o, s in world.drive(max(0.5, min(1.5, free - 0.5)))]
    return turn, drive


class MapServer:
    """The map store's queryable, in the test process."""

    def __init__(self, bus: Bus, grid: GridMap) -> None:
        self.grid = grid
        self.version = 1
        self.requests: list[dict[str, Any] | None] = []
        bus.queryable(f"kinbot/site/{SITE}/map", "Map", self.answer, request_schema="MapRequest")

    def answer(
        self, req: dict[str, Any] | None, _key: str, _params: dict[str, str]
    ) -> dict[str, Any]:
        self.requests.append(req)
        return map_reply(self.grid, SITE, self.version)


class Player:
    """Publishes odometry (every step) and scans (every `scan_every` steps) with wall stamps."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.truth_at: dict[int, np.ndarray] = {}
        self.last_stamp = 0

    def play(self, steps: list[Step], scan_every: int = 1) -> None:
        next_t = time.monotonic()
        for i, (odom, scan, truth) in enumerate(steps):
            stamp = max(time.time_ns(), self.last_stamp + 1)
            self.bus.publish(self.bus.key("odom"), "Odometry", {**odom, "stamp_ns": stamp})
            if i % scan_every == 0:
                self.bus.publish(self.bus.key("scan"), "RangeScan", {**scan, "stamp_ns": stamp})
            self.truth_at[stamp] = truth
            self.last_stamp = stamp
            next_t += STEP_S
            time.sleep(max(0.0, next_t - time.monotonic()))


class Poses:
    def __init__(self, bus: Bus) -> None:
        self.got: list[tuple[float, dict[str, Any]]] = []
        self.lock = threading.Lock()
        bus.subscribe(bus.key("pose"), "PoseEstimate", self.on_pose)

    def on_pose(self, msg: dict[str, Any], _key: str) -> None:
        with self.lock:
            self.got.append((time.monotonic(), msg))

    def between(self, t0: float, t1: float) -> list[float]:
        with self.lock:
            return [t for t, _ in self.got if t0 <= t <= t1]

    def at_stamp(self, stamp: int) -> dict[str, Any] | None:
        with self.lock:
            return next((m for _, m in reversed(self.got) if m["stamp_ns"] >= stamp), None)


def error(pose: dict[str, Any], truth: np.ndarray) -> tuple[float, float]:
    return (
        math.hypot(pose["x"] - truth[0], pose["y"] - truth[1]),
        math.degrees(abs(float(wrap_angle(pose["theta"] - float(truth[2]))))),
    )


def stats(bus: Bus) -> dict[str, Any]:
    (r,) = bus.get(bus.key("localiser/stats"), "Stats")
    assert r.msg is not None, r.error
    return r.msg


def assert_rate(times: list[float], t0: float, t1: float) -> None:
    assert len(times) >= 2
    rate = len(times) / (t1 - t0)
    assert rate >= 10.0, f"{rate:.1f} poses/s"
    assert max(np.diff(times)) < 0.5, "poses stalled"


@pytest.mark.slow
def test_localiser_service_end_to_end(router, bus, procs):
    grid = rooms_and_corridor()
    turn, drive = trajectory(grid, seed=3)
    loc = procs(PY, "-m", "services.localiser", "serve", *bus_args(router), "--set", f"site={SITE}")
    loc.wait_for("waiting for the map", 30)  # started before the map store: it keeps asking
    store = MapServer(bus, grid)
    loc.wait_for("localising", 30)
    assert store.requests[0]["layers"] == ["occ"]  # the grid only, no radius
    assert wait_until(
        lambda: bus.alive("kinbot/r1/health/localiser") == ["kinbot/r1/health/localiser"], 10
    )
    poses = Poses(bus)
    player = Player(bus)

    def first_pose() -> bool:
        player.play(turn[:1])
        return bool(poses.got)

    # the service's subscriptions are routed once a pose comes back
    assert wait_until(first_pose, 20)

    t0 = time.monotonic()
    player.play(turn)
    t1 = time.monotonic()
    assert_rate(poses.between(t0, t1), t0, t1)
    assert wait_until(lambda: poses.at_stamp(player.last_stamp) is not None)
    end_of_turn = poses.at_stamp(player.last_stamp)
    assert end_of_turn is not None and end_of_turn["converged"], end_of_turn
    e_m, e_deg = error(end_of_turn, player.truth_at[player.last_stamp])
    assert e_m < 0.2 and e_deg < 5.0, (e_m, e_deg)

    # the queryable answers the latest pose (a plain publisher would not answer)
    (r,) = bus.get(bus.key("pose"), "PoseEstimate")
    assert r.msg is not None and r.msg["stamp_ns"] >= player.last_stamp and r.msg["converged"]

    # bad scan payloads are counted and dropped; the service keeps going
    bad_scan = {**turn[-1][1], "ranges_m": "not an array"}
    bus.transport.put(bus.key("scan"), b"\x93garbage")
    bus.transport.put(bus.key("scan"), codec.encode(bad_scan))
    assert wait_until(lambda: stats(bus)["rejected"] >= 2)
    assert stats(bus)["rejected_by_reason"].get("codec", 0) >= 1

    # a new map version: reloaded, the estimate kept
    store.version = 2
    bus.publish(
        f"kinbot/site/{SITE}/map/version",
        "MapVersion",
        {"stamp_ns": time.time_ns(), "site": SITE, "version": 2, "reason": "test"},
    )

    def reloaded() -> bool:
        player.play([turn[-1]] * 10)  # standing still, data still arriving
        return bool(stats(bus)["extra"]["map_version"] == 2)

    assert wait_until(reloaded, 20)

    # drive with scans at 5 Hz only: poses in between are carried forward with odometry
    n_before = stats(bus)["extra"]["poses_carried"]
    t0 = time.monotonic()
    player.play(drive, scan_every=4)
    t1 = time.monotonic()
    assert_rate(poses.between(t0, t1), t0, t1)
    assert wait_until(lambda: poses.at_stamp(player.last_stamp) is not None)
    final = poses.at_stamp(player.last_stamp)
    assert final is not None and final["converged"] and final["mode"] == "tracking", final
    e_m, e_deg = error(final, player.truth_at[player.last_stamp])
    assert e_m < 0.2 and e_deg < 5.0, (e_m, e_deg)

    # every pose received during the drive was near the truth of its stamp
    with poses.lock:
        during = [m for t, m in poses.got if t0 <= t <= t1 and m["stamp_ns"] in player.truth_at]
    errs = [error(m, player.truth_at[m["stamp_ns"]]) for m in during]
    assert errs and max(e for e, _ in errs) < 0.25 and max(d for _, d in errs) < 7.0

    # standing still (odometry not moving): the same pose, at rest_pose_rate_hz (2), not 12 Hz;
    # the wheels moving again bring the full rate back at once
    odom, scan, truth = drive[-1]
    player.play([({**odom, "moving": False}, scan, truth)] * 60, scan_every=6)  # 3 s
    t1 = time.monotonic()
    at_rest = poses.between(t1 - 1.5, t1)
    assert 1 <= len(at_rest) <= 5, f"{len(at_rest)} poses in 1.5 s at rest"
    t0 = time.monotonic()
    player.play([({**odom, "moving": True}, scan, truth)] * 20, scan_every=4)
    t1 = time.monotonic()
    assert_rate(poses.between(t0 + 0.2, t1), t0 + 0.2, t1)

    st = stats(bus)
    extra = st["extra"]
    assert extra["poses_carried"] > n_before
    assert extra["map_reloads"] == 1 and extra["mode"] == "tracking"
    assert extra["scans_filtered"] > 0.5 * len(turn)
    assert st["rejected"] >= 2 and st["errors"] == 0, st

    # SIGTERM: out within 2 s, liveliness withdrawn
    t0 = time.monotonic()
    loc.signal(signal.SIGTERM)
    rc = loc.p.wait(5)
    assert time.monotonic() - t0 < 2.0
    assert rc == 0, loc.output()
    assert wait_until(lambda: bus.alive("kinbot/r1/health/localiser") == [], 5)
