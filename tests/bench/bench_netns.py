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
from pathlib import Path

from common.paths import ROOT
from evaluation.demo.mission import MissionSpec, run_mission
from evaluation.demo.score import load, score
from services.map_store import default_map
from tests.bench.report import record, section
from tests.netns import Link, unavailable
from tests.split_mission import SplitMission

WORLD = "worlds/default.yaml"
GOAL = (9.0, 0.8)  # world frame (m)
MAP = ROOT / "maps" / "default"


def split_mission(out: Path) -> float | None:
    """Time to goal (s) across the namespaces, None if the mission did not arrive."""
    with Link() as link:
        m = SplitMission(link, MAP, out, WORLD, GOAL)
        try:
            m.start()
            m.wait_ready()
            m.drive()
        finally:
            m.stop()
        sc = score(load(m.recording("offboard"), m.robot))
    print(f"  namespaces: {sc.outcome} in {sc.time_s:.1f} s ({out})", flush=True)
    return sc.time_s if sc.ok() else None


def loopback_mission(out: Path) -> float | None:
    # a robot name of its own, beside any other run on this machine
    spec = MissionSpec(world=WORLD, goal=GOAL, actors_at_x=None, out_dir=out, quiet=True)
    spec.robot = f"bench{os.getpid()}"
    res = run_mission(spec)
    sc = res.score
    print(f"  loopback:   {sc.outcome} in {sc.time_s:.1f} s ({res.recording})", flush=True)
    return sc.time_s if sc.ok() else None


def main() -> int:
    section("split deployment across network namespaces vs all-in-one on loopback")
    reason = unavailable()
    if reason is not None:
        print(f"  skipped: {reason}")
        return 0
    default_map.ensure_map(MAP, lambda s: print(f"  {s}", flush=True))
    out = Path(tempfile.mkdtemp(prefix="kinbot-bench-netns-"))
    loop = loopback_mission(out / "loopback")
    split = split_mission(out / "netns")
    if loop is None or split is None:
        print("  a mission did not arrive: no figure")
        return 1
    record(
        "netns: mission time to goal, robot and offboard namespaces",
        split,
        "s",
        f"all-in-one on one loopback router: {loop:.1f} s",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
