"""`make up` as a user runs it: the launcher brings the all-in-one profile up in dependency
order, says when every node is ready, and on Ctrl-C stops every node within its budget with a
finalised recording."""

from __future__ import annotations

import signal
import subprocess

import pytest

from common.recording import summarise
from services.launch.graph import load_profile
from tests.support import PY, Proc, free_port

pytestmark = pytest.mark.slow


def test_make_up_starts_every_node_after_its_needs_and_stops_them_all_cleanly(site_map, tmp_path):
    runs = tmp_path / "runs"
    up = Proc(
        [
            PY,
            "-m",
            "services.launch",
            "--router",
            f"tcp/127.0.0.1:{free_port()}",
            "--world",
            "worlds/default.yaml",
            "--map",
            str(site_map),
            "--runs",
            str(runs),
            "--console-port",
            str(free_port()),  # never the 8080 of a `make up` on this machine
        ],
        tmp_path / "up.log",
    )
    try:
        up.wait_for("every node ready after", 300)
        up.signal(signal.SIGINT)
        assert up.p.wait(120) == 0
    except (AssertionError, subprocess.TimeoutExpired):
        print(up.output())
        raise
    finally:
        up.stop()
    lines = up.output().splitlines()
    graph = load_profile("all-in-one")

    def at(text: str) -> int:
        return next(i for i, line in enumerate(lines) if text in line)

    for node in graph.nodes.values():
        ready = at(f"launch | {node.name} ready after")
        for need in node.needs:  # a node is started only once what it needs is ready
            assert at(f"launch | {need} ready after") < ready, (node.name, need)
        assert any(f"{node.name:>14} | stopped (0) in" in line for line in lines), node.name
    # stopped in reverse order: the navigator first, the recorder last before the router
    assert at(f"{'navigator':>14} | stopped") < at(f"{'motor_gateway':>14} | stopped")
    assert at(f"{'recorder':>14} | stopped") > max(
        at(f"{n:>14} | stopped") for n in graph.nodes if n not in ("recorder", "router")
    )
    (recording,) = runs.glob("up-*.mcap")
    info = summarise(recording)
    assert not info["notes"], info["notes"]  # finalised: read from its summary
    assert info["messages"] > 0
