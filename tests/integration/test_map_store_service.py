"""The map store service over a real loopback router: queries, durable patches, kill -9."""

import signal
import threading

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, load_map_server
from tests.support import DATA, PY, bus_args, wait_until

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"
BOX = [[20.0, 20.0], [20.6, 20.0], [20.6, 20.6], [20.0, 20.6]]


def _serve(procs, router, state):
    p = procs(
        PY,
        "-m",
        "services.map_store",
        "serve",
        "--map",
        str(WILLOW),
        "--state",
        str(state),
        "--set",
        "site=willow",
        *bus_args(router),
    )
    p.wait_for("serving")
    return p


def _get_map(bus, radius=0.27):
    def ok():
        return bus.get(
            "kinbot/site/willow/map", "Map", {"robot_radius_m": radius}, "MapRequest", 1.0
        )

    assert wait_until(ok, 15)
    (r,) = ok()
    assert r.error is None, r.error
    return r.msg


def _patch(bus, polygon, robot="r1"):
    (r,) = bus.get(
        "kinbot/site/willow/map/patch",
        "PatchReply",
        {"robot": robot, "reason": "static obstacle", "polygon": polygon},
        "MapPatch",
        5.0,
    )
    assert r.error is None, r.error
    return r.msg


def cells(m, polygon, layer="occ"):
    (x0, y0), (x1, y1) = polygon[0], polygon[2]
    res, (ox, oy) = m["resolution_m"], m["origin"]
    return m[layer][
        int((y0 - oy) / res) : int((y1 - oy) / res), int((x0 - ox) / res) : int((x1 - ox) / res)
    ]


@pytest.mark.slow
def test_serve_patch_kill9_restart(router, bus, procs, tmp_path):
    state = tmp_path / "state"
    svc = _serve(procs, router, state)
    m = _get_map(bus)
    base = load_map_server(WILLOW)
    assert m["version"] == 0 and m["occ"].shape == base.shape
    np.testing.assert_array_equal(m["occ"], base.occ)
    np.testing.assert_array_equal(m["navigable"].astype(bool), base.navigable(0.27))
    assert m["robot_radius_m"] == 0.27
    assert (cells(m, BOX) == FREE).any()
    # what the services ask for: the grid alone, no navigable layer and so no radius
    (occ_only,) = bus.get("kinbot/site/willow/map", "Map", {"layers": ["occ"]}, "MapRequest")
    assert occ_only.msg is not None, occ_only.error
    assert "navigable" not in occ_only.msg and "robot_radius_m" not in occ_only.msg
    np.testing.assert_array_equal(occ_only.msg["occ"], base.occ)

    versions = []
    bus.subscribe(
        "kinbot/site/willow/map/version", "MapVersion", lambda v, k: versions.append(v["version"])
    )
    reply = _patch(bus, BOX)
    assert reply["ok"] and reply["version"] == 1
    m = _get_map(bus)
    assert m["version"] == 1 and (cells(m, BOX) == OCCUPIED).all()
    assert not cells(m, BOX, "navigable").any()
    assert wait_until(lambda: 1 in versions)

    # acknowledged → durable: SIGKILL, restart, the patch is still there
    svc.signal(signal.SIGKILL)
    svc.p.wait(5)
    _serve(procs, router, state)
    m = _get_map(bus)
    assert m["version"] == 1 and (cells(m, BOX) == OCCUPIED).all()

    # two clients patching at once: both survive
    results = []
    polys = [
        [[30.0 + 2 * i, 30.0], [30.4 + 2 * i, 30.0], [30.4 + 2 * i, 30.4], [30.0 + 2 * i, 30.4]]
        for i in range(2)
    ]
    threads = [
        threading.Thread(target=lambda p=p, i=i: results.append(_patch(bus, p, f"r{i}")))
        for i, p in enumerate(polys)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(r["version"] for r in results) == [2, 3]
    m = _get_map(bus)
    assert all((cells(m, p) == OCCUPIED).all() for p in polys)

    # bad patches are refused with a reason and change nothing
    for bad, code in [
        ([[1000.0, 1000.0], [1001.0, 1000.0], [1001.0, 1001.0]], "OUT_OF_MAP"),
        ([[1.0, 1.0], [50.0, 1.0], [50.0, 50.0], [1.0, 50.0]], "TOO_LARGE"),
        ([], "EMPTY"),
    ]:
        r = _patch(bus, bad)
        assert not r["ok"] and r["code"] == code, r
    (r,) = bus.get("kinbot/site/willow/map/patch", "PatchReply", timeout_s=3.0)
    assert r.msg is None or not r.msg["ok"]
    assert _get_map(bus)["version"] == 3

    # reset: back to the base map as a new version
    (r,) = bus.get(
        "kinbot/site/willow/map/patch",
        "PatchReply",
        {"op": "reset", "robot": "ops"},
        "MapPatch",
        5.0,
    )
    assert r.msg["ok"] and r.msg["version"] == 4
    m = _get_map(bus)
    np.testing.assert_array_equal(m["occ"], base.occ)


def test_corrupt_map_folder_is_refused(router, procs, tmp_path):
    (tmp_path / "map.yaml").write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    (tmp_path / "map.pgm").write_bytes(b"P5 garbage")
    p = procs(PY, "-m", "services.map_store", "serve", "--map", str(tmp_path), *bus_args(router))
    assert p.p.wait(30) == 2, p.output()
    assert "refused" in p.output() or "unreadable" in p.output()
    assert (tmp_path / "map.pgm").read_bytes() == b"P5 garbage"


def test_hostile_patches_are_refused_with_a_code_and_never_journaled(router, bus, procs, tmp_path):
    state = tmp_path / "state"
    svc = _serve(procs, router, state)
    key = "kinbot/site/willow/map/patch"
    # a request with no field (the demo's probe of the queryable) is answered without a warning
    (r,) = bus.get(key, "PatchReply", timeout_s=10.0)
    assert r.msg is not None and not r.msg["ok"] and r.msg["code"] == "EMPTY", r
    (stats,) = bus.get("kinbot/r1/map_store/stats", "Stats")
    assert stats.msg["extra"]["probes"] == 1 and stats.msg["extra"]["refused"] == 0
    assert "level=WARNING" not in svc.output(), svc.output()
    circle = [[25 + np.cos(t), 25 + np.sin(t)] for t in np.linspace(0, 6.28, 5000, endpoint=False)]
    hostile = [
        ({}, "BAD_FIELD"),  # who and why but no geometry: a malformed patch, warned about
        ({"polygon": [[1.0, 1.0], [50.0, 1.0], [50.0, 50.0], [1.0, 50.0]]}, "TOO_LARGE"),
        ({"points": np.random.default_rng(3).uniform(1, 50, (300_000, 2))}, "TOO_LARGE"),
        ({"polygon": circle}, "TOO_LARGE"),
        ({"polygon": [[0.5, 0.5], [55.0, 0.5], [55.0, 0.6]]}, "TOO_LARGE"),  # sliver, huge box
        ({"polygon": []}, "EMPTY"),
        ({"points": np.zeros((0, 2))}, "EMPTY"),
        ({"polygon": [[-9e4, -9e4], [-8e4, -9e4], [-8e4, -8e4]]}, "OUT_OF_MAP"),
        ({"polygon": [[56.0, 20.0], [57.0, 20.0], [57.0, 20.5]]}, "OUT_OF_MAP"),  # partly out
        (
            {"polygon": [[20.0, 20.0], [20.5, 20.5], [20.5, 20.0], [20.0, 20.5]]},
            "SELF_INTERSECTING",
        ),
        ({"polygon": [[20.0, 20.0]] * 4}, "DEGENERATE"),
        ({"polygon": [[20.0, 20.0], [20.2, 20.2], [20.4, 20.4]]}, "DEGENERATE"),
        ({"op": "reset", "robot": ""}, "BAD_FIELD"),
        ({"op": "reset", "polygon": BOX}, "BAD_FIELD"),
        ({"robot": "", "polygon": BOX}, "BAD_FIELD"),
    ]
    for patch, code in hostile:
        (r,) = bus.get(key, "PatchReply", {"robot": "r1", "reason": "t", **patch}, "MapPatch", 10.0)
        assert r.error is None and r.msg is not None, (code, r.error)
        assert not r.msg["ok"] and r.msg["code"] == code and r.msg["reason"], (code, r.msg)
        assert r.msg["version"] == 0
    # a sensible patch with repeated vertices is accepted; the store kept serving throughout
    dup = [BOX[0], BOX[0], *BOX[1:], BOX[0]]
    reply = _patch(bus, dup)
    assert reply["ok"] and reply["version"] == 1
    assert (cells(_get_map(bus), BOX) == OCCUPIED).all()
    assert "level=WARNING" in svc.output() and "refused patch" in svc.output()
    # the journal holds the one accepted patch only: a restart replays to version 1
    svc.stop()
    _serve(procs, router, state)
    m = _get_map(bus)
    assert m["version"] == 1 and (cells(m, BOX) == OCCUPIED).all()
