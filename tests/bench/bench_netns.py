"""The split deployment across network namespaces against all-in-one on one loopback router:
the same mission (default world, no actors, goal at world (9.0, 0.8)), time to goal from each
run's recording, side by side.

Across the namespaces: split-robot in one, split-offboard in the other, one bridged link
(tests/netns.py), over mutual TLS with secrets issued for the run (tests/split_mission.py). Needs root and `ip`; without them it says why and records nothing.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from common.paths import ROOT
from common.recording import summarise
from evaluation.demo.mission import MissionSpec, run_mission
from evaluation.demo.score import load, score
from services.map_store import default_map
from tests.bench.report import record, section
from tests.netns import Link, unavailable
from tests.split_mission import SplitMission

WORLD = "worlds/default.yaml"
GOAL = (9.0, 0.8)  # world frame (m)
MAP = ROOT / "maps" / "default"
# what the robot laptop's nodes produce (split-robot): the rest is the offboard PC's own
ROBOT_KEYS = ("depth", "scan", "odom", "motor/", "obstacle")


@dataclass
class Crossing:
    """What crossed the link while the robot drove: bytes each way per second (interface
    counters) and, from the offboard recording, the robot-side keys that came over, kB/s."""

    up_mbps: float  # robot -> offboard
    down_mbps: float
    keys: list[tuple[str, float]]


def crossed_keys(recording: Path) -> list[tuple[str, float]]:
    """The robot-side keys in the offboard recording, kB/s, largest first."""
    keys = []
    for c in summarise(recording)["channels"]:
        key = c["key"]
        rest = key.split("/", 2)[-1]  # kinbot/<robot>/<rest>
        if key.startswith("kinbot/sim/") or rest.startswith(ROBOT_KEYS):
            keys.append((key, c["bytes_per_s"] / 1e3))
    return sorted(keys, key=lambda kv: -kv[1])


def split_mission(out: Path) -> tuple[float | None, Crossing]:
    """Time to goal (s) across the namespaces (None if the mission did not arrive), and what
    crossed the link meanwhile."""
    with Link() as link:
        m = SplitMission(link, MAP, out, WORLD, GOAL)
        try:
            m.start()
            m.wait_ready()
            (tx0, rx0), t0 = link.bytes_sent("robot"), time.monotonic()
            m.drive()
            (tx1, rx1), dt = link.bytes_sent("robot"), time.monotonic() - t0
        finally:
            m.stop()
        rec = m.recording("offboard")
        crossed = Crossing((tx1 - tx0) / dt / 1e6, (rx1 - rx0) / dt / 1e6, crossed_keys(rec))
        sc = score(load(rec, m.robot))
    print(f"  namespaces: {sc.outcome} in {sc.time_s:.1f} s ({out})", flush=True)
    return (sc.time_s if sc.ok() else None), crossed


def loopback_mission(out: Path) -> float | None:
    # a robot name of its own, beside any other run on this machine
    spec = MissionSpec(world=WORLD, goal=GOAL, actors_at_x=None, out_dir=out, quiet=True)
    spec.robot = f"bench{os.getpid()}"
    res = run_mission(spec)
    sc = res.score
    print(f"  loopback:   {sc.outcome} in {sc.time_s:.1f} s ({res.recording})", flush=True)
    return sc.time_s if sc.ok() else None


def prepare(title: str, prefix: str) -> Path | None:
    """A namespace bench's start: its section, the default map, a folder for its runs; None
    (and why, printed) where namespaces cannot be made."""
    section(title)
    reason = unavailable()
    if reason is not None:
        print(f"  skipped: {reason}")
        return None
    default_map.ensure_map(MAP, lambda s: print(f"  {s}", flush=True))
    return Path(tempfile.mkdtemp(prefix=prefix))


def main() -> int:
    out = prepare(
        "split deployment across network namespaces vs all-in-one on loopback",
        "kinbot-bench-netns-",
    )
    if out is None:
        return 0
    loop = loopback_mission(out / "loopback")
    split, crossed = split_mission(out / "netns")
    if loop is None or split is None:
        print("  a mission did not arrive: no figure")
        return 1
    print("  robot-side keys the offboard PC received (kB/s over the recording):")
    for key, kbps in crossed.keys[:8]:
        print(f"    {key:40s} {kbps:8.1f}")
    record(
        "netns: link bytes robot -> offboard while driving",
        crossed.up_mbps,
        "MB/s",
        f"offboard -> robot {crossed.down_mbps:.3f} MB/s; robot-side keys recorded offboard "
        f"{sum(k for _, k in crossed.keys) / 1e3:.3f} MB/s; was 2.8 with the depth crossing",
    )
    record(
        "netns: mission time to goal, robot and offboard namespaces",
        split,
        "s",
        f"all-in-one on one loopback router: {loop:.1f} s",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
