"""A split fleet of three robots across network namespaces: each robot laptop in a namespace of
its own (`--profile split-robot --robot rN`: its router, simulator at 10 Hz depth, depth
capture, obstacle watch, motor gateway, recorder), the offboard PC in another
(`--profile split-offboard --robots r1,r2,r3`, its router linked to the three robot routers),
one bridged link (tests/netns.py). While the three robots drive, each robot's link is measured
by its interface counters (TLS and TCP included), and the offboard recording says which keys
crossed. The robot routers keep the raw and processed depth on the robot: only what an offboard
node subscribes to crosses. Needs root and `ip`; without them it says why and records nothing.
"""

from __future__ import annotations

import sys
import time

from common.bus import open_bus
from common.waiting import wait_until
from services.launch.zconfig import client_path
from services.sim.frames import Rigid2D
from tests.bench.bench_netns import MAP, crossed_keys, prepare
from tests.bench.report import record
from tests.netns import Link
from tests.split_fleet import OFFBOARD, Namespaces, SplitFleet

ROBOTS = ["r1", "r2", "r3"]
# one behind the other down the default world's corridor (world frame, m), each to a goal 5 m on
STARTS = {"r1": 2.6, "r2": 1.8, "r3": 1.0}
Y, RUN_M = 0.8, 5.0
DRIVE_S = 120.0  # the longest the figure waits for the three to arrive


def drive(fleet: SplitFleet, link: Link) -> dict[str, tuple[int, int, float]]:
    """Goals to every robot, as the operator from the offboard namespace; each robot link's
    (sent, received) bytes and the seconds until every robot stopped driving."""
    to_map = Rigid2D.world_to_map(MAP)

    def inside() -> dict[str, tuple[int, int, float]]:
        people = open_bus(fleet.local[OFFBOARD], ROBOTS[0], client_path(fleet.secrets, "operator"))
        state: dict[str, str] = {}
        for r in ROBOTS:
            people.subscribe(
                f"kinbot/{r}/nav/state", "NavState", lambda m, k: state.__setitem__(k, m["state"])
            )
        before = {r: link.bytes_sent(fleet.roles[r]) for r in ROBOTS}
        t0 = time.monotonic()
        for r in ROBOTS:
            gx, gy, _ = to_map.apply(STARTS[r] + RUN_M, Y)
            goal = {"stamp_ns": time.time_ns(), "x": gx, "y": gy, "id": f"bench-{r}"}
            people.publish(f"kinbot/{r}/goal", "Goal", goal)
        keys = [f"kinbot/{r}/nav/state" for r in ROBOTS]
        wait_until(lambda: all(state.get(k) not in (None, "idle") for k in keys), 30)
        wait_until(lambda: all(state.get(k) in ("arrived", "failed") for k in keys), DRIVE_S)
        dt = time.monotonic() - t0
        after = {r: link.bytes_sent(fleet.roles[r]) for r in ROBOTS}
        print(f"  nav states at the end: {state}", flush=True)
        people.close()
        return {r: (after[r][0] - before[r][0], after[r][1] - before[r][1], dt) for r in ROBOTS}

    return link.run_in(OFFBOARD, inside)


def main() -> int:
    out = prepare(
        "split fleet: three robot routers and one offboard router across namespaces",
        "kinbot-bench-split-fleet-",
    )
    if out is None:
        return 0
    roles = (OFFBOARD, *(f"robot{i + 1}" for i in range(len(ROBOTS))))
    with Link(roles) as link:
        fleet = SplitFleet(
            out,
            MAP,
            ROBOTS,
            place=Namespaces(link),
            robot_sets={r: (f"sim.start_x={x}", f"sim.start_y={Y}") for r, x in STARTS.items()},
        )
        try:
            fleet.start()
            fleet.wait_ready()
            moved = drive(fleet, link)
        finally:
            fleet.stop()
    (recording,) = (out / OFFBOARD).glob("up-*.mcap")
    crossed = crossed_keys(recording)
    print("  robot-side keys the offboard PC received (kB/s over the recording, all robots):")
    for key, kbps in crossed[:12]:
        print(f"    {key:40s} {kbps:8.1f}")
    depth = [k for k, _ in crossed if k.endswith("/depth")]
    print(f"  depth keys that crossed a link: {', '.join(depth) or 'none'}")
    total_up = total_down = 0.0
    for r, (up, down, dt) in moved.items():
        total_up, total_down = total_up + up / dt, total_down + down / dt
        record(
            f"split fleet: link bytes {r} -> offboard while driving",
            up / dt / 1e3,
            "kB/s",
            f"offboard -> {r} {down / dt / 1e3:.1f} kB/s over {dt:.0f} s",
        )
    record(
        "split fleet: link bytes robots -> offboard, 3 robots",
        total_up / 1e3,
        "kB/s",
        f"offboard -> robots {total_down / 1e3:.1f} kB/s; a robot's raw depth at 10 Hz would be"
        " 1.5 MB/s each; one robot with 30 Hz depth (scan at 30 Hz): 60 kB/s (bench netns)",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
