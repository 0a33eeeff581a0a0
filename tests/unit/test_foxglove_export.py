"""Export of a recording to Foxglove schemas, read back with the mcap library."""

import base64
import subprocess
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from common import codec
from common.gridmap import load_map_server
from common.recording import KeyWriter
from evaluation.synthetic.depth_scene import box_frame
from services.obstacle_watch.watch import ObstacleWatch, WatchParams
from tests.foxglove_decode import decode
from tests.support import DATA, PY, ROOT

T0 = 1_700_000_000 * 10**9
POSE = {
    "stamp_ns": T0,
    "x": 1.25,
    "y": -0.5,
    "theta": 0.0,
    "cov": [0.0] * 9,
    "converged": True,
    "confidence": 0.9,
    "particles": 100,
    "mode": "tracking",
}
PATH = {
    "stamp_ns": T0,
    "goal_id": "g",
    "status": "OK",
    "message": "",
    "waypoints": [[1.25, -0.5], [3.0, -0.5]],
    "raw_length_m": 1.75,
    "length_m": 1.75,
    "map_version": 1,
    "time_ms": 2.0,
}


def recording(path: Path) -> None:
    with open(path, "wb") as out:
        w = KeyWriter(out)
        w.add("kinbot/r1/pose", codec.encode(POSE), T0 + 1)
        w.add("kinbot/r1/path", codec.encode(PATH), T0 + 2)
        w.add("kinbot/r1/depth", codec.encode(box_frame([], stamp_ns=T0, seq=0)), T0 + 3)
        w.add("kinbot/r1/pose", b"\xc1 not msgpack", T0 + 4)  # left out, not fatal
        # the simulator's own depth is not the robot's: not converted
        w.add("kinbot/sim/r1/depth", codec.encode(box_frame([], stamp_ns=T0, seq=0)), T0 + 5)
        w.finish()


def export(src: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    cmd = [PY, "-m", "services.foxglove_bridge", "export", str(src), str(out), *extra]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)


def read(path: Path) -> list[tuple[str, str, str, bytes, bytes, int]]:
    with open(path, "rb") as f:
        return [
            (
                ch.topic,
                ch.message_encoding,
                sch.name if sch else "",
                sch.data if sch else b"",
                m.data,
                m.log_time,
            )
            for sch, ch, m in make_reader(f).iter_messages()
        ]


def test_export_writes_foxglove_channels_with_the_original_times(tmp_path: Path) -> None:
    src, out = tmp_path / "run.mcap", tmp_path / "fox.mcap"
    recording(src)
    r = export(src, out)
    assert r.returncode == 0, r.stderr
    msgs = read(out)
    schemas = {topic: name for topic, _enc, name, *_ in msgs}
    assert schemas == {
        "/tf": "foxglove.FrameTransforms",
        "/robot": "foxglove.SceneUpdate",
        "/track": "foxglove.PosesInFrame",
        "/path": "foxglove.SceneUpdate",
        "/depth": "foxglove.RawImage",
        "/depth/points": "foxglove.PointCloud",
    }
    assert {enc for _t, enc, *_ in msgs} == {"protobuf"}
    assert [m[0] for m in msgs].count("/depth") == 1
    _topic, _enc, name, data, payload, log_time = next(m for m in msgs if m[0] == "/robot")
    cube = decode(name, data, payload)["entities"][0]["cubes"][0]
    assert (cube["pose"]["position"]["x"], cube["pose"]["position"]["y"]) == (1.25, -0.5)
    assert log_time == T0 + 1
    *_, data, payload, _t = next(m for m in msgs if m[0] == "/path")
    line = decode("foxglove.SceneUpdate", data, payload)["entities"][0]["lines"][0]
    assert [(p["x"], p["y"]) for p in line["points"]] == [(1.25, -0.5), (3.0, -0.5)]
    *_, data, payload, _t = next(m for m in msgs if m[0] == "/depth")
    img = decode("foxglove.RawImage", data, payload)
    assert img["encoding"] == "16UC1" and img["width"] == 640 and img["height"] == 480


def test_keep_msgpack_copies_the_original_channels(tmp_path: Path) -> None:
    src, out = tmp_path / "run.mcap", tmp_path / "fox.mcap"
    recording(src)
    assert export(src, out, "--keep-msgpack").returncode == 0
    msgs = read(out)
    kept = [(t, enc, name) for t, enc, name, *_ in msgs if enc == "msgpack"]
    assert sorted(set(kept)) == [
        ("kinbot/r1/depth", "msgpack", "DepthFrame"),
        ("kinbot/r1/path", "msgpack", "Path"),
        ("kinbot/r1/pose", "msgpack", "PoseEstimate"),
        ("kinbot/sim/r1/depth", "msgpack", "DepthFrame"),
    ]
    assert len(kept) == 5  # the unreadable pose too: a copy, byte for byte
    assert next(p for t, *_, p, _lt in msgs if t == "kinbot/r1/path") == codec.encode(PATH)


def test_missing_recording_is_an_error(tmp_path: Path) -> None:
    r = export(tmp_path / "none.mcap", tmp_path / "out.mcap")
    assert r.returncode == 2 and "error" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_map_given_is_written_at_the_start_of_the_recording(tmp_path: Path) -> None:
    src, out = tmp_path / "run.mcap", tmp_path / "fox.mcap"
    recording(src)
    willow = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"
    r = export(src, out, "--map", str(willow), "--site", "willow")
    assert r.returncode == 0, r.stderr
    msgs = read(out)
    assert msgs[0][0] == "/map" and msgs[0][2] == "foxglove.Grid" and msgs[0][5] == T0 + 1
    grid = decode("foxglove.Grid", msgs[0][3], msgs[0][4])
    site = load_map_server(willow)
    assert grid["columnCount"] == site.shape[1] and grid["cellSize"]["x"] == site.resolution_m
    assert grid["pose"]["position"]["x"] == site.origin_xy_m[0]
    assert [m[0] for m in msgs].count("/map") == 1
    bad = export(src, tmp_path / "x.mcap", "--map", str(tmp_path / "none.yaml"))
    assert bad.returncode == 2 and "error" in bad.stderr


def test_the_recorders_export_command_writes_the_same_file(tmp_path: Path) -> None:
    src = tmp_path / "run.mcap"
    recording(src)
    assert export(src, tmp_path / "a.mcap", "--keep-msgpack").returncode == 0
    cmd = [
        PY,
        "-m",
        "services.recorder",
        "export",
        "--foxglove",
        str(src),
        str(tmp_path / "b.mcap"),
    ]
    r = subprocess.run(
        [*cmd, "--keep-msgpack"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert read(tmp_path / "b.mcap") == read(tmp_path / "a.mcap")
    no_format = subprocess.run(cmd[:4] + cmd[5:], cwd=ROOT, capture_output=True, text=True)
    assert no_format.returncode == 2 and "--foxglove" in no_format.stderr


def test_obstacle_events_export_as_a_corridor_band_and_a_point_cloud(tmp_path: Path) -> None:
    watch = ObstacleWatch(WatchParams())
    watch.on_path(PATH)
    watch.on_pose(POSE)  # type: ignore[arg-type]
    near = box_frame([((0.7, -0.2, 0.0), (1.0, 0.2, 0.5))], stamp_ns=T0)  # face at map x 1.95
    event = watch.on_frame(near, 0.0).event
    older = {k: v for k, v in event.items() if k not in ("corridor", "blocking_points")}
    src, out = tmp_path / "run.mcap", tmp_path / "fox.mcap"
    with open(src, "wb") as f:
        w = KeyWriter(f)
        w.add("kinbot/r1/obstacle", codec.encode(event), T0 + 1)
        w.add("kinbot/r1/obstacle", codec.encode(older), T0 + 2)  # a recording from before
        w.finish()
    r = export(src, out)
    assert r.returncode == 0, r.stderr
    msgs = [m for m in read(out) if m[0].startswith("/obstacle")]
    assert [(m[0], m[2], m[5]) for m in msgs] == [
        ("/obstacle", "foxglove.SceneUpdate", T0 + 1),
        ("/obstacle/points", "foxglove.PointCloud", T0 + 1),
        ("/obstacle", "foxglove.SceneUpdate", T0 + 2),
        ("/obstacle/points", "foxglove.PointCloud", T0 + 2),
    ]
    band, cloud, box, empty = (decode(m[2], m[3], m[4]) for m in msgs)
    loop = band["entities"][0]["lines"][0]["points"]
    assert [[p["x"], p["y"]] for p in loop] == event["corridor"]
    xyz = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, 3)
    assert cloud["frameId"] == "map" and len(xyz) == len(event["blocking_points"]) >= 3
    assert np.all(np.abs(xyz[:, 0] - 1.95) < 0.02)
    assert box["entities"][0]["cubes"] and empty["data"] == ""  # the old picture, no points
