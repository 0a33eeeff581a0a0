"""The console's server side: what the page is sent, and what its buttons put on the bus."""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import math
import threading

import aiohttp
import cv2
import numpy as np
import pytest

from common.bus import Bus, MemoryTransport
from common.errors import MessageError
from common.gridmap import GridMap
from evaluation.synthetic.depth_scene import box_frame
from services.console import view
from services.console.board import Board
from services.console.main import ConsoleConfig, WhileWatched, robot_page
from services.console.steer import Steering
from services.console.web import ConsoleServer, same_origin
from services.obstacle_watch.watch import ObstacleWatch, WatchParams
from tests.support import free_port


def pose(x: float, y: float, var: float = 0.01) -> dict:
    return {
        "stamp_ns": 1,
        "x": x,
        "y": y,
        "theta": 0.5,
        "cov": [var, 0, 0, 0, var, 0, 0, 0, 0.04],
        "converged": True,
        "confidence": 0.9,
        "particles": 500,
        "mode": "tracking",
    }


def path(points: list[list[float]]) -> dict:
    return {
        "stamp_ns": 1,
        "goal_id": "g",
        "status": "ok",
        "message": "",
        "waypoints": points,
        "raw_length_m": 4.0,
        "length_m": 4.0,
        "map_version": 2,
        "time_ms": 1.0,
    }


def test_the_map_image_is_a_png_of_the_grid_with_the_top_row_the_largest_y():
    occ = np.zeros((4, 6), dtype=np.int8)
    occ[0, 0] = 100  # lowest y, lowest x
    occ[3, 5] = -1
    img = view.map_image(GridMap(occ, 0.05, (1.0, -2.0), version=3))
    assert (img["width"], img["height"], img["version"]) == (6, 4, 3)
    assert img["origin"] == [1.0, -2.0] and img["resolution_m"] == 0.05
    png = base64.b64decode(img["png"].removeprefix("data:image/png;base64,"))
    pixels = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert pixels.shape == (4, 6)
    assert pixels[3, 0] == view.OCCUPIED  # bottom-left on screen
    assert pixels[0, 5] == view.UNKNOWN
    assert pixels[1, 1] == view.FREE


def test_pose_view_gives_a_two_sigma_radius_from_the_covariance():
    v = view.pose_view(pose(1.23456, 2.0, var=0.0008))  # sigma 0.04 m in x and y
    assert v["x"] == 1.235 and v["theta"] == 0.5
    assert v["sigma_m"] == pytest.approx(2 * math.sqrt(0.0016), abs=1e-3)
    assert v["sigma_theta"] == pytest.approx(0.4, abs=1e-3)


def test_the_track_keeps_poses_a_step_apart_and_only_the_newest():
    t = view.Track(min_step_m=0.1, max_points=3)
    kept = [t.add(x, 0.0) for x in (0.0, 0.05, 0.12, 0.3, 0.5)]
    assert kept == [True, False, True, True, True]
    assert t.points == [[0.12, 0.0], [0.3, 0.0], [0.5, 0.0]]


def test_a_blocking_obstacle_is_placed_on_the_path_ahead_of_the_robot():
    wps = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]
    ev = {
        "stamp_ns": 1,
        "blocked": True,
        "distance_m": 1.5,
        "segment": 0,
        "points": 40,
        "state": "blocked",
    }
    v = view.obstacle_view(ev, wps, pose(1.0, 0.1))  # type: ignore[arg-type]
    assert v["at"] == [2.0, 0.5]
    clear = view.obstacle_view({**ev, "blocked": False, "state": "clear"}, wps, None)  # type: ignore[arg-type]
    assert clear["at"] is None


def test_the_page_gets_the_watched_corridor_and_the_points_blocking_it():
    w = ObstacleWatch(WatchParams())
    w.on_path({"status": "OK", "goal_id": "g", "waypoints": [[0, 0], [3, 0], [3, 3]]})
    w.on_pose({"x": 1.3, "y": 0.0, "theta": 0.0})
    ev = w.on_frame(box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))]), 0.0).event  # at x = 2
    board = Board()
    board.on_path(path([[0, 0], [3, 0], [3, 3]]))  # type: ignore[arg-type]
    board.on_pose(pose(1.3, 0.0))  # type: ignore[arg-type]
    board.on_obstacle(ev)
    shown = board.changes({})["obstacle"]
    assert shown["blocked"] and shown["at"] == pytest.approx([2.0, 0.0], abs=0.02)
    assert len(shown["corridor"]) == 8  # two boxes: the robot to (3, 0), then up to (3, 3)
    assert shown["corridor"][0] == [1.3, 0.23] and shown["corridor"][-1] == [1.3, -0.23]
    dots = np.array(shown["blocking"])
    assert len(dots) >= 3 and np.all(np.abs(dots[:, 0] - 2.0) <= 0.02)
    clear = view.obstacle_view({**ev, "corridor": [], "blocking_points": []}, [], None)
    assert clear["corridor"] == [] and clear["blocking"] == []


def test_a_client_is_sent_only_what_changed_and_the_track_points_it_lacks():
    board = Board(track_step_m=0.1, track_points=100)
    seen: dict[str, int] = {}
    assert board.changes(seen) == {}
    board.on_pose(pose(0.0, 0.0))  # type: ignore[arg-type]
    board.on_path(path([[0.0, 0.0], [4.0, 0.0]]))  # type: ignore[arg-type]
    first = board.changes(seen)
    assert set(first) == {"pose", "path", "track_add", "track_total"}
    assert first["track_add"] == [[0.0, 0.0]] and first["path"]["waypoints"][1] == [4.0, 0.0]
    assert board.changes(seen) == {}
    board.on_pose(pose(0.5, 0.0))  # type: ignore[arg-type]
    board.on_pose(pose(0.52, 0.0))  # type: ignore[arg-type]  # too close: not in the track
    second = board.changes(seen)
    assert second["pose"]["x"] == 0.52 and second["track_add"] == [[0.5, 0.0]]
    board.on_pose({**pose(3.0, 3.0), "converged": False})  # type: ignore[arg-type]
    assert "track_add" not in board.changes(seen)  # a guess is no part of the track
    late: dict[str, int] = {}  # a page opened later gets the whole track
    assert board.changes(late)["track_add"] == [[0.0, 0.0], [0.5, 0.0]]


def test_health_has_one_line_per_service_with_what_it_waits_for():
    board = Board()
    board.on_alive("kinbot/r1/health/planner", True)
    board.on_alive("kinbot/r1/health/navigator", True)
    board.on_alive("kinbot/r1/health/navigator", False)
    board.on_stats({"localiser": {"waiting_for": "map", "uptime_s": 3.21, "errors": 0}})
    lines = board.changes({})["health"]
    assert [(h["service"], h["alive"]) for h in lines] == [
        ("localiser", False),
        ("navigator", False),
        ("planner", True),
    ]
    assert lines[0]["waiting_for"] == "map" and lines[0]["uptime_s"] == 3.2


def test_the_buttons_put_goal_relocalise_and_stop_on_the_operators_keys():
    bus = Bus(MemoryTransport(), "r1")
    got: list[tuple[str, dict]] = []
    for key, schema in (
        ("goal", "Goal"),
        ("pose/global", "LocaliseGlobal"),
        ("stop", "OperatorStop"),
    ):
        bus.subscribe(f"kinbot/r1/{key}", schema, lambda m, k: got.append((k, m)))
    s = Steering(bus)
    s.handle({"cmd": "goal", "x": 7.9, "y": 2.8})
    s.handle({"cmd": "localise"})
    s.handle({"cmd": "pause"})
    s.handle({"cmd": "resume"})
    assert [k for k, _ in got] == [
        "kinbot/r1/goal",
        "kinbot/r1/pose/global",
        "kinbot/r1/stop",
        "kinbot/r1/stop",
    ]
    assert (got[0][1]["x"], got[0][1]["y"], got[0][1]["id"]) == (7.9, 2.8, "console-1")
    assert [(m["hold"], m["by"]) for _, m in got[2:]] == [(True, "console"), (False, "console")]
    for bad in (
        {"cmd": "goal", "x": "7", "y": 1},
        {"cmd": "goal", "x": math.nan, "y": 1},
        {"cmd": "drive"},
    ):
        with pytest.raises(MessageError):
            s.handle(bad)
    assert len(got) == 4


def test_only_the_consoles_own_page_may_open_its_websocket():
    assert same_origin("http://127.0.0.1:8080", "127.0.0.1:8080")
    assert same_origin(None, "127.0.0.1:8080")  # a tool, not a browser
    assert not same_origin("https://evil.example", "127.0.0.1:8080")
    assert not same_origin("http://127.0.0.1:9999", "127.0.0.1:8080")


def test_obstacle_events_are_taken_only_while_a_page_is_open_and_a_closed_ones_forgotten():
    bus = Bus(MemoryTransport(), "r1")
    board = Board()
    watched = WhileWatched(bus, board)
    w = ObstacleWatch(WatchParams())
    w.on_pose({"x": 0.0, "y": 0.0, "theta": 0.0})
    ev = w.on_frame(box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))]), 0.0).event
    bus.publish("kinbot/r1/obstacle", "ObstacleEvent", ev)
    assert board.counts["obstacles"] == 0  # nobody watches: not even decoded
    watched.pages(1)
    watched.pages(2)  # a second page: still one subscription
    bus.publish("kinbot/r1/obstacle", "ObstacleEvent", ev)
    assert board.counts["obstacles"] == 1 and board.changes({})["obstacle"]["blocked"]
    watched.pages(1)
    watched.pages(0)
    bus.publish("kinbot/r1/obstacle", "ObstacleEvent", ev)
    assert board.counts["obstacles"] == 1
    assert "obstacle" not in board.changes({})  # the next page is not shown a stale one


def test_a_fleets_console_has_a_page_per_robot_that_steers_it_and_draws_the_others():
    bus = Bus(MemoryTransport(), "r1")
    goals: list[str] = []
    for r in ("r1", "r2"):
        bus.subscribe(f"kinbot/{r}/goal", "Goal", lambda _m, k: goals.append(k))
    pages = {r: robot_page(ConsoleConfig(), bus, r)[0] for r in ("r1", "r2")}
    server = ConsoleServer(pages, logging.getLogger("console"), 50.0)
    port, started = free_port(), threading.Event()
    threading.Thread(target=server.serve, args=("127.0.0.1", port, started), daemon=True).start()
    assert started.wait(30) and server.url
    bus.publish("kinbot/r1/pose", "PoseEstimate", pose(2.0, 1.0))

    async def page(robot: str) -> list[dict]:
        got: list[dict] = []
        async with aiohttp.ClientSession() as http:
            url = f"http://127.0.0.1:{port}/ws?robot={robot}"
            async with http.ws_connect(url) as ws:
                while not any("others" in u and u["others"] for u in got):
                    got.append(json.loads((await ws.receive()).data))
                await ws.send_str(json.dumps({"cmd": "goal", "x": 1.0, "y": 2.0}))
                while "ack" not in got[-1]:
                    got.append(json.loads((await ws.receive()).data))
            async with http.get(f"http://127.0.0.1:{port}/ws?robot=r9") as resp:
                got.append({"status": resp.status})
        return got

    try:
        got = asyncio.run(asyncio.wait_for(page("r2"), 30))
    finally:
        server.stop()
    assert got[0]["robot"] == "r2" and got[0]["robots"] == ["r1", "r2"]
    others = next(u["others"] for u in got if u.get("others"))
    assert list(others) == ["r1"] and others["r1"]["x"] == 2.0
    assert got[-2]["ack"]["ok"] and goals == ["kinbot/r2/goal"]  # r2's page drives r2 only
    assert got[-1]["status"] == 404  # a robot the console does not have
