"""What an ObstacleEvent shows people: the corridor polygon and the thinned blocking points,
in the map frame, within the schema's bounds."""

from __future__ import annotations

import numpy as np
import pytest

from common import codec, schemas
from common.errors import ValidationError
from evaluation.synthetic.depth_scene import box_frame
from services.obstacle_watch import corridor as cor
from services.obstacle_watch.display import MAX_POINTS, corridor_polygon, thin_points
from services.obstacle_watch.watch import ObstacleWatch, WatchParams

HW = WatchParams().half_width_m  # 0.23 m


def watch_on_path(waypoints: list[list[float]]) -> ObstacleWatch:
    w = ObstacleWatch(WatchParams())
    w.on_path({"status": "OK", "goal_id": "g", "waypoints": waypoints})
    w.on_pose({"x": 1.3, "y": 0.0, "theta": 0.0})
    return w


def test_the_event_carries_the_corridor_along_the_path_and_the_box_face_points():
    w = watch_on_path([[0, 0], [3, 0], [3, 3]])
    near = box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))])  # its face at map x = 2.0
    ev = w.on_frame(near, 0.0).event
    assert ev["blocked"]
    schemas.get("ObstacleEvent").validate(codec.decode(codec.encode(ev)))
    # from the robot to (3, 0), then up the second segment: left edges out, right edges back
    left = [[1.3, HW], [3.0, HW], [3.0 - HW, 0.0], [3.0 - HW, 3.0]]
    right = [[3.0 + HW, 3.0], [3.0 + HW, 0.0], [3.0, -HW], [1.3, -HW]]
    np.testing.assert_allclose(ev["corridor"], left + right, atol=1e-3)
    pts = np.array(ev["blocking_points"])
    assert 3 <= len(pts) <= MAX_POINTS
    assert np.all(np.abs(pts[:, 0] - 2.0) < 0.02) and np.all(np.abs(pts[:, 1]) <= 0.21)
    r = np.hypot(pts[:, 0] - 1.3, pts[:, 1])
    assert np.all(np.diff(r) >= 0)  # nearest the robot first
    assert len(codec.encode(ev)) < 1000


def test_a_clear_corridor_has_no_points_and_no_pose_places_nothing():
    w = watch_on_path([[0, 0], [3, 0]])
    ev = w.on_frame(box_frame([]), 0.0).event
    assert not ev["blocked"] and ev["blocking_points"] == [] and len(ev["corridor"]) == 4
    blind = ObstacleWatch(WatchParams())  # no pose: the corridor has no place in the map
    ev = blind.on_frame(box_frame([((0.5, -0.1, 0), (0.7, 0.1, 0.3))]), 0.0).event
    assert ev["blocked"] and ev["corridor"] == [] and ev["blocking_points"] == []


def test_a_path_of_many_short_segments_stays_within_the_schema():
    zigzag = [[0.1 * k, 0.05 * (k % 2)] for k in range(80)]
    w = watch_on_path(zigzag)
    w.on_pose({"x": 0.0, "y": 0.0, "theta": 0.0})
    wall = box_frame([((0.6, -3, 0), (0.7, 3, 2))])
    ev = w.on_frame(wall, 0.0).event
    assert len(ev["corridor"]) == 64 and 0 < len(ev["blocking_points"]) <= MAX_POINTS
    schemas.get("ObstacleEvent").validate(codec.decode(codec.encode(ev)))
    too_many = {**ev, "blocking_points": ev["blocking_points"] * 2 + [[0.0, 0.0]] * 64}
    with pytest.raises(ValidationError, match="blocking_points"):
        schemas.get("ObstacleEvent").validate(too_many)


def test_old_events_without_the_new_fields_get_empty_ones():
    old = {"stamp_ns": 1, "blocked": False, "distance_m": 0.0, "segment": 0, "points": 0}
    got = schemas.get("ObstacleEvent").validate({**old, "state": "clear"})
    assert got["corridor"] == [] and got["blocking_points"] == []


def test_thinning_keeps_one_point_a_cell_nearest_first():
    rng = np.random.default_rng(3)
    wall = np.column_stack([rng.uniform(0.55, 0.65, 50_000), rng.uniform(-3, 3, 50_000)])
    mask = np.ones(len(wall), dtype=bool)
    mask[::2] = False
    pts = thin_points(wall, mask)
    assert len(pts) == MAX_POINTS
    cells = {tuple(c) for c in np.floor(pts / 0.1).astype(int)}
    assert len(cells) == len(pts)  # one a cell
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert np.all(np.diff(r) >= 0) and r.max() < 2.0  # 120 cells: the nearest 64, |y| < 1.6 m
    np.testing.assert_array_equal(pts, thin_points(wall, mask))  # no randomness
    assert thin_points(wall, np.zeros(len(wall), dtype=bool)).shape == (0, 2)


def test_polygon_of_one_straight_box():
    poly = corridor_polygon(cor.straight(1.0, 0.2))
    np.testing.assert_allclose(poly, [[0, 0.2], [1, 0.2], [1, -0.2], [0, -0.2]])
    at_the_end = cor.along_path(np.array([[0.0, 0], [1, 0]]), (1, 0, 0), 0, 5, 0.2)
    assert corridor_polygon(at_the_end).shape == (0, 2)
