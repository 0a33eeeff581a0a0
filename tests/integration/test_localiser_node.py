"""The localiser service's logic in-process on the memory bus (same interface as the router):
odometry at scan stamps, pose hints, odometry resets, map reloads, and what is dropped."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from common.bus import Bus, memory_bus
from common.geometry import wrap_angle
from common.gridmap import OCCUPIED, GridMap
from common.odombuf import OdomBuffer, carry, interpolate
from common.service import Context
from evaluation.localiser.raysim import OdometrySim
from evaluation.localiser.scenarios import GRID_WORLD, World
from evaluation.localiser.synthmap import rooms_and_corridor
from services.localiser.main import LocaliserServiceConfig, run
from tests.support import map_reply, wait_until

SITE = "lab"
START = (1.5, 2.0, 0.0)  # lower-left room, facing +x


# ---------------------------------------------------------------- odometry buffer


def test_odometry_is_interpolated_at_the_scan_stamp_or_refused_when_too_far():
    b = OdomBuffer()
    assert b.at(5, 10) is None
    assert b.add(100, (0.0, 0.0, math.radians(170)))
    assert b.add(200, (1.0, 2.0, math.radians(-170)))
    assert not b.add(150, (9.0, 9.0, 0.0))  # older than the newest: refused
    mid = b.at(150, 60)
    assert mid is not None
    assert mid[:2] == pytest.approx((0.5, 1.0))
    assert abs(math.degrees(mid[2])) == pytest.approx(180.0)  # along the shorter arc
    assert b.at(200, 1) == (1.0, 2.0, math.radians(-170))  # exact sample
    assert b.at(230, 50) == (1.0, 2.0, math.radians(-170))  # after the newest: closest within gap
    assert b.at(300, 50) is None
    assert b.at(150, 40) is None  # samples 100 ns apart, more than 2 x 40: not interpolated


def test_carry_moves_a_map_pose_by_the_odometry_change_in_the_robot_frame():
    # odom frame rotated 90° against the map: 1 m along odom +x is 1 m ahead of the robot
    pose = (1.0, 1.0, math.pi / 2)
    x, y, th = carry(pose, (5.0, 5.0, 0.0), (6.0, 5.0, 0.1))
    assert (x, y, th) == pytest.approx((1.0, 2.0, math.pi / 2 + 0.1))
    rng = np.random.default_rng(0)
    for _ in range(50):  # carrying a -> b -> c equals carrying a -> c
        p, a, b, c = (tuple(rng.normal(0, 3, 3)) for _ in range(4))
        two = carry(carry(p, a, b), b, c)
        one = carry(p, a, c)
        assert two[:2] == pytest.approx(one[:2])
        assert abs(float(wrap_angle(two[2] - one[2]))) < 1e-9
    assert interpolate((0, 0, 0), (2, 0, 1.0), 0.25) == pytest.approx((0.5, 0, 0.25))


# ---------------------------------------------------------------- the node


class Harness:
    """The service's run() on a thread, a map queryable and pose subscriber on the same bus."""

    def __init__(self, grid: GridMap, **cfg: Any) -> None:
        self.bus: Bus = memory_bus("r1")
        self.grid = grid
        self.version = 1
        self.map_queries = 0
        self.bus.queryable(f"kinbot/site/{SITE}/map", "Map", self._map, request_schema="MapRequest")
        self.poses: list[dict[str, Any]] = []
        self.bus.subscribe(self.bus.key("pose"), "PoseEstimate", lambda m, k: self.poses.append(m))
        self.ctx = Context("localiser", self.bus, logging.getLogger("test.localiser"))
        cfg.setdefault("filter", GRID_WORLD)  # the scans are cast on the grid itself
        self.thread = threading.Thread(target=run, args=(LocaliserServiceConfig(**cfg), self.ctx))
        self.stamp = time.time_ns()
        self.truth_at: dict[int, np.ndarray] = {}

    def _map(self, req: Any, key: str, params: Any) -> dict[str, Any]:
        self.map_queries += 1
        return map_reply(self.grid, SITE, self.version)

    def stats(self) -> dict[str, Any]:
        return self.ctx.extra_stats()

    def announce(self, version: int, reason: str) -> None:
        """The map store's announcement of `version` on map/version."""
        self.bus.publish(
            f"kinbot/site/{SITE}/map/version",
            "MapVersion",
            {"stamp_ns": time.time_ns(), "site": SITE, "version": version, "reason": reason},
        )

    def hint_at_start(self) -> None:
        """Once the map is loaded: a pose hint at START, 0.1 m / 0.08 rad spread."""
        assert wait_until(lambda: self.stats().get("map_version") == 1)
        self.bus.publish(
            self.bus.key("pose/hint"),
            "PoseHint",
            {
                "x": START[0],
                "y": START[1],
                "theta": 0.0,
                "sigma_xy_m": 0.1,
                "sigma_theta_rad": 0.08,
            },
        )

    def next_stamp(self) -> int:
        self.stamp += 100_000_000
        return self.stamp

    def play(
        self,
        steps: Iterator[tuple[dict, dict]],
        world: World,
        step_s: float = 0.02,
        scan_every: int = 1,
    ) -> None:
        for i, (odom, scan) in enumerate(steps, 1):
            stamp = self.next_stamp()
            self.bus.publish(self.bus.key("odom"), "Odometry", {**odom, "stamp_ns": stamp})
            if i % scan_every == 0:
                self.bus.publish(self.bus.key("scan"), "RangeScan", {**scan, "stamp_ns": stamp})
            self.truth_at[stamp] = world.truth.copy()
            time.sleep(step_s)
        # let the worker finish the last scan
        assert wait_until(lambda: self.poses and self.poses[-1]["stamp_ns"] >= self.stamp)

    def __enter__(self) -> Harness:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.ctx.stop.set()
        self.thread.join(5)
        assert not self.thread.is_alive()


def error(pose: dict[str, Any], truth: np.ndarray) -> tuple[float, float]:
    return (
        math.hypot(pose["x"] - truth[0], pose["y"] - truth[1]),
        math.degrees(abs(float(wrap_angle(pose["theta"] - float(truth[2]))))),
    )


def test_hint_then_drive_through_an_odometry_reset():
    grid = rooms_and_corridor()
    rng = np.random.default_rng(11)
    world = World(grid, np.array(START), rng)
    with Harness(grid, blind_after_s=0.5) as h:
        assert wait_until(lambda: h.stats().get("map_version") == 1)
        h.bus.publish(
            h.bus.key("pose/hint"),
            "PoseHint",
            {
                "x": START[0] + 0.1,
                "y": START[1] - 0.05,
                "theta": 0.05,
                "sigma_xy_m": 0.15,
                "sigma_theta_rad": 0.1,
            },
        )
        assert wait_until(lambda: h.poses and h.poses[-1]["mode"] == "hint")
        assert h.poses[-1]["x"] == pytest.approx(START[0] + 0.1, abs=0.05)
        h.play(world.turn(math.radians(40)), world)
        h.play(world.drive(0.6), world)
        mid = h.poses[-1]
        assert mid["converged"] and mid["mode"] == "tracking", mid
        n_mid = len(h.poses)
        # the motor gateway restarts: odometry starts again at (0, 0, 0) with seq 1; scans only
        # every 5th step, so poses carried with odometry alone cross the reset
        world.odom = OdometrySim.with_slip(rng, slip=0.01)
        h.play(world.drive(0.6), world, step_s=0.05, scan_every=5)
        h.play(world.turn(math.radians(-60)), world)
        final = h.poses[-1]
        e_m, e_deg = error(final, world.truth)
        assert final["converged"] and e_m < 0.2 and e_deg < 5.0, (final, e_m, e_deg)
        # no pose across the reset jumped: each is near the truth of its stamp
        errs = [
            error(p, h.truth_at[p["stamp_ns"]])
            for p in h.poses[n_mid:]
            if p["stamp_ns"] in h.truth_at
        ]
        assert len(errs) > 20 and max(e for e, _ in errs) < 0.2 and max(d for _, d in errs) < 5.0
        st = h.stats()
        assert st["odom_resets"] == 1 and st["hints"] == 1
        # no more scans, odometry only: carried poses stop claiming to be localised
        for _ in range(30):
            odom = world.odom.step(world.truth, world.truth, h.next_stamp())
            h.bus.publish(h.bus.key("odom"), "Odometry", odom)
            time.sleep(0.03)
        assert not h.poses[-1]["converged"] and h.poses[-1]["confidence"] == 0.0
        assert h.stats()["poses_blind"] > 0
        h.play(world.turn(math.radians(10)), world)
        assert h.poses[-1]["converged"]
        # every pose went out in stamp order (worker and ticker together)
        stamps = [p["stamp_ns"] for p in h.poses]
        assert stamps == sorted(stamps)


def test_one_odometry_sample_stamped_in_the_future_costs_one_reset_not_the_tracking():
    grid = rooms_and_corridor()
    rng = np.random.default_rng(12)
    world = World(grid, np.array(START), rng)
    with Harness(grid) as h:
        h.hint_at_start()
        h.play(world.drive(0.3), world)
        last = world.odom.step(world.truth, world.truth, h.stamp)
        hour_ns = 3600 * 10**9  # a bad clock or message: later samples look an hour old
        h.bus.publish(h.bus.key("odom"), "Odometry", {**last, "stamp_ns": h.stamp + hour_ns})
        h.play(world.drive(0.5), world)
        final = h.poses[-1]
        e_m, _ = error(final, world.truth)
        assert final["converged"] and e_m < 0.2, (final, e_m)
        assert h.stats()["odom_resets"] == 1


def test_map_reload_keeps_the_estimate_and_uses_the_new_map():
    grid = rooms_and_corridor()
    rng = np.random.default_rng(12)
    world = World(grid, np.array(START), rng)
    with Harness(grid) as h:
        h.hint_at_start()
        h.play(world.turn(math.radians(30)), world)
        h.play(world.drive(0.4), world)
        before = h.poses[-1]
        assert before["converged"], before
        # version 2 has a new box in the room; the filter must not restart
        occ = grid.occ.copy()
        iy, ix = grid.world_to_cell(0.0, 0.0)[::-1]
        occ[iy + 60 : iy + 70, ix + 20 : ix + 30] = OCCUPIED
        h.grid = GridMap(occ, grid.resolution_m, grid.origin_xy_m)
        h.version = 2
        fetched = h.map_queries
        h.announce(2, "box")
        assert wait_until(lambda: h.stats()["map_version"] == 2)
        # an announcement of the version already loaded changes nothing: no fetch, no reload (a
        # loader that wrongly reacts to it fetches during the drive)
        h.announce(2, "again")
        h.play(world.drive(0.2), world)
        after = h.poses[-1]
        assert after["converged"] and after["mode"] == "tracking"
        e_m, e_deg = error(after, world.truth)
        assert e_m < 0.2 and e_deg < 5.0
        assert h.stats()["map_reloads"] == 1
        # the next version, announced after it, is loaded: one fetch each for versions 2 and 3
        h.version = 3
        h.announce(3, "next")
        assert wait_until(lambda: h.stats()["map_version"] == 3)
        assert h.map_queries == fetched + 2 and h.stats()["map_reloads"] == 2


def accounted(st: dict[str, Any]) -> int:
    """Scans the worker has finished with: filtered, taken standing still (nothing moved to
    weigh), or dropped for a reason."""
    dropped = st["scans_no_odom"] + st["scans_stale"] + st["scans_superseded"]
    return int(dropped + st["scans_filtered"] + st["scans_at_rest"])


def test_scans_without_odometry_stale_or_superseded_are_dropped_not_queued():
    grid = rooms_and_corridor()
    rng = np.random.default_rng(13)
    world = World(grid, np.array(START), rng)
    odom, scan = next(world.drive(0.01))
    with Harness(grid, odom_wait_s=0.1) as h:
        assert wait_until(lambda: h.stats().get("map_version") == 1)
        h.bus.publish(h.bus.key("scan"), "RangeScan", {**scan, "stamp_ns": h.next_stamp()})
        assert wait_until(lambda: h.stats()["scans_no_odom"] == 1)
        old = h.next_stamp()
        h.bus.publish(h.bus.key("odom"), "Odometry", {**odom, "stamp_ns": old + 2_000_000_000})
        h.bus.publish(h.bus.key("scan"), "RangeScan", {**scan, "stamp_ns": old})
        assert wait_until(lambda: h.stats()["scans_stale"] == 1)
        # a burst newer than any odometry: the worker waits for odometry on the first one while
        # the rest arrive; only the newest of those is worked on
        t = old + 3_000_000_000
        for i in range(20):
            h.bus.publish(h.bus.key("scan"), "RangeScan", {**scan, "stamp_ns": t + i})
        h.bus.publish(h.bus.key("odom"), "Odometry", {**odom, "stamp_ns": t + 19})
        # every scan taken in is accounted for once: filtered or dropped for a reason
        assert wait_until(lambda: h.stats()["scans_in"] == 22 and accounted(h.stats()) == 22)
        st = h.stats()
        assert st["scans_filtered"] + st["scans_at_rest"] >= 1, st
        assert st["scans_superseded"] >= 15, st


def test_a_global_restart_forgets_the_pose_and_finds_the_robot_again():
    grid = rooms_and_corridor()
    rng = np.random.default_rng(13)
    world = World(grid, np.array(START), rng)
    with Harness(grid) as h:
        h.hint_at_start()
        h.play(world.turn(math.radians(30)), world)
        assert h.poses[-1]["converged"] and h.poses[-1]["mode"] == "tracking"
        h.bus.publish(h.bus.key("pose/global"), "LocaliseGlobal", {"reason": "test"})
        assert wait_until(lambda: h.poses[-1]["mode"] == "global")
        assert not h.poses[-1]["converged"] and h.stats()["global_restarts"] == 1
        # found again the way a start with no pose is: a turn in place, then a short drive
        h.play(world.turn(2 * math.pi), world)
        bearing, free = world.freest_bearing()
        h.play(world.turn(float(wrap_angle(bearing - float(world.truth[2])))), world)
        h.play(world.drive(max(0.0, min(1.5, free - 0.4))), world)
        final = h.poses[-1]
        e_m, e_deg = error(final, world.truth)
        assert final["converged"] and final["mode"] == "tracking", final
        assert e_m < 0.2 and e_deg < 5.0, (e_m, e_deg)
