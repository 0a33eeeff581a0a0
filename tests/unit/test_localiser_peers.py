"""A fleet's localiser leaves out the beams that end on another robot."""

from __future__ import annotations

import math

import numpy as np

from common.robots import RobotsOnSite
from services.localiser.peers import without_peers


def scan(ranges: list[float]) -> dict:
    n = len(ranges)
    return {
        "stamp_ns": 1,
        "angle_min": -math.radians(28.5),
        "angle_increment": math.radians(57.0) / (n - 1),
        "range_min_m": 0.5,
        "range_max_m": 8.0,
        "origin_forward_m": 0.1,
        "ranges_m": np.asarray(ranges, dtype=np.float32),
    }


def test_beams_ending_on_a_peer_are_dropped_and_the_others_kept():
    robots = RobotsOnSite(body_m=0.45, fresh_s=1.0)
    # r1 at (1, 1) facing +y; r2 stands 1.5 m ahead of its camera
    robots.on_pose("r2", {"stamp_ns": 1, "x": 1.0, "y": 2.6, "theta": 0.0})  # type: ignore[arg-type]
    robots.on_pose("r1", {"stamp_ns": 1, "x": 1.0, "y": 1.0, "theta": 0.0})  # type: ignore[arg-type]
    # beams 9.5 degrees apart: the second ends 0.50 m from r2's pose (kept), the next three
    # within 0.25 m (dropped); a beam without return stays one and is not counted
    s = scan([4.0, 1.5, 1.5, 1.5, 1.5, float("nan"), 4.0])
    before = s["ranges_m"].copy()
    out, dropped = without_peers(s, (1.0, 1.0, math.pi / 2), robots, "r1")  # type: ignore[arg-type]
    got = np.asarray(out["ranges_m"])
    assert dropped == 3
    assert np.isnan(got[2:6]).all() and got.tolist()[:2] == [4.0, 1.5] and got[6] == 4.0
    np.testing.assert_array_equal(s["ranges_m"], before)  # the caller's scan is unchanged
    # its own pose never hides its own beams; far from r2 nothing is dropped
    assert without_peers(s, (6.0, 1.0, math.pi / 2), robots, "r1")[1] == 0  # type: ignore[arg-type]


def test_a_scan_with_no_peer_in_view_is_passed_on_as_it_is():
    robots = RobotsOnSite(body_m=0.45, fresh_s=1.0)
    s = scan([2.0] * 5)
    out, dropped = without_peers(s, (0.0, 0.0, 0.0), robots, "r1")  # type: ignore[arg-type]
    assert out is s and dropped == 0
