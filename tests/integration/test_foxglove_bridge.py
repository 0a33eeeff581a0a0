"""The live Foxglove bridge over a loopback router, seen by a plain WebSocket client speaking
the Foxglove WebSocket protocol (no app): advertise, subscribe, binary message data."""

import base64
import itertools
import json
import math
import signal
import struct
import time

import numpy as np
from websockets.sync.client import connect

from common.bus import Bus
from common.waiting import Deadline
from evaluation.synthetic.depth_scene import box_frame
from tests.foxglove_decode import decode
from tests.support import PY, Proc, bus_args, free_port, tracked_pose, wait_until

SITE = "fox"
OCC = np.zeros((4, 6), dtype=np.int8)
OCC[1, 2] = 100
WANTED = {
    "/map",
    "/robot",
    "/track",
    "/path",
    "/depth",
    "/tf",
    "/log",
    "/obstacle",
    "/obstacle/points",
}


PATH = {
    "goal_id": "g7",
    "status": "OK",
    "message": "",
    "waypoints": [[0.5, 0.5], [2.0, 0.5], [2.0, 1.5]],
    "raw_length_m": 2.5,
    "length_m": 2.5,
    "map_version": 1,
    "time_ms": 1.0,
}
OBSTACLE = {  # the corridor from the robot at (1.5, 0.75) along the path, blocked at 0.4 m
    "blocked": True,
    "distance_m": 0.4,
    "segment": 0,
    "points": 300,
    "state": "blocked",
    "corridor": [[1.5, 0.98], [2.0, 0.98], [2.0, 0.52], [1.5, 0.52]],
    "blocking_points": [[1.9, 0.7], [1.9, 0.8]],
}
NAV = {
    "state": "driving",
    "goal": [2.0, 1.5],
    "goal_id": "g7",
    "segment": 1,
    "segments": 2,
    "progress": 0.5,
    "reason": "",
}


def answer_map(bus: Bus) -> None:
    def reply(_req, _key, _params):
        return {
            "stamp_ns": time.time_ns(),
            "site": SITE,
            "version": 1,
            "resolution_m": 0.1,
            "origin": [-0.3, -0.2],
            "width": 6,
            "height": 4,
            "occ": OCC,
        }

    bus.queryable(f"kinbot/site/{SITE}/map", "Map", reply, "MapRequest")


def publish_all(bus: Bus, n: int) -> None:
    now = time.time_ns()
    bus.publish("kinbot/r1/pose", "PoseEstimate", tracked_pose(1.5, 0.75, 0.5))
    bus.publish("kinbot/r1/path", "Path", {**PATH, "stamp_ns": now})
    bus.publish("kinbot/r1/obstacle", "ObstacleEvent", {**OBSTACLE, "stamp_ns": now})
    # the log gets a line per change of nav state: a new goal id each time
    bus.publish("kinbot/r1/nav/state", "NavState", {**NAV, "stamp_ns": now, "goal_id": f"g{n}"})
    bus.publish("kinbot/r1/depth", "DepthFrame", box_frame([], stamp_ns=now, seq=1))


def start_bridge(procs, router: str, *settings: str) -> tuple[Proc, int]:
    """The bridge for SITE on a free loopback port, with extra `--set KEY=VALUE` settings."""
    port = free_port()
    sets = [arg for kv in (f"site={SITE}", f"port={port}", *settings) for arg in ("--set", kv)]
    return procs(PY, "-m", "services.foxglove_bridge", "serve", *sets, *bus_args(router)), port


def test_pose_path_map_and_depth_reach_a_foxglove_client(procs, router, bus):
    answer_map(bus)
    bridge, port = start_bridge(procs, router, "depth_rate_hz=0")
    bridge.wait_for("foxglove server on")
    protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    # the server leaves the closing handshake unanswered: do not wait the default 10 s for it
    with connect(f"ws://127.0.0.1:{port}", subprotocols=protocols, close_timeout=0.5) as ws:
        assert ws.subprotocol in protocols
        info = json.loads(ws.recv(timeout=20))
        assert info["op"] == "serverInfo" and info["name"] == "kinbot"
        channels: dict[int, dict] = {}  # channel id -> its advertisement
        subscribed: dict[int, int] = {}  # subscription id -> channel id
        got: dict[str, dict] = {}  # topic -> latest decoded message
        logs: list[str] = []
        deadline, rounds = Deadline(60), itertools.count()
        while not set(got) >= WANTED:
            assert not deadline.expired(), (sorted(got), bridge.output())
            # until each topic is advertised and its data has arrived
            publish_all(bus, next(rounds))
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    new = [c for c in msg["channels"] if c["topic"] in WANTED]
                    for c in new:
                        channels[c["id"]] = c
                        subscribed[len(subscribed) + 1] = c["id"]
                    subs = [
                        {"id": s, "channelId": c}
                        for s, c in subscribed.items()
                        if c in {n["id"] for n in new}
                    ]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert frame[0] == 0x01  # message data: sub id u32, log time u64, payload
            sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
            ch = channels[subscribed[sub_id]]
            assert ch["encoding"] == "protobuf" and ch["schemaEncoding"] == "protobuf"
            schema = base64.b64decode(ch["schema"])
            got[ch["topic"]] = decode(ch["schemaName"], schema, frame[13:])
            if ch["topic"] == "/log":  # nav and obstacle lines share it
                logs.append(got["/log"]["message"])

    cube = got["/robot"]["entities"][0]["cubes"][0]["pose"]
    assert (cube["position"]["x"], cube["position"]["y"]) == (1.5, 0.75)
    heading = 2 * math.atan2(cube["orientation"]["z"], cube["orientation"]["w"])
    assert abs(heading - 0.5) < 1e-9
    line = got["/path"]["entities"][0]["lines"][0]
    assert [(p["x"], p["y"]) for p in line["points"]] == [(0.5, 0.5), (2.0, 0.5), (2.0, 1.5)]
    grid = got["/map"]
    assert grid["columnCount"] == 6 and grid["cellSize"] == {"x": 0.1, "y": 0.1}
    assert (grid["pose"]["position"]["x"], grid["pose"]["position"]["y"]) == (-0.3, -0.2)
    cells = np.frombuffer(base64.b64decode(grid["data"]), dtype=np.uint8).reshape(4, 6, 5)
    assert cells[..., 4].view(np.int8).tolist() == OCC.tolist()
    assert got["/depth"]["encoding"] == "16UC1"
    assert any("driving" in m for m in logs), logs
    band = got["/obstacle"]["entities"][0]
    assert band["frameId"] == "map" and len(band["triangles"][0]["indices"]) == 6
    assert [[p["x"], p["y"]] for p in band["lines"][0]["points"]] == OBSTACLE["corridor"]
    cloud = got["/obstacle/points"]
    assert cloud["frameId"] == "map"
    xyz = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(xyz[:, :2], OBSTACLE["blocking_points"], atol=1e-6)
    assert got["/track"]["poses"][-1]["position"]["x"] == 1.5

    bridge.signal(signal.SIGTERM)
    assert bridge.p.wait(timeout=20) == 0, bridge.output()


def test_ready_with_stats_and_sigint_withdraws_the_token(procs, router, bus):
    bridge, _port = start_bridge(procs, router)
    health = "kinbot/r1/health/foxglove_bridge"
    assert wait_until(lambda: bus.alive("kinbot/r1/health/*") == [health], 30), bridge.output()
    (stats,) = bus.get("kinbot/r1/foxglove_bridge/stats", "Stats")
    assert stats.msg["service"] == "foxglove_bridge" and stats.msg["ready"]
    bridge.signal(signal.SIGINT)
    assert bridge.p.wait(timeout=20) == 0, bridge.output()
    assert wait_until(lambda: bus.alive("kinbot/r1/health/*") == [], 30)
