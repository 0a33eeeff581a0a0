"""Depth drivers: TUM folders (real data), MCAP recordings, sim source, freenect, errors."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path

import cv2
import msgpack
import numpy as np
import pytest
from mcap.writer import Writer

from services.depth_capture.drivers import CameraInfo, DriverError, SimDriver, make_driver
from services.depth_capture.mcap_source import McapDriver
from services.depth_capture.tum import TumDriver
from tests.support import DATA

TUM_PAIR = DATA / "tum_pair"
SLAMBOOK = CameraInfo(fx=520.9, fy=521.0, cx=325.1, cy=249.7)


def test_tum_pair_gives_two_frames_in_metres_of_png_over_5000():
    frames = list(make_driver("tum", folder=TUM_PAIR, camera=SLAMBOOK))
    assert len(frames) == 2
    assert [f["seq"] for f in frames] == [0, 1]
    assert frames[1]["stamp_ns"] - frames[0]["stamp_ns"] == round(1e9 / 30)
    for i, f in enumerate(frames, 1):
        png = cv2.imread(str(TUM_PAIR / f"{i}_depth.png"), cv2.IMREAD_UNCHANGED)
        d = f["depth_mm"]
        assert d.dtype == np.uint16 and d.shape == png.shape == (480, 640)
        assert (f["width"], f["height"], f["fx"], f["cy"]) == (640, 480, 520.9, 249.7)
        assert np.array_equal(d == 0, png == 0)  # no-return pixels stay no-return
        err_m = np.abs(d / 1000.0 - png / 5000.0)
        assert err_m.max() <= 0.0005  # rounding to whole millimetres
        assert 0.3 < np.median(png[png > 0]) / 5000.0 < 4.0  # a desk scene at arm's length
    assert not np.array_equal(frames[0]["depth_mm"], frames[1]["depth_mm"])


def test_tum_benchmark_layout_with_depth_txt(tmp_path):
    (tmp_path / "depth").mkdir()
    lines = ["# depth maps", "# timestamp filename"]
    for k, stamp in enumerate(["1305031102.160407", "1305031102.194330"]):
        img = np.full((4, 6), 5000 * (k + 1), np.uint16)
        img[0, 0] = 0
        cv2.imwrite(str(tmp_path / "depth" / f"{stamp}.png"), img)
        lines.append(f"{stamp} depth/{stamp}.png")
    (tmp_path / "depth.txt").write_text("\n".join(lines) + "\n")
    frames = list(TumDriver(tmp_path))
    assert [f["stamp_ns"] for f in frames] == [1305031102160407000, 1305031102194330000]
    assert frames[0]["depth_mm"][1, 1] == 1000 and frames[1]["depth_mm"][1, 1] == 2000
    assert frames[0]["depth_mm"][0, 0] == 0


def test_tum_loops_with_increasing_stamps(tmp_path):
    for i in (1, 2):
        cv2.imwrite(str(tmp_path / f"{i}_depth.png"), np.full((2, 2), 5000, np.uint16))
    it = iter(TumDriver(tmp_path, loop=True, start_ns=10))
    stamps = [next(it)["stamp_ns"] for _ in range(5)]
    assert stamps[0] == 10 and all(b > a for a, b in itertools.pairwise(stamps))


def test_tum_errors_name_the_folder_or_file(tmp_path):
    with pytest.raises(DriverError, match=f"{tmp_path / 'nope'}: no such folder"):
        make_driver("tum", folder=tmp_path / "nope")
    with pytest.raises(DriverError, match="no depth images"):
        TumDriver(tmp_path)
    cv2.imwrite(str(tmp_path / "1_depth.png"), np.zeros((2, 2), np.uint8))
    with pytest.raises(DriverError, match=r"1_depth\.png: expected a 16-bit"):
        list(TumDriver(tmp_path))
    (tmp_path / "depth.txt").write_text("# x\n12.5\n")
    with pytest.raises(DriverError, match=r"depth\.txt:2: expected 'timestamp filename'"):
        TumDriver(tmp_path)


# ------------------------------------------------------------------ mcap

EXT_NDARRAY = 1  # a stand-in for the project codec's ndarray ext type


def encode(msg: dict) -> bytes:
    def default(o):
        if isinstance(o, np.ndarray):
            return msgpack.ExtType(
                EXT_NDARRAY, msgpack.packb([o.dtype.str, list(o.shape), o.tobytes()])
            )
        raise TypeError(type(o))

    return msgpack.packb(msg, default=default)


def decode(data: bytes) -> dict:
    def ext_hook(code, payload):
        dt, shape, raw = msgpack.unpackb(payload)
        return np.frombuffer(raw, dtype=dt).reshape(shape)

    return msgpack.unpackb(data, ext_hook=ext_hook, raw=False)


def record(path: Path, frames: list[dict], topic: str = "kinbot/r1/depth") -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("DepthFrame", "jsonschema", b"{}")
        cid = w.register_channel(topic, "msgpack", sid)
        other = w.register_channel("kinbot/r1/odom", "msgpack", sid)
        for fr in frames:
            w.add_message(other, fr["stamp_ns"], msgpack.packb({"x": 1.0}), fr["stamp_ns"])
            w.add_message(cid, fr["stamp_ns"], encode(fr), fr["stamp_ns"])
        w.finish()


def sample_frames(n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    cam = CameraInfo()
    return [
        cam.make_frame(rng.integers(0, 6000, (48, 64), dtype=np.uint16), 1_000 + i * 33_000_000, i)
        for i in range(n)
    ]


def test_mcap_driver_reads_the_depth_channel(tmp_path):
    frames = sample_frames(3)
    path = tmp_path / "run.mcap"
    record(path, frames)
    got = list(make_driver("mcap", path=path, decode=decode))
    assert [g["stamp_ns"] for g in got] == [f["stamp_ns"] for f in frames]
    for g, f in zip(got, frames, strict=True):
        assert np.array_equal(g["depth_mm"], f["depth_mm"])
        assert g["mount"] == f["mount"]


def test_mcap_driver_errors(tmp_path):
    with pytest.raises(DriverError, match="no such recording"):
        McapDriver(tmp_path / "none.mcap")
    frames = sample_frames(1)
    path = tmp_path / "run.mcap"
    record(path, frames)
    # without the numpy codec, depth_mm stays an ext type: say so, do not crash later
    with pytest.raises(DriverError, match=r"channel kinbot/r1/depth.*'depth_mm' is a ExtType"):
        list(McapDriver(path))
    with pytest.raises(DriverError, match="no messages on a depth channel"):
        list(McapDriver(path, decode=decode, topic="kinbot/r2/depth"))
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(DriverError, match=r"bad\.mcap"):
        list(McapDriver(bad, decode=decode))


def test_mcap_driver_reads_every_part_and_an_unfinished_one_up_to_its_cut(tmp_path, caplog):
    """A recorder restarted on the same name wrote run.1.mcap, and was killed mid-chunk."""
    frames = sample_frames(5)
    record(tmp_path / "run.mcap", frames[:2])
    with open(tmp_path / "run.1.mcap", "wb") as f:
        w = Writer(f, chunk_size=1)  # one chunk per message, on disk at once
        w.start()
        cid = w.register_channel("kinbot/r1/depth", "msgpack", 0)
        for fr in frames[2:]:
            w.add_message(cid, fr["stamp_ns"], encode(fr), fr["stamp_ns"])
        f.truncate(f.tell() - 100)  # no summary, and the last chunk cut short
    got = list(McapDriver(tmp_path / "run.mcap", decode=decode))
    assert [g["seq"] for g in got] == [0, 1, 2, 3]
    assert "run.1.mcap: unfinished" in caplog.text


# ------------------------------------------------------------------ sim, freenect, factory


def test_sim_driver_wraps_a_frame_source():
    frames = sample_frames(3)
    it = iter(frames)
    got = list(SimDriver(lambda: next(it, None)))
    assert [g["seq"] for g in got] == [0, 1, 2]
    with pytest.raises(DriverError, match="sim source: DepthFrame lacks field 'seq'"):
        list(SimDriver(lambda: {"stamp_ns": 0}, max_frames=1))


@pytest.mark.skipif(importlib.util.find_spec("freenect") is not None, reason="freenect installed")
def test_freenect_missing_package_is_named():
    with pytest.raises(DriverError, match="Python package 'freenect'"):
        make_driver("freenect")


def test_unknown_driver_is_an_error():
    with pytest.raises(DriverError, match="unknown depth driver 'kinect2'"):
        make_driver("kinect2")


def test_mcap_driver_with_the_project_codec(tmp_path):
    from common import codec, schemas

    frames = sample_frames(2)
    for f in frames:
        schemas.get("DepthFrame").validate(f)
    path = tmp_path / "codec.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("DepthFrame", "jsonschema", schemas.get("DepthFrame").text)
        cid = w.register_channel("kinbot/r1/depth", "msgpack", sid)
        for f in frames:
            w.add_message(cid, f["stamp_ns"], codec.encode(f), f["stamp_ns"])
        w.finish()
    got = list(McapDriver(path, decode=codec.decode))
    assert len(got) == 2 and np.array_equal(got[1]["depth_mm"], frames[1]["depth_mm"])


def test_tum_frames_match_the_depth_frame_schema():
    from common import schemas

    for f in TumDriver(TUM_PAIR, SLAMBOOK):
        schemas.get("DepthFrame").validate(f)
