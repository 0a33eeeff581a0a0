"""The Foxglove converter: our messages to Foxglove schema objects, checked by decoding them."""

import base64
import json
import math

import numpy as np
import pytest

from common.paths import ROOT
from services.foxglove_bridge.convert import TOPICS, Converter, camera_transform, map_to_grid
from tests.foxglove_decode import decode_message

T0 = 1_700_000_000_123_456_789


def pose(x=1.0, y=2.0, theta=math.pi / 2, converged=True):
    return {
        "stamp_ns": T0,
        "x": x,
        "y": y,
        "theta": theta,
        "cov": [0.0] * 9,
        "converged": converged,
        "confidence": 0.9,
        "particles": 500,
        "mode": "tracking",
    }


def odom(x, y, theta):
    return {
        "stamp_ns": T0,
        "seq": 1,
        "x": x,
        "y": y,
        "theta": theta,
        "left_m": 0.0,
        "right_m": 0.0,
        "moving": False,
    }


def depth(w=8, h=6, pitch=0.0):
    d = np.full((h, w), 2000, dtype=np.uint16)
    d[0, 0] = 0
    return {
        "stamp_ns": T0,
        "seq": 3,
        "frame_id": "camera",
        "width": w,
        "height": h,
        "fx": 4.0,
        "fy": 4.0,
        "cx": 4.0,
        "cy": 3.0,
        "depth_mm": d,
        "min_range_m": 0.5,
        "max_range_m": 4.0,
        "mount": {"height_m": 0.5, "forward_m": 0.1, "pitch_rad": pitch},
    }


def by_topic(out):
    return {t: decode_message(m) for t, m in out}


def test_map_becomes_a_grid_with_origin_resolution_and_cells():
    occ = np.array([[0, 100, -1], [0, 0, 100]], dtype=np.int8)  # row 0 = lowest y
    m = {
        "stamp_ns": T0,
        "site": "lab",
        "version": 3,
        "resolution_m": 0.05,
        "origin": [-1.0, -2.0, 0.0],
        "width": 3,
        "height": 2,
        "occ": occ,
    }
    g = decode_message(map_to_grid(m))
    assert g["frameId"] == "map"
    assert g["pose"]["position"] == {"x": -1.0, "y": -2.0, "z": 0.0}
    assert g["cellSize"] == {"x": 0.05, "y": 0.05}
    assert g["columnCount"] == 3 and g["cellStride"] == 5 and g["rowStride"] == 15
    cells = np.frombuffer(base64.b64decode(g["data"]), dtype=np.uint8).reshape(2, 3, 5)
    assert cells[0, 0, :4].tolist() == [255, 255, 255, 255]  # free
    assert cells[0, 1, :4].tolist() == [0, 0, 0, 255]  # occupied
    assert cells[0, 2, 3] < 255  # unknown is see-through
    assert cells[:, :, 4].view(np.int8).tolist() == occ.tolist()
    assert [f["name"] for f in g["fields"]] == ["red", "green", "blue", "alpha", "occ"]
    assert g["timestamp"] == "2023-11-14T22:13:20.123456789Z"


def test_pose_gives_robot_track_and_map_to_odom():
    c = Converter()
    c.convert("Odometry", odom(0.5, 0.0, 0.0))
    out = by_topic(c.convert("PoseEstimate", pose(1.0, 2.0, math.pi / 2)))
    (robot,) = out["/robot"]["entities"]
    cube = robot["cubes"][0]
    assert robot["frameId"] == "map" and robot["id"] == "robot"
    assert cube["pose"]["position"]["x"] == pytest.approx(1.0)
    assert cube["pose"]["position"]["y"] == pytest.approx(2.0)
    q = cube["pose"]["orientation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.pi / 2)
    # map->odom composed with odom->base_link (0.5 m ahead) gives the estimated pose
    (tf,) = out["/tf"]["transforms"]
    assert (tf["parentFrameId"], tf["childFrameId"]) == ("map", "odom")
    assert tf["translation"]["x"] == pytest.approx(1.0)
    assert tf["translation"]["y"] == pytest.approx(1.5)
    c.convert("PoseEstimate", pose(1.5, 2.5, 0.0))
    track = decode_message(c.convert("PoseEstimate", pose(2.0, 3.0, 0.0))[2][1])
    assert [p["position"]["x"] for p in track["poses"]] == [1.0, 1.5, 2.0]


def test_the_track_is_sent_only_when_it_grows_by_a_step():
    c = Converter(track_step_m=0.05)
    assert "/track" in by_topic(c.convert("PoseEstimate", pose(1.0, 2.0, 0.0)))
    still = by_topic(c.convert("PoseEstimate", pose(1.03, 2.0, 0.5)))  # 3 cm on, turned
    assert "/track" not in still and "/robot" in still and "/tf" in still
    moved = by_topic(c.convert("PoseEstimate", pose(1.06, 2.0, 0.5)))["/track"]
    assert [p["position"]["x"] for p in moved["poses"]] == [1.0, 1.06]


def test_path_is_a_line_strip_through_the_waypoints():
    path = {
        "stamp_ns": T0,
        "goal_id": "g",
        "status": "OK",
        "message": "",
        "waypoints": [[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]],
        "raw_length_m": 3.0,
        "length_m": 3.0,
        "map_version": 1,
        "time_ms": 1.0,
    }
    (entity,) = by_topic(Converter().convert("Path", path))["/path"]["entities"]
    (line,) = entity["lines"]
    assert [(p["x"], p["y"]) for p in line["points"]] == [(0.0, 0.0), (1.0, 0.0), (1.0, 2.0)]
    assert line["type"] == "LINE_STRIP"


def test_camera_mount_level_maps_the_optical_axis_to_robot_forward():
    tf = decode_message(camera_transform(depth()))
    assert (tf["parentFrameId"], tf["childFrameId"]) == ("base_link", "camera")
    assert tf["translation"] == {"x": 0.1, "y": 0.0, "z": 0.5}
    q = tf["rotation"]
    # the optical z axis (0, 0, 1) rotated by q points along base +x
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    axis = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    assert axis == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    # pitched down: the view axis points below the horizon
    q = decode_message(camera_transform(depth(pitch=0.3)))["rotation"]
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    assert 1 - 2 * (x * x + y * y) == pytest.approx(-math.sin(0.3))


def test_depth_is_16uc1_millimetres_rate_limited_and_a_cloud():
    c = Converter(depth_period_ns=500_000_000, depth_stride=2, cloud_stride=1)
    out = by_topic(c.convert("DepthFrame", depth()))
    img = out["/depth"]
    assert (img["encoding"], img["width"], img["height"], img["step"]) == ("16UC1", 4, 3, 8)
    px = np.frombuffer(base64.b64decode(img["data"]), dtype="<u2")
    assert px[0] == 0 and px[1] == 2000
    cloud = out["/depth/points"]
    xyz = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
    assert len(xyz) == 8 * 6 - 1  # the pixel with no return is left out
    assert np.allclose(xyz[:, 2], 2.0)
    later = depth()
    later["stamp_ns"] = T0 + 100_000_000
    assert c.convert("DepthFrame", later) == []  # within the 0.5 s period
    later["stamp_ns"] = T0 + 600_000_000
    assert {t for t, _ in c.convert("DepthFrame", later)} == {"/tf", "/depth", "/depth/points"}


def test_nav_state_and_obstacle_become_log_lines():
    nav = {
        "stamp_ns": T0,
        "state": "failed",
        "goal": [7.9, 2.8],
        "goal_id": "g1",
        "segment": 1,
        "segments": 3,
        "progress": 0.25,
        "reason": "no path",
    }
    c = Converter()
    (log,) = by_topic(c.convert("NavState", nav)).values()
    assert c.convert("NavState", {**nav, "progress": 0.3}) == []  # a line per change only
    assert len(c.convert("NavState", {**nav, "segment": 2})) == 1
    assert log["level"] == "ERROR" and log["name"] == "navigator"
    assert "failed" in log["message"] and "(7.90, 2.80)" in log["message"]
    assert "no path" in log["message"]
    ob = {
        "stamp_ns": T0,
        "blocked": True,
        "distance_m": 0.8,
        "segment": 0,
        "points": 120,
        "state": "blocked",
    }
    c = Converter()
    out = by_topic(c.convert("ObstacleEvent", ob))
    # same state: no line
    assert [t for t, _ in c.convert("ObstacleEvent", ob)] == ["/obstacle", "/obstacle/points"]
    (box,) = out["/obstacle"]["entities"]
    assert box["frameId"] == "base_link"
    assert box["cubes"][0]["pose"]["position"]["x"] == pytest.approx(0.8)
    assert out["/log"]["level"] == "WARNING" and "120 points" in out["/log"]["message"]
    ob.update(blocked=False, state="clear")
    cleared = by_topic(Converter().convert("ObstacleEvent", ob))["/obstacle"]
    assert cleared["deletions"][0]["id"] == "obstacle"


def test_the_corridor_is_a_band_and_the_blocking_points_a_cloud_in_the_map_frame():
    left = [[1.3, 0.23], [3.0, 0.23], [2.77, 0.0], [2.77, 3.0]]
    right = [[3.23, 3.0], [3.23, 0.0], [3.0, -0.23], [1.3, -0.23]]
    ob = {
        "stamp_ns": T0,
        "blocked": True,
        "distance_m": 0.7,
        "segment": 0,
        "points": 900,
        "state": "blocked",
        "corridor": left + right,
        "blocking_points": [[2.0, -0.15], [2.0, 0.05], [2.01, 0.15]],
    }
    out = by_topic(Converter().convert("ObstacleEvent", ob))
    (band,) = out["/obstacle"]["entities"]
    assert band["frameId"] == "map" and not band["cubes"]  # the box only without a corridor
    (loop,) = band["lines"]
    assert loop["type"] == "LINE_LOOP"
    np.testing.assert_allclose([[p["x"], p["y"]] for p in loop["points"]], left + right)
    (tri,) = band["triangles"]
    assert tri["color"]["r"] == 1.0  # red: blocked
    idx = np.array(tri["indices"]).reshape(-1, 3)
    assert len(idx) == 6  # two triangles for each of the 3 steps along the band
    # every triangle has a left vertex and a right one, so the fill stays inside the band
    assert all(min(t) < 4 <= max(t) for t in idx) and set(idx.ravel()) == set(range(8))
    cloud = out["/obstacle/points"]
    assert cloud["frameId"] == "map" and cloud["pointStride"] == 12
    xyz = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(xyz[:, :2], ob["blocking_points"], atol=1e-6)
    assert np.all(xyz[:, 2] > 0)
    clear = {**ob, "blocked": False, "state": "clear", "blocking_points": []}
    out = by_topic(Converter().convert("ObstacleEvent", clear))
    assert out["/obstacle"]["entities"][0]["triangles"][0]["color"]["g"] > 0.5  # teal: clear
    assert base64.b64decode(out["/obstacle/points"]["data"]) == b""  # the last points go


def test_messages_without_a_picture_give_nothing():
    assert Converter().convert("MotorState", {"stamp_ns": T0}) == []
    assert Converter().convert("Map", {"stamp_ns": T0, "width": 1, "height": 1}) == []


def test_layout_shows_only_topics_the_converter_writes():
    layout = json.loads((ROOT / "deploy" / "foxglove" / "layout.json").read_text())
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "base_link"
    shown = set(three_d["topics"]) | {
        v["imageMode"]["imageTopic"] for k, v in panels.items() if k.startswith("Image!")
    }
    shown |= {v["topicToRender"] for k, v in panels.items() if k.startswith("RosOut!")}
    assert shown <= set(TOPICS)
    assert {"/map", "/robot", "/path", "/depth", "/log"} <= shown

    # the split tree names only panels that are configured
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
