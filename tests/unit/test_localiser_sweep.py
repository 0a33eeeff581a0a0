"""The scan-fit sweep: what it keeps while the robot stands, turns and drives."""

from __future__ import annotations

import math

import numpy as np

from services.localiser.beams import Beams
from services.localiser.scanfit import Sweep

FOV = (-math.radians(28.5), math.radians(28.5))  # the Kinect's virtual laser


def beams(n: int = 10) -> Beams:
    a = np.linspace(*FOV, n)
    r = np.full(n, 2.0)
    return Beams(angles=a, ranges_m=r, bx=r * np.cos(a), by=r * np.sin(a), origin_forward_m=0.0)


def test_a_robot_standing_still_keeps_one_scan_and_its_coverage():
    s = Sweep()
    for _ in range(3000):  # 100 s of frames at 30 Hz
        s.add(np.array([1.0, 2.0, 0.3]), beams(), FOV)
    assert len(s) == 1
    assert s.coverage(np.array([1.0, 2.0, 0.3])) == 4 / 72 * 3  # 57 deg: 12 of 72 bins
    assert s.travel_m() == 0.0


def test_a_slow_turn_still_adds_scans_and_covers_the_circle():
    s = Sweep()
    step = math.radians(0.2)  # below the same-pose tolerance per frame
    turns = np.arange(0, 2 * math.pi, step)
    for th in turns:
        s.add(np.array([0.0, 0.0, th]), beams(), FOV)
    # a scan kept every 3 frames (0.6 deg): the tolerance bounds the drift of a replaced run
    assert len(turns) / 4 < len(s) < len(turns) / 2
    assert s.coverage(np.array([0.0, 0.0, turns[-1]])) == 1.0


def test_half_a_turn_covers_half_the_circle_and_the_fov():
    s = Sweep()
    for th in np.linspace(0, math.pi, 200):
        s.add(np.array([0.0, 0.0, th]), beams(), FOV)
    cover = s.coverage(np.array([0.0, 0.0, 0.0]))
    expect = (math.pi + FOV[1] - FOV[0]) / (2 * math.pi)
    assert abs(cover - expect) <= 2 / 72


def test_travel_and_rotation_bound_what_is_kept():
    s = Sweep(max_rotation=math.pi, max_travel_m=1.0)
    for i in range(400):
        s.add(np.array([0.01 * i, 0.0, 0.0]), beams(), FOV)  # 4 m straight
    assert 0.95 <= s.travel_m() <= 1.0
    s.clear()
    for th in np.linspace(0, 4 * math.pi, 400):
        s.add(np.array([0.0, 0.0, th]), beams(), FOV)
    half = (math.pi + FOV[1] - FOV[0]) / (2 * math.pi)  # pi of turn is kept, and the fov
    assert s.travel_m() == 0.0 and abs(s.coverage(np.array([0, 0, 4 * math.pi])) - half) <= 2 / 72
    assert len(s) <= math.pi / (4 * math.pi / 399) + 2
