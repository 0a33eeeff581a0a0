"""Fetching a site's map from the map store: `fetch_map(bus, site, robot_radius_m)` asks once,
`wait_for_map(...)` asks again with back-off until the store answers (it may be late, loading or
restarting) or `stop` is set.

Used by every service that needs the grid (planner, localiser, obstacle watch, navigator).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from common.bus import Bus, Reply
from common.errors import BusError, KinbotError
from common.gridmap import GridMap
from common.messages import Map, MapRequest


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


def fetch_map(bus: Bus, site: str, robot_radius_m: float, timeout_s: float = 2.0) -> GridMap:
    """The newest map any map store of `site` answers with."""
    key = f"kinbot/site/{site}/map"
    request: MapRequest = {"robot_radius_m": robot_radius_m, "layers": ["occ"]}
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


def wait_for_map(
    bus: Bus,
    site: str,
    robot_radius_m: float,
    stop: threading.Event,
    timeout_s: float = 2.0,
    retry_s: float = 0.5,
    retry_max_s: float = 4.0,
    on_wait: Callable[[int, MapUnavailable], None] | None = None,
) -> GridMap | None:
    """`fetch_map` until it gives a map; between tries `on_wait(try, why)` is called and the
    pause doubles from `retry_s` up to `retry_max_s`. None once `stop` is set."""
    pause, tries = retry_s, 0
    while not stop.is_set():
        tries += 1
        try:
            return fetch_map(bus, site, robot_radius_m, timeout_s)
        except MapUnavailable as e:
            if on_wait is not None:
                on_wait(tries, e)
        stop.wait(pause)
        pause = min(2 * pause, retry_max_s)
    return None
