"""A site's map from the map store (`kinbot/site/<site>/map`, MapRequest -> Map).

`fetch_map(bus, site)` asks once. `MapFollower` keeps a service on the current
map: it waits for the first one (the store may be late, loading or restarting) and then fetches
each newer version announced on `kinbot/site/<site>/map/version`.

Both ask for the occupancy layer only (no robot radius): each user derives what it needs from
it with its own radius. The planner, the localiser, the console and the Foxglove bridge follow
the map this way. The navigator needs only the version
numbers (it subscribes to the announcements itself) and the obstacle watch no map at all (it
sends patches to the store).
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from common.bus import Bus, Reply
from common.errors import BusError, KinbotError
from common.gridmap import GridMap
from common.messages import Map, MapRequest, MapVersion
from common.waiting import Deadline

LOG_EVERY_S = 10.0  # "waiting for the map" at most this often while the store does not answer


class MapUnavailable(KinbotError):
    """The map store gave no usable map this time (the message says why)."""


def grid_from_map(msg: Map) -> GridMap:
    """A GridMap from a Map message (needs the `occ` layer)."""
    site = msg.get("site", "?")
    occ = msg.get("occ")
    if occ is None:
        raise MapUnavailable(f"map of site {site!r}: reply has no 'occ' layer")
    occ = np.asarray(occ)
    if occ.shape != (msg["height"], msg["width"]):
        raise MapUnavailable(
            f"map of site {site!r}: occ has shape {occ.shape}, height x width is "
            f"{msg['height']} x {msg['width']}"
        )
    ox, oy = (float(v) for v in msg["origin"])
    try:
        return GridMap(
            np.array(occ, dtype=np.int8),
            float(msg["resolution_m"]),
            (ox, oy),
            version=int(msg["version"]),
        )
    except ValueError as e:
        raise MapUnavailable(f"map of site {site!r}: {e}") from None


def fetch_map(bus: Bus, site: str, timeout_s: float = 2.0) -> GridMap:
    """The newest occupancy grid any map store of `site` answers with."""
    key = f"kinbot/site/{site}/map"
    request: MapRequest = {"layers": ["occ"]}
    try:
        replies: list[Reply[Map]] = bus.get(key, "Map", request, "MapRequest", timeout_s=timeout_s)
    except BusError as e:
        raise MapUnavailable(f"{key}: {e}") from None
    if not replies:
        raise MapUnavailable(f"{key}: no reply")
    grids, problems = [], []
    for r in replies:
        if r.msg is None:
            problems.append(f"{r.key}: {r.error}")
            continue
        try:
            grids.append(grid_from_map(r.msg))
        except MapUnavailable as e:
            problems.append(str(e))
    if not grids:
        raise MapUnavailable("; ".join(problems))
    return max(grids, key=lambda g: g.version)


class MapFollower:
    """The map of `site`, kept current. `next_map()` blocks until there is a map to load (the
    first one, then one newer than the last it returned), returns it, and None once `stop` is
    set; between tries while the store does not answer, the pause doubles from `retry_s` to
    `retry_max_s`.

    Versions only go forward. An announcement of a version already returned changes nothing. A
    store that still serves an older or the same version after a newer one was announced (it
    has not caught up) is asked again; after `stale_s` the announcement is taken for a bad
    message and forgotten. A map the caller refuses is not asked for again until a newer version
    is announced.
    """

    def __init__(
        self,
        bus: Bus,
        site: str,
        stop: threading.Event,
        log: logging.Logger,
        timeout_s: float = 2.0,
        retry_s: float = 0.5,
        retry_max_s: float = 4.0,
        stale_s: float = 2.0,
    ) -> None:
        self.bus, self.site = bus, site
        self.stop, self.log = stop, log
        self.timeout_s, self.retry_s, self.retry_max_s = timeout_s, retry_s, retry_max_s
        self.stale_s = stale_s
        self.key = f"kinbot/site/{site}/map"
        self._cond = threading.Condition()
        self._announced = -1
        self._version = -1
        bus.subscribe(f"{self.key}/version", "MapVersion", self._on_version)

    @property
    def announced(self) -> int:
        """The newest version announced (or returned), -1 before any."""
        with self._cond:
            return self._announced

    @property
    def version(self) -> int:
        """The version `next_map` returned last, -1 before the first."""
        with self._cond:
            return self._version

    def _on_version(self, msg: MapVersion, _key: str) -> None:
        with self._cond:
            self._announced = max(self._announced, int(msg["version"]))
            self._cond.notify_all()

    def _wanted(self) -> bool:
        return self._version < 0 or self._announced > self._version

    def next_map(self) -> GridMap | None:
        pause, tries, logged = self.retry_s, 0, -math.inf
        stale: Deadline | None = None  # since the store first served an older version
        while not self.stop.is_set():
            with self._cond:
                if not self._wanted():
                    stale = None
                    self._cond.wait(0.2)  # `stop` cannot wake us: look again soon
                    continue
                have = self._version
            tries += 1
            try:
                grid = fetch_map(self.bus, self.site, self.timeout_s)
            except MapUnavailable as e:
                if time.monotonic() - logged >= LOG_EVERY_S:
                    logged = time.monotonic()
                    self.log.info("waiting for the map on %s (%s; try %d)", self.key, e, tries)
                self.stop.wait(pause)
                pause = min(2 * pause, self.retry_max_s)
                continue
            pause = self.retry_s
            if grid.version > have:
                with self._cond:
                    self._version = grid.version
                    self._announced = max(self._announced, grid.version)
                return grid
            stale = stale or Deadline(self.stale_s)
            if stale.expired():
                with self._cond:
                    self.log.warning(
                        "map version %d was announced but the store serves %d: ignored",
                        self._announced,
                        grid.version,
                    )
                    self._announced = have
                stale = None
                continue
            self.stop.wait(min(self.retry_s, 0.2))
        return None
