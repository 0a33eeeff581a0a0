"""Scan matching keeps only the correction the scan pins down: a narrow scan of a corridor's
side walls says where across the corridor the robot is, not where along it."""

from __future__ import annotations

import math

import numpy as np

from services.mapper.scanmatch import Field, Window, match, transform

# a corridor along x, walls at y = 0 and y = 1.2 m, 20 m long; a room's corner at x = 12
WALLS = np.vstack([np.column_stack([np.arange(0, 20, 0.02), np.full(1000, y)]) for y in (0.0, 1.2)])
CORNER = np.vstack([WALLS, np.column_stack([np.full(60, 12.0), np.arange(0, 1.2, 0.02)])])


def side_walls_scan(true: tuple[float, float, float], walls: np.ndarray) -> np.ndarray:
    """Robot-frame points of the walls within 4 m ahead and 28.5 degrees of the heading."""
    c, s = math.cos(-true[2]), math.sin(-true[2])
    rel = walls - true[:2]
    pts = np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]])
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    keep = (np.abs(ang) <= math.radians(28.5)) & (np.hypot(*pts.T) < 4.0)
    return pts[keep][::3]


def test_along_a_corridor_the_prior_stays_and_across_it_the_scan_corrects():
    true = (5.0, 0.6, 0.0)
    pts = side_walls_scan(true, WALLS)
    field = Field(transform(pts, true), outlines=None)
    prior = (5.17, 0.68, 0.0)  # 17 cm along the corridor, 8 cm across it
    w = Window(0.3, math.radians(3), math.radians(0.5), subcell=True)
    free = match(field, pts, prior, w).pose
    pinned = match(field, pts, prior, Window(**{**w.__dict__, "min_curvature_ratio": 0.1})).pose
    assert abs(pinned[1] - true[1]) < 0.03 and abs(free[1] - true[1]) < 0.03  # across: corrected
    assert abs(pinned[0] - prior[0]) < 0.01  # along: the prior's, not the flat score's pick
    assert abs(free[0] - prior[0]) > 0.05, free  # the free match slides to some cell along it


def test_where_the_scan_sees_a_wall_ahead_both_directions_are_corrected():
    true = (9.5, 0.6, 0.0)
    pts = side_walls_scan(true, CORNER)
    field = Field(transform(pts, true))
    prior = (9.62, 0.66, 0.0)
    w = Window(0.3, math.radians(3), math.radians(0.5), subcell=True, min_curvature_ratio=0.1)
    got = match(field, pts, prior, w).pose
    assert math.hypot(got[0] - true[0], got[1] - true[1]) < 0.03, got
