"""The corpus of broken files (tests/data/broken): each refused with one line, nothing changed.

Scans go through the real `map_store build` entry point (in-process for the whole corpus, as a
process for the worst case), map folders through `serve`'s loader, worlds through the simulator's
loader, parameter files through the service config loader.
"""

from __future__ import annotations

import hashlib
import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

from common import config
from common.errors import ConfigError
from services.map_store.__main__ import main as map_store_main
from services.map_store.main import MapStoreConfig
from services.map_store.mapfolder import MapFolderError, load_map_folder
from services.sim.world import WorldError, load_world
from tests.support import DATA, PY, ROOT, Proc, bus_args

BROKEN = DATA / "broken"
_spec = importlib.util.spec_from_file_location("make_corpus", BROKEN / "make_corpus.py")
assert _spec is not None and _spec.loader is not None
corpus = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(corpus)
WILLOW = DATA / "willow_office"


def tree_digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def cases(prefix: str) -> list[str]:
    return sorted(k for k in corpus.EXPECT if k.startswith(prefix))


def test_the_committed_corpus_is_what_the_script_writes(tmp_path):
    corpus.write(tmp_path)
    ours = ("ply/", "pcd/", "pgm/", "yaml/")  # mcap/ has its own script and test
    assert tree_digest(tmp_path) == {
        k: v for k, v in tree_digest(BROKEN).items() if k.startswith(ours) and not k.endswith(".py")
    }


@pytest.fixture
def old_map(tmp_path):
    """A map folder already at the output path (the Willow map), to see it survive."""
    out = tmp_path / "maps" / "site"
    out.mkdir(parents=True)
    for f in WILLOW.iterdir():
        shutil.copy(f, out / f.name)
    return out


@pytest.mark.parametrize("name", cases("ply/") + cases("pcd/"))
def test_broken_scan_is_refused_and_the_old_map_survives(name, old_map, capsys):
    before = tree_digest(old_map.parent)
    rc = map_store_main(["build", str(BROKEN / name), "--out", str(old_map), "--force", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("map_store build: error: "), err
    assert str(BROKEN / name) in lines[0] and corpus.EXPECT[name] in lines[0], lines[0]
    assert tree_digest(old_map.parent) == before  # no temporary folder left either


def test_500M_points_in_1KB_is_refused_from_the_header_by_the_command(tmp_path):
    scan = BROKEN / "ply" / "500M_ascii.ply"
    assert scan.stat().st_size < 1024
    r = subprocess.run(
        [PY, "-m", "services.map_store", "build", str(scan), "--out", str(tmp_path / "m")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert "declares 500000000 points" in r.stderr
    assert not (tmp_path / "m").exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", cases("pgm/") + cases("yaml/map_"))
def test_broken_map_folder_is_refused_and_left_as_it_was(name, tmp_path):
    folder = tmp_path / "map"
    shutil.copytree(BROKEN / name, folder)
    before = tree_digest(folder)
    with pytest.raises(MapFolderError) as e:
        load_map_folder(folder)
    msg = str(e.value)
    assert "\n" not in msg and corpus.EXPECT[name] in msg and str(folder) in msg, msg
    assert tree_digest(folder) == before


def test_serve_refuses_a_map_declaring_1e10_cells_with_one_line(router, tmp_path):
    folder = tmp_path / "map"
    shutil.copytree(BROKEN / "pgm" / "huge_declared", folder)
    before = tree_digest(folder)
    p = Proc(
        [PY, "-m", "services.map_store", "serve", "--map", str(folder), *bus_args(router)],
        tmp_path / "serve.log",
    )
    try:
        assert p.p.wait(60) == 2, p.output()
    finally:
        p.stop()
    errors = [line for line in p.output().splitlines() if "level=ERROR" in line]
    assert len(errors) == 1 and "100000 x 100000" in errors[0], p.output()
    assert "Traceback" not in p.output()
    assert tree_digest(folder) == before  # no state folder written into the user's map


@pytest.mark.parametrize("name", cases("yaml/world_"))
def test_broken_world_file_names_the_file_and_the_field(name):
    with pytest.raises(WorldError) as e:
        load_world(BROKEN / name)
    msg = str(e.value)
    assert "\n" not in msg and name.split("/")[-1] in msg and corpus.EXPECT[name] in msg, msg


def test_simulator_command_refuses_a_broken_world_with_exit_2():
    r = subprocess.run(
        [
            PY,
            "-m",
            "services.sim",
            "render",
            str(BROKEN / "yaml" / "world_nan.yaml"),
            "--out",
            "/nonexistent/f.png",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "world_nan.yaml:3: floor.outline[2][0]" in r.stderr


@pytest.mark.parametrize("name", cases("yaml/params_"))
def test_broken_parameter_file_names_the_file_and_the_field(name):
    with pytest.raises(ConfigError) as e:
        config.load(MapStoreConfig, "map_store", BROKEN / name)
    msg = str(e.value)
    assert "\n" not in msg and str(BROKEN / name) in msg and corpus.EXPECT[name] in msg, msg


def test_service_refuses_a_broken_parameter_file_with_exit_2(tmp_path):
    params = BROKEN / "yaml" / "params_out_of_range.yaml"
    r = subprocess.run(
        [
            PY,
            "-m",
            "services.map_store",
            "serve",
            "--map",
            str(WILLOW),
            "--state",
            str(tmp_path / "state"),
            "--params",
            str(params),
            "--connect",
            "tcp/127.0.0.1:1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    out = (r.stdout + r.stderr).strip().splitlines()
    assert len(out) == 1 and "snapshot_every = -5 is out of range" in out[0], out
    assert not (tmp_path / "state").exists()
