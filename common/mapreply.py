"""The reply to a MapRequest from a grid: shared by every node that answers the site's map key
(the map store for a prebuilt map, the mapper while it builds one)."""

from __future__ import annotations

import time

import numpy as np

from common.gridmap import GridMap
from common.messages import Map, MapRequest


def map_reply(grid: GridMap, site: str, req: MapRequest) -> Map:
    """The layers `req` asks for: `occ`, and `navigable` for its robot radius (m)."""
    h, w = grid.shape
    out: Map = {
        "stamp_ns": time.time_ns(),
        "site": site,
        "version": grid.version,
        "resolution_m": grid.resolution_m,
        "origin": list(grid.origin_xy_m),
        "width": w,
        "height": h,
    }
    if "occ" in req["layers"]:
        out["occ"] = grid.occ
    if "navigable" in req["layers"]:  # the radius is that of this layer, so only with it
        out["robot_radius_m"] = req["robot_radius_m"]
        out["navigable"] = grid.navigable(req["robot_radius_m"]).astype(np.uint8)
    return out
