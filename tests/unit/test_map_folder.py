"""Map folders: atomic writing, map_server round trip, loading maps made elsewhere."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from evaluation.synthetic.site_map import default_room, sample_raw_scan
from services.map_store.mapfolder import MapFolderError, load_map_folder, write_map_folder
from services.map_store.pipeline import BuildConfig, build_map
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"


@pytest.fixture(scope="module")
def result():
    rng = np.random.default_rng(11)
    return build_map(sample_raw_scan(default_room(), 150_000, rng), up=np.array([0, 0, 1.0]))


def test_round_trip_gives_the_same_grid(result, tmp_path):
    out = write_map_folder(result, tmp_path / "lab")
    names = {p.name for p in out.iterdir()}
    assert names == {
        "map.yaml",
        "map.pgm",
        "floor.ply",
        "obstacles.ply",
        "meta.json",
        "timings.json",
        "preview.png",
    }
    m = load_map_folder(out)
    assert np.array_equal(m.grid.occ, result.grid.occ)
    assert m.grid.resolution_m == pytest.approx(0.05)
    assert np.allclose(m.grid.origin_xy_m, result.grid.origin_xy_m)
    assert np.array_equal(m.navigable, result.grid.navigable(0.27))
    assert m.meta["steps"][0]["name"] == "voxel"
    # also by YAML path
    assert np.array_equal(load_map_folder(out / "map.yaml").grid.occ, result.grid.occ)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


def test_meta_records_source_hash_counts_and_transform(result, tmp_path):
    src = tmp_path / "scan.bin"
    src.write_bytes(b"raw scan bytes")
    out = write_map_folder(result, tmp_path / "m", source=src)
    meta = json.loads((out / "meta.json").read_text())
    import hashlib

    assert meta["source"]["sha256"] == hashlib.sha256(b"raw scan bytes").hexdigest()
    assert len(meta["transform"]) == 4 and meta["counts"]["occupied_cells"] > 0
    assert {s["name"] for s in meta["steps"]} >= {"voxel", "outliers", "plane", "cluster"}
    assert all(s["n_out"] <= s["n_in"] or s["name"] == "upsample" for s in meta["steps"])
    timings = json.loads((out / "timings.json").read_text())
    assert set(timings["steps"]) == {s["name"] for s in meta["steps"]}
    assert all(v >= 0 for v in timings["steps"].values())


def test_same_cloud_and_parameters_give_a_byte_identical_folder(tmp_path):
    rng = np.random.default_rng(3)
    pts = sample_raw_scan(default_room(), 60_000, rng)
    up = np.array([0, 0, 1.0])
    cfg = BuildConfig(seed=5)
    a = write_map_folder(build_map(pts, cfg, up=up), tmp_path / "a")
    b = write_map_folder(build_map(pts.copy(), cfg, up=up), tmp_path / "b")
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir())
    for name in files:
        if name != "timings.json":  # seconds, the one thing that may differ
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # another seed draws other RANSAC samples and still finds the floor
    other = build_map(pts, BuildConfig(seed=6), up=up)
    assert other.floor.plane.normal[2] > 0.999  # still the floor


def test_existing_folder_is_kept_unless_forced_and_failures_leave_nothing(
    result, tmp_path, monkeypatch
):
    out = write_map_folder(result, tmp_path / "lab")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(FileExistsError):
        write_map_folder(result, out)
    # a failure half-way through a forced rebuild leaves the old map untouched
    import services.map_store.mapfolder as mf

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(mf, "_write_ply", boom)
    with pytest.raises(OSError, match="disk full"):
        write_map_folder(result, out, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab"]
    monkeypatch.undo()
    write_map_folder(result, out, force=True)
    assert load_map_folder(out).grid.shape == result.grid.shape


def test_loads_a_map_server_map_made_elsewhere():
    m = load_map_folder(WILLOW, robot_radius_m=0.27)
    assert m.grid.shape == (608, 566) and m.grid.resolution_m == pytest.approx(0.10)
    assert m.meta == {}
    free, nav = m.grid.occ == FREE, m.navigable
    assert 0 < nav.sum() < free.sum()
    # clearance applied: no navigable cell within the radius of a non-free cell
    from scipy import ndimage

    dist = ndimage.distance_transform_edt(free) * 0.10 - 0.05
    assert dist[nav].min() >= 0.27 - 1e-9
    assert not nav[m.grid.occ == UNKNOWN].any() and not nav[m.grid.occ == OCCUPIED].any()


def test_corrupt_folders_are_refused_clearly(result, tmp_path):
    with pytest.raises(MapFolderError, match="no such"):
        load_map_folder(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MapFolderError, match=r"no map\.yaml"):
        load_map_folder(tmp_path / "empty")
    good = write_map_folder(result, tmp_path / "good")

    def broken(name: str, fix) -> Path:
        d = tmp_path / name
        shutil.copytree(good, d)
        fix(d)
        return d

    d = broken("nopgm", lambda d: (d / "map.pgm").unlink())
    with pytest.raises(MapFolderError, match=r"map\.pgm"):
        load_map_folder(d)
    d = broken("badpgm", lambda d: (d / "map.pgm").write_bytes(b"P5\n garbage"))
    with pytest.raises(MapFolderError, match=r"map\.pgm"):
        load_map_folder(d)
    d = broken("badyaml", lambda d: (d / "map.yaml").write_text("image: [unclosed\n"))
    with pytest.raises(MapFolderError, match=r"map\.yaml"):
        load_map_folder(d)
    d = broken("badmeta", lambda d: (d / "meta.json").write_text("{not json"))
    with pytest.raises(MapFolderError, match=r"meta\.json"):
        load_map_folder(d)

    def other_size(d: Path) -> None:
        from common.gridmap import save_map_server

        save_map_server(GridMap(np.zeros((7, 9), np.int8), 0.05), d, "map")

    d = broken("mixed", other_size)
    with pytest.raises(MapFolderError, match=r"meta\.json says"):
        load_map_folder(d)


def test_png_map_server_maps_load_the_same(tmp_path):
    import cv2
    import yaml

    meta = yaml.safe_load(WILLOW.read_text())
    img = cv2.imread(str(WILLOW.parent / meta["image"]), cv2.IMREAD_UNCHANGED)
    assert cv2.imwrite(str(tmp_path / "w.png"), img)
    meta["image"] = "w.png"
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(meta))
    a, b = load_map_folder(WILLOW), load_map_folder(tmp_path / "w.yaml")
    assert np.array_equal(a.grid.occ, b.grid.occ) and np.array_equal(a.navigable, b.navigable)
