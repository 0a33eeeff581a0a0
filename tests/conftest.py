"""Fixtures: a real zenoh router on a free loopback port, and child processes that are always
torn down (by process group)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from common.bus import Bus
from tests.support import PY, Proc, free_port, open_bus

# property tests draw the same examples on every run, so CI is reproducible; explore new ones
# with HYPOTHESIS_PROFILE=explore
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False, max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # the real-time phase (deploy/run_tests.sh, --dist loadgroup) has two lanes: the stack tests
    # one after another, and beside them the light plant tests one after another
    for item in items:
        if item.get_closest_marker("plant"):
            item.add_marker(pytest.mark.xdist_group("plant"))
        elif item.get_closest_marker("slow") or item.get_closest_marker("alone"):
            item.add_marker(pytest.mark.xdist_group("stack"))


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Callable[..., Proc]]:
    started: list[Proc] = []

    def spawn(*args: str, env: dict[str, str] | None = None) -> Proc:
        p = Proc(list(args), tmp_path / f"proc{len(started)}.log", env)
        started.append(p)
        return p

    yield spawn
    for p in reversed(started):
        p.stop()


@pytest.fixture
def router(procs: Callable[..., Proc]) -> str:
    """Endpoint of a fresh router on a free loopback port (never 7447)."""
    for _ in range(3):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        r = procs(PY, "-m", "common.router", "--listen", endpoint)
        try:
            r.wait_for("router listening", 20)
            return endpoint
        except AssertionError:
            r.stop()
    raise AssertionError("could not start a router")


@pytest.fixture
def bus(router: str) -> Iterator[Bus]:
    b = open_bus(router)
    yield b
    b.close()


@pytest.fixture(scope="session")
def site_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default world's map, built once per session from a 1 M-point raw scan (missions and
    bring-up tests share it)."""
    from services.map_store.default_map import ensure_map

    return ensure_map(
        tmp_path_factory.mktemp("maps") / "default", lambda _s: None, raw_scan_points=1_000_000
    )
