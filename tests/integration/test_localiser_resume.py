"""The localiser killed with SIGKILL and restarted resumes from its saved pose, carried by the
odometry driven while it was down: its first pose is converged near the truth with no turn in
place; a saved pose older than `resume_max_age_s` is ignored (global localisation, as before)."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from evaluation.localiser.synthmap import rooms_and_corridor
from tests.integration.test_localiser_service import (
    SITE,
    MapServer,
    Player,
    Poses,
    error,
    trajectory,
)
from tests.support import PY, bus_args, wait_until


def localiser(procs, router: str, state_dir: Path, *extra: str):  # type: ignore[no-untyped-def]
    p = procs(
        PY,
        "-m",
        "services.localiser",
        "serve",
        *bus_args(router),
        "--set",
        f"site={SITE}",
        "--set",
        f"state_dir={state_dir}",
        *extra,
    )
    p.wait_for("localising", 60)
    return p


@pytest.mark.slow
def test_a_killed_localiser_resumes_from_its_saved_pose(router, bus, procs, tmp_path):
    grid = rooms_and_corridor()
    turn, drive = trajectory(grid, seed=3)
    MapServer(bus, grid)
    saved = tmp_path / "localiser-r1.json"
    loc = localiser(procs, router, tmp_path)
    poses, player = Poses(bus), Player(bus)

    def first_pose() -> bool:
        player.play(turn[:1])
        return bool(poses.got)

    assert wait_until(first_pose, 30)
    player.play(turn)
    half = len(drive) // 2
    player.play(drive[:half])
    assert wait_until(lambda: saved.exists(), 10)
    end = poses.at_stamp(player.last_stamp)
    assert end is not None and end["converged"], end
    player.play([drive[half - 1]] * 10)  # standing: the file catches up with the last pose
    loc.signal(signal.SIGKILL)
    loc.p.wait(10)
    rec = json.loads(saved.read_text())
    assert rec["odom"] is not None and rec["odom_seq"] >= 0

    player.play(drive[half:])  # the robot drives on while no localiser runs
    with poses.lock:
        poses.got.clear()
    loc2 = localiser(procs, router, tmp_path)

    def a_pose() -> bool:  # the last sample again, until the new localiser answers
        player.play([drive[-1]])
        return bool(poses.got)

    assert wait_until(a_pose, 30)
    with poses.lock:
        first = poses.got[0][1]
    truth = player.truth_at[player.last_stamp]
    assert first["converged"] and first["mode"] == "tracking", first
    e_m, e_deg = error(first, truth)
    assert e_m < 0.2 and e_deg < 5.0, (e_m, e_deg)
    assert "resuming from the saved pose" in loc2.output()

    # a saved pose older than allowed: global localisation from nothing
    loc2.signal(signal.SIGKILL)
    loc2.p.wait(10)
    with poses.lock:
        poses.got.clear()
    loc3 = localiser(procs, router, tmp_path, "--set", "resume_max_age_s=0.001")

    assert wait_until(a_pose, 30)
    with poses.lock:
        first = poses.got[0][1]
    assert not first["converged"] and first["mode"] == "global", first
    assert "localising globally" in loc3.output()
