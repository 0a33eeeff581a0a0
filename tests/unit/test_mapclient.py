"""MapFollower on the memory bus: it waits for the store, follows newer versions only, and
forgets an announcement the store never serves."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
import pytest

from common.bus import memory_bus
from common.gridmap import FREE, GridMap
from common.mapclient import MapFollower
from common.waiting import wait_until

SITE = "lab"


class Store:
    """The map store's queryable (once `open()`) and its version announcements."""

    def __init__(self) -> None:
        self.bus = memory_bus()
        self.version = 1
        self.requests = 0
        self.layers: list[list[str]] = []  # asked for, per request

    def open(self) -> None:
        self.bus.queryable(f"kinbot/site/{SITE}/map", "Map", self.answer, "MapRequest")

    def answer(self, req: Any, _key: str, _params: dict[str, str]) -> dict[str, Any]:
        self.requests += 1
        self.layers.append(req["layers"])
        return {
            "stamp_ns": time.time_ns(),
            "site": SITE,
            "version": self.version,
            "resolution_m": 0.1,
            "origin": [0.0, 0.0],
            "width": 4,
            "height": 3,
            "occ": np.full((3, 4), FREE, np.int8),
        }

    def announce(self, version: int) -> None:
        msg = {"stamp_ns": time.time_ns(), "site": SITE, "version": version, "reason": "test"}
        self.bus.publish(f"kinbot/site/{SITE}/map/version", "MapVersion", msg)


class Next:
    """`next_map()` on a thread: what it returned, once it did."""

    def __init__(self, follower: MapFollower) -> None:
        self.got: list[GridMap | None] = []
        self.t = threading.Thread(target=lambda: self.got.append(follower.next_map()))
        self.t.start()

    def result(self) -> GridMap | None:
        assert wait_until(lambda: not self.t.is_alive(), 30.0), "next_map never returned"
        return self.got[0]


@pytest.fixture
def store() -> Store:
    return Store()


@pytest.fixture
def stop() -> Any:
    ev = threading.Event()
    yield ev
    ev.set()


def follower(store: Store, stop: threading.Event, **kw: float) -> MapFollower:
    kw.setdefault("retry_s", 0.001)
    kw.setdefault("retry_max_s", 0.002)
    return MapFollower(store.bus, SITE, stop, logging.getLogger("test.map"), **kw)


def test_the_first_map_is_waited_for(store, stop, caplog):
    maps = follower(store, stop)
    caplog.set_level(logging.INFO, "test.map")
    first = Next(maps)
    assert wait_until(lambda: "waiting for the map on kinbot/site/lab/map" in caplog.text, 30.0)
    store.open()  # the store comes up late
    grid = first.result()
    assert grid is not None and grid.version == 1 and grid.shape == (3, 4)
    assert maps.version == 1 and maps.announced == 1
    assert store.layers == [["occ"]]  # the occupancy grid only: no navigable layer to compute


def test_only_a_newer_announced_version_is_fetched(store, stop):
    store.open()
    maps = follower(store, stop)
    assert (g := maps.next_map()) is not None and g.version == 1
    nxt = Next(maps)
    store.announce(1)  # the store's periodic announcement of what it serves: nothing to do
    time.sleep(0.3)
    assert nxt.t.is_alive() and store.requests == 1
    store.version = 3
    store.announce(3)
    assert (g := nxt.result()) is not None and g.version == 3


def test_an_announced_version_the_store_never_serves_is_forgotten(store, stop, caplog):
    store.open()
    maps = follower(store, stop, stale_s=0.05)
    assert maps.next_map() is not None
    store.version = 0  # older than the loaded version: never handed out
    nxt = Next(maps)
    store.announce(2)
    assert wait_until(lambda: maps.announced == 1, 30.0)  # forgotten after stale_s
    assert "map version 2 was announced but the store serves 0: ignored" in caplog.text
    assert nxt.t.is_alive() and store.requests >= 2
    stop.set()
    assert nxt.result() is None  # stopped while waiting
