"""A patch acknowledged by the store survives the process being killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from common.gridmap import OCCUPIED, GridMap, save_map_server
from common.paths import ROOT
from services.map_store.store import MapStore, StoreConfig, patch_cells

CHILD = textwrap.dedent("""
    import sys
    from services.map_store.store import MapStore, StoreConfig
    base, state, every = sys.argv[1], sys.argv[2], int(sys.argv[3])
    st = MapStore.open(base, state, StoreConfig(snapshot_every=every))
    i = st.version
    while True:
        x = -0.9 + 0.05 * (i % 90)
        y = -0.9 + 0.05 * (i // 90 % 70)
        v = st.apply({"robot": "child", "reason": "kill test", "points": [[x, y]]})
        print(v, x, y, flush=True)  # printed only after apply returned: durable
        i += 1
""")


@pytest.fixture
def base(tmp_path):
    occ = np.zeros((80, 100), np.int8)
    save_map_server(GridMap(occ, 0.05, (-1.0, -1.0)), tmp_path / "map", "map")
    return tmp_path / "map"


def run_and_kill(base: Path, state: Path, after: int, every: int) -> list[tuple[int, float, float]]:
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(base), str(state), str(every)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    acked: list[tuple[int, float, float]] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            v, x, y = line.split()
            acked.append((int(v), float(x), float(y)))
            if len(acked) >= after:
                break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    return acked


def patch_xy(version: int) -> tuple[float, float]:
    """Where the child puts the patch that makes `version` (it counts from the store's version)."""
    i = version - 1
    return -0.9 + 0.05 * (i % 90), -0.9 + 0.05 * (i // 90 % 70)


def assert_holds_exactly_its_versions(st: MapStore) -> None:
    """The map is the base plus the patches of versions 1..st.version, nothing more or less."""
    base = st.base()
    want = base.occ.copy()
    for v in range(1, st.version + 1):
        x, y = patch_xy(v)
        want.ravel()[patch_cells(base, {"points": [[x, y]]}, st.cfg)] = OCCUPIED
    assert st.patch_count == st.version
    assert np.array_equal(st.grid().occ, want)


@pytest.mark.parametrize("every", [1000, 3])  # journal only; snapshots mixed in
def test_acknowledged_patches_survive_sigkill(base, tmp_path, every):
    state = tmp_path / "state"
    acked = run_and_kill(base, state, 40, every)
    assert [(x, y) for v, x, y in acked] == [pytest.approx(patch_xy(v)) for v, _, _ in acked]
    with MapStore.open(base, state, StoreConfig(snapshot_every=every)) as st:
        # every acknowledged patch is there; patches applied after the last line read may or
        # may not have become durable before the kill, but the map matches its version
        assert st.version >= acked[-1][0]
        assert_holds_exactly_its_versions(st)
        first = st.version
    # a second life continues the versions, and a second kill loses nothing either
    more = run_and_kill(base, state, 25, every)
    assert more[0][0] == first + 1
    with MapStore.open(base, state, StoreConfig(snapshot_every=every)) as st:
        assert st.version >= more[-1][0]
        assert_holds_exactly_its_versions(st)
