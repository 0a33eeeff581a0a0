"""The footprint measurements (tests/footprint.py) on real child processes."""

from __future__ import annotations

import os

from common.paths import ROOT
from common.waiting import wait_until
from tests.footprint import cpu_percent, find_nodes, memory_mb, node_name
from tests.support import PY, Proc


def test_a_node_is_named_after_its_module():
    assert node_name([PY, "-m", "services.recorder", "record", "--out", "x"]) == "recorder"
    assert node_name([PY, "-m", "common.router", "--listen", "tcp/127.0.0.1:7447"]) == "router"
    assert node_name([PY, "-m", "services.sim.__main__", "run"]) == "sim"
    assert node_name([PY, "script.py"]) is None and node_name([PY, "-m"]) is None


def test_children_run_from_the_repository_are_found_and_measured(tmp_path):
    busy = Proc([PY, "-m", "timeit", "-n", "1000000000", "pass"], tmp_path / "busy.log")
    idle = Proc([PY, "-m", "http.server", "0", "--bind", "127.0.0.1"], tmp_path / "idle.log")
    try:
        want = {"timeit", "server"}

        def both() -> dict | None:
            found = find_nodes(ROOT, parent=os.getpid())
            return found if want <= set(found) else None

        nodes = wait_until(both, 20)
        assert nodes is not None and set(nodes) == want
        cpu = cpu_percent(nodes, 1.0)
        assert cpu["timeit"] > cpu["server"] >= 0.0, cpu
        for m in memory_mb(nodes).values():
            assert 0.0 < m.uss <= m.pss <= m.rss
        # a process run from another folder is someone else's
        assert find_nodes(tmp_path, parent=os.getpid()) == {}
    finally:
        busy.stop()
        idle.stop()
