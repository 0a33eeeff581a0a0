"""The durable patch store: apply, reopen, reset, snapshots, damage, concurrency, bad patches."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from hypothesis.extra import numpy as hnp

from common.gridmap import FREE, OCCUPIED, GridMap, save_map_server
from services.map_store.store import (
    JOURNAL,
    SNAPSHOT,
    MapStore,
    PatchError,
    StoreConfig,
    StoreError,
)


def make_base(folder: Path) -> Path:
    occ = np.zeros((80, 100), np.int8)  # 5 m x 4 m at 0.05 m, origin (-1, -1)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    save_map_server(GridMap(occ, 0.05, (-1.0, -1.0)), folder, "map")
    return folder


@pytest.fixture
def base(tmp_path):
    return make_base(tmp_path / "map")


def square(cx: float, cy: float, half: float = 0.1) -> list[list[float]]:
    return [
        [cx - half, cy - half],
        [cx + half, cy - half],
        [cx + half, cy + half],
        [cx - half, cy + half],
    ]


def patch(cx: float, cy: float, **kw) -> dict:
    return {"robot": "r1", "reason": "static obstacle", "polygon": square(cx, cy), **kw}


def test_apply_marks_cells_and_the_navigable_layer_excludes_around_them(base, tmp_path):
    with MapStore.open(base, tmp_path / "state") as st:
        assert st.version == 0
        nav0 = st.grid().navigable(0.27)
        ix, iy = st.grid().world_to_cell(1.5, 1.0)
        assert nav0[iy, ix]
        v = st.apply(patch(1.5, 1.0))
        assert v == 1 and st.version == 1
        g = st.grid()
        assert g.version == 1 and g.occ[iy, ix] == OCCUPIED
        # exactly the cells whose centre is inside the 0.2 m square (4 x 4 cells)
        assert np.count_nonzero(g.occ != st.base().occ) == 16
        nav = g.navigable(0.27)
        jx, jy = g.world_to_cell(1.5 + 0.3, 1.0)  # 0.2 m from the patch edge: too close
        assert nav0[jy, jx] and not nav[jy, jx]
        kx, ky = g.world_to_cell(1.5 + 0.5, 1.0)
        assert nav[ky, kx]
        v = st.apply(
            {"robot": "r2", "reason": "box", "points": np.array([[0.0, 0.0], [0.01, 0.02]])}
        )
        assert v == 2 and st.grid().occ[g.world_to_cell(0.0, 0.0)[::-1]] == OCCUPIED


def test_reopen_rebuilds_the_same_map_and_version(base, tmp_path):
    with MapStore.open(base, tmp_path / "s") as st:
        for i in range(5):
            st.apply(patch(0.5 * i, 0.5))
        occ = st.grid().occ.copy()
    with MapStore.open(base, tmp_path / "s") as st:
        assert st.version == 5 and st.patch_count == 5
        assert np.array_equal(st.grid().occ, occ)


def test_reset_returns_to_the_base_map_as_a_new_version(base, tmp_path):
    with MapStore.open(base, tmp_path / "s") as st:
        st.apply(patch(1.0, 1.0))
        assert st.reset(robot="op") == 2
        assert np.array_equal(st.grid().occ, st.base().occ)
        st.apply(patch(2.0, 2.0))
    with MapStore.open(base, tmp_path / "s") as st:
        assert st.version == 3 and st.patch_count == 1
        g = st.grid()
        assert g.occ[g.world_to_cell(1.0, 1.0)[::-1]] == FREE
        assert g.occ[g.world_to_cell(2.0, 2.0)[::-1]] == OCCUPIED


def test_snapshots_restart_the_journal_and_reopen_the_same(base, tmp_path):
    cfg = StoreConfig(snapshot_every=4)
    sdir = tmp_path / "s"
    with MapStore.open(base, sdir, cfg) as st:
        for i in range(10):
            st.apply(patch(-0.5 + 0.4 * i, 0.0))
        occ = st.grid().occ.copy()
        assert (sdir / SNAPSHOT).exists()
    journal_size = (sdir / JOURNAL).stat().st_size
    with MapStore.open(base, sdir, cfg) as st:
        assert st.version == 10 and np.array_equal(st.grid().occ, occ)
    assert (sdir / JOURNAL).stat().st_size == journal_size  # 2 records after the snapshot


def test_torn_last_record_is_dropped_kept_aside_and_truncated(base, tmp_path):
    sdir = tmp_path / "s"
    with MapStore.open(base, sdir) as st:
        st.apply(patch(0.0, 0.0))
        st.apply(patch(1.0, 0.0))
        good = (sdir / JOURNAL).read_bytes()
        st.apply(patch(2.0, 0.0))
    full = (sdir / JOURNAL).read_bytes()
    for cut in (3, len(full) - len(good) - 5):  # inside the length header, inside the payload
        (sdir / JOURNAL).write_bytes(full[: len(good) + cut])
        with MapStore.open(base, sdir) as st:
            assert st.version == 2
            assert (
                st.recovered_torn is not None
                and st.recovered_torn.read_bytes() == full[len(good) : len(good) + cut]
            )
            assert (sdir / JOURNAL).read_bytes() == good
            assert st.apply(patch(3.0, 0.0)) == 3  # and the journal goes on cleanly
        with MapStore.open(base, sdir) as st:
            assert st.version == 3
        (sdir / JOURNAL).write_bytes(full)


def test_final_record_with_bad_crc_counts_as_torn(base, tmp_path):
    sdir = tmp_path / "s"
    with MapStore.open(base, sdir) as st:
        st.apply(patch(0.0, 0.0))
        st.apply(patch(1.0, 0.0))
    data = bytearray((sdir / JOURNAL).read_bytes())
    data[-3] ^= 0xFF
    (sdir / JOURNAL).write_bytes(bytes(data))
    with MapStore.open(base, sdir) as st:
        assert st.version == 1


def test_corrupt_record_in_the_middle_is_refused_without_touching_the_file(base, tmp_path):
    sdir = tmp_path / "s"
    with MapStore.open(base, sdir) as st:
        for i in range(4):
            st.apply(patch(0.4 * i, 0.0))
    data = bytearray((sdir / JOURNAL).read_bytes())
    data[len(data) // 2] ^= 0x55
    (sdir / JOURNAL).write_bytes(bytes(data))
    with pytest.raises(StoreError, match=r"CRC.*followed by more records"):
        MapStore.open(base, sdir)
    assert (sdir / JOURNAL).read_bytes() == bytes(data)
    assert sorted(p.name for p in sdir.iterdir()) == [JOURNAL, "lock"]
    (sdir / JOURNAL).write_bytes(b"NOTAJRNL" + bytes(data[8:]))
    with pytest.raises(StoreError, match="bad magic"):
        MapStore.open(base, sdir)


def test_corrupt_snapshot_foreign_base_and_corrupt_base_are_refused(base, tmp_path):
    sdir = tmp_path / "s"
    with MapStore.open(base, sdir, StoreConfig(snapshot_every=2)) as st:
        for i in range(3):
            st.apply(patch(0.4 * i, 0.0))
    saved = {p.name: p.read_bytes() for p in sdir.iterdir()}
    # another base map
    other = tmp_path / "other"
    save_map_server(GridMap(np.zeros((80, 100), np.int8), 0.05, (-1.0, -1.0)), other, "map")
    with pytest.raises(StoreError, match="different base map"):
        MapStore.open(other, sdir)
    # a corrupt base map folder
    (base / "map.pgm").write_bytes(b"junk")
    with pytest.raises(StoreError, match="base map refused"):
        MapStore.open(base, sdir)
    make_base(base)
    # a damaged snapshot
    snap = bytearray(saved[SNAPSHOT])
    snap[-1] ^= 1
    (sdir / SNAPSHOT).write_bytes(bytes(snap))
    with pytest.raises(StoreError, match="snapshot"):
        MapStore.open(base, sdir)
    (sdir / SNAPSHOT).write_bytes(saved[SNAPSHOT])
    assert {p.name: p.read_bytes() for p in sdir.iterdir()} == saved
    # a journal deleted beside its snapshot
    (sdir / JOURNAL).unlink()
    with pytest.raises(StoreError, match="missing beside"):
        MapStore.open(base, sdir)
    (sdir / JOURNAL).write_bytes(saved[JOURNAL])
    # a snapshot deleted under a journal that starts after it
    (sdir / SNAPSHOT).unlink()
    with pytest.raises(StoreError, match="snapshot missing"):
        MapStore.open(base, sdir)


def test_bad_patches_are_refused_with_a_code_and_change_nothing(base, tmp_path):
    with MapStore.open(base, tmp_path / "s") as st:
        cases = {
            "BAD_FIELD": [
                {"reason": "x", "polygon": square(0, 0)},
                {"robot": "r", "polygon": square(0, 0), "points": [[0, 0]]},
                {"robot": "r", "polygon": "abc"},
                {"robot": "r", "points": [[0, 0, 0]]},
            ],
            "EMPTY": [{"robot": "r", "points": []}, {"robot": "r", "polygon": [[0, 0], [1, 1]]}],
            "NAN": [
                {"robot": "r", "polygon": [[0, 0], [float("nan"), 0], [0, 0.1]]},
                {"robot": "r", "points": [[0, float("inf")]]},
            ],
            "OUT_OF_MAP": [
                {"robot": "r", "polygon": square(3.95, 0.0)},
                {"robot": "r", "points": [[0, 0], [-1.01, 0]]},
            ],
            "TOO_LARGE": [
                {"robot": "r", "polygon": square(1.5, 1.0, half=1.2)},
                {"robot": "r", "points": np.random.default_rng(0).uniform(-0.9, 2.9, (5000, 2))},
            ],
        }
        for code, patches in cases.items():
            for p in patches:
                with pytest.raises(PatchError) as e:
                    st.apply(p)
                assert e.value.code == code, (p, e.value)
        assert st.version == 0
        assert np.array_equal(st.grid().occ, st.base().occ)
    with MapStore.open(base, tmp_path / "s") as st:
        assert st.version == 0


def test_concurrent_patches_from_two_threads_all_survive(base, tmp_path):
    sdir = tmp_path / "s"
    cfg = StoreConfig(snapshot_every=16)
    centres = {t: [(-0.7 + 0.3 * i, -0.7 + 1.5 * t) for i in range(12)] for t in (0, 1)}
    versions: list[int] = []
    with MapStore.open(base, sdir, cfg) as st:

        def client(t: int) -> None:
            for cx, cy in centres[t]:
                versions.append(st.apply({"robot": f"r{t}", "reason": "", "points": [[cx, cy]]}))

        threads = [threading.Thread(target=client, args=(t,)) for t in (0, 1)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    assert sorted(versions) == list(range(1, 25))
    with MapStore.open(base, sdir, cfg) as st:
        g = st.grid()
        assert st.version == 24
        for t in (0, 1):
            for cx, cy in centres[t]:
                ix, iy = g.world_to_cell(cx, cy)
                assert g.occ[iy, ix] == OCCUPIED


def test_one_owner_per_state_directory(base, tmp_path):
    with MapStore.open(base, tmp_path / "s"), pytest.raises(StoreError, match="another process"):
        MapStore.open(base, tmp_path / "s")
    MapStore.open(base, tmp_path / "s").close()  # free again after close


@settings(max_examples=60, deadline=None)
@given(
    st_pts=hnp.arrays(np.float64, (6, 2), elements=hst.floats(0.05, 0.95)),
    scale=hst.floats(0.05, 1.5),
    cx=hst.floats(-0.5, 2.5),
    cy=hst.floats(-0.5, 1.5),
)
def test_polygon_cells_cover_the_polygon_and_nothing_far_from_it(st_pts, scale, cx, cy):
    import cv2

    from services.map_store.store import patch_cells

    grid = GridMap(np.zeros((80, 100), np.int8), 0.05, (-1.0, -1.0))
    hull = cv2.convexHull((st_pts * scale + [cx, cy]).astype(np.float32))[:, 0, :]
    if len(hull) < 3 or cv2.contourArea(hull) < 1e-6:
        return
    cells = patch_cells(grid, {"robot": "r", "polygon": hull.tolist()}, StoreConfig())
    marked = np.zeros(grid.occ.size, bool)
    marked[cells] = True
    marked = marked.reshape(grid.shape)
    contour = hull.reshape(-1, 1, 2)
    for iy in range(grid.shape[0]):
        for ix in range(grid.shape[1]):
            x, y = grid.cell_to_world(ix, iy)
            d = cv2.pointPolygonTest(contour, (float(x), float(y)), True)
            if d > 1e-6:
                assert marked[iy, ix], (ix, iy)  # centre inside: marked
            if marked[iy, ix]:
                # a marked cell touches the polygon: its centre is within a half diagonal
                assert d >= -0.5 * 0.05 * np.sqrt(2) - 1e-6, (ix, iy, d)


def test_empty_journal_of_a_new_store_and_malformed_records(base, tmp_path):
    from services.map_store.journal import _pack

    sdir = tmp_path / "s"
    sdir.mkdir()
    (sdir / JOURNAL).write_bytes(b"")  # killed while the store was first created
    with MapStore.open(base, sdir) as st:
        assert st.version == 0 and st.apply(patch(0.0, 0.0)) == 1
    # a record that passes its CRC but lacks its cells
    with open(sdir / JOURNAL, "ab") as f:
        f.write(_pack({"op": "patch", "version": 2}))
        f.write(_pack({"op": "reset", "version": 3}))
    before = (sdir / JOURNAL).read_bytes()
    with pytest.raises(StoreError, match="malformed record"):
        MapStore.open(base, sdir)
    assert (sdir / JOURNAL).read_bytes() == before
