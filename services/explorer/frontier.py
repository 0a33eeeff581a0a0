"""Frontiers: where known free space meets unknown space, and where the robot can stand to see
past them. Knows nothing of the bus.

A frontier cell is a FREE cell with an UNKNOWN 4-neighbour; 8-connected frontier cells form a
frontier, and frontiers smaller than `min_cells` (a cell or two of noise) are ignored, as are
frontier cells near a spot already given up (`given_up`). The robot can reach the navigable
cells (the robot-radius clearance of `GridMap.navigable`) connected to the one it stands on;
the goal of a frontier is the reachable cell with room to turn in place (`turn_radius_m` clear
of anything not free) within `reach_m` of it (else within `room_reach_m`) that is fewest steps
(4-connected, 1 step per cell) away. A frontier with no such cell gets no goal: the robot
would have to turn in place to leave a spot without that room, and the footprint's corners
would sweep the furniture. Only when no frontier has such a goal (a start among unknown
wedges: beams beyond the camera's range clear nothing) is a goal offered that has only
`turn_radius_m` without an obstacle, unknown cells allowed (`room` False: no final turn there).
Its `look` point, the frontier cells' mean within `look_m` of the goal, is where the robot
should face on arrival.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from common.gridmap import FREE, UNKNOWN, GridMap

Point = tuple[float, float]


@dataclass(frozen=True)
class FrontierParams:
    robot_radius_m: float = 0.30  # the planner's navigable layer
    # a goal cell this far from anything not free: the robot turns in place there (a look-around)
    # and its footprint's far corner is 0.361 m from its centre
    turn_radius_m: float = 0.45  # plus the map's and the pose's error
    min_cells: int = 6  # smaller frontiers are noise (0.3 m at 5 cm cells)
    reach_m: float = 0.5  # a goal this close to its frontier sees past it
    room_reach_m: float = 1.0  # else, the goal with room to turn is sought this far from it
    look_m: float = 1.5
    start_snap_m: float = 0.5  # the robot's cell, when not navigable, snaps this far
    given_up_m: float = 0.6  # frontier cells this close to a spot given up are ignored


@dataclass
class Frontier:
    goal: Point  # map frame, m
    look: Point
    path_m: float  # from the robot, along navigable cells (4-connected steps)
    cells: int
    room: bool = True  # turn_radius_m clear of unknown too: a look-around there is safe


def frontier_cells(grid: GridMap) -> np.ndarray:
    """FREE cells with an UNKNOWN 4-neighbour (bool, grid shape)."""
    unknown = np.pad(grid.occ == UNKNOWN, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    return (grid.occ == FREE) & near


def steps_from(nav: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """4-connected steps from `start` (row, col) over `nav`; -1 where unreachable. Not 8: the
    planner's diagonal steps never cut a blocked corner, so they reach only what 4 reach."""
    steps = np.full(nav.shape, -1, np.int32)
    front = np.zeros(nav.shape, np.uint8)
    front[start] = 1
    seen = front.copy()
    allowed = nav.astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    n = 0
    while front.any():
        steps[front > 0] = n
        grown = np.asarray(cv2.dilate(seen, kernel), np.uint8) & allowed
        front = grown & ~seen
        seen |= grown
        n += 1
    return steps


def nearest_navigable(
    nav: np.ndarray, cell: tuple[int, int], max_cells: int
) -> tuple[int, int] | None:
    """The navigable cell nearest `cell` (row, col) within `max_cells`, or None."""
    r, c = cell
    h, w = nav.shape
    r0, r1 = max(0, r - max_cells), min(h, r + max_cells + 1)
    c0, c1 = max(0, c - max_cells), min(w, c + max_cells + 1)
    rows, cols = np.nonzero(nav[r0:r1, c0:c1])
    if len(rows) == 0:
        return None
    d2 = (rows + r0 - r) ** 2 + (cols + c0 - c) ** 2
    i = int(np.argmin(d2))
    if d2[i] > max_cells**2:
        return None
    return int(rows[i] + r0), int(cols[i] + c0)


def find_frontiers(
    grid: GridMap,
    robot: Point,
    params: FrontierParams,
    given_up: list[Point] = (),  # type: ignore[assignment]
) -> list[Frontier] | None:
    """The reachable frontiers, nearest first (empty: nothing left to explore from here);
    None when the robot is not on the map's navigable part (no cell within `start_snap_m`)."""
    res = grid.resolution_m
    ox, oy = grid.origin_xy_m
    h, w = grid.shape
    nav = grid.navigable(params.robot_radius_m)
    cell = (math.floor((robot[1] - oy) / res), math.floor((robot[0] - ox) / res))
    if not (0 <= cell[0] < h and 0 <= cell[1] < w):
        return None
    start = cell if nav[cell] else nearest_navigable(nav, cell, round(params.start_snap_m / res))
    if start is None:
        return None
    steps = steps_from(nav, start)
    reachable = steps >= 0
    roomy = reachable & grid.navigable(params.turn_radius_m)
    fr = frontier_cells(grid).astype(np.uint8)
    for gx, gy in given_up:
        centre = (int((gx - ox) / res), int((gy - oy) / res))
        cv2.circle(fr, centre, round(params.given_up_m / res), 0, -1)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fr, connectivity=8)
    mine = [labels == k for k in range(1, count) if stats[k, cv2.CC_STAT_AREA] >= params.min_cells]
    found = _with_goals(grid, mine, steps, roomy, params, room=True)
    if found or not mine:
        return found
    # no frontier has a goal with room: one where only unknown cells are that near
    return _with_goals(grid, mine, steps, reachable & _no_obstacle(grid, params), params, False)


def _no_obstacle(grid: GridMap, params: FrontierParams) -> np.ndarray:
    """Cells `turn_radius_m` from any occupied cell's edge (unknown cells count as free)."""
    clear = GridMap(
        np.where(grid.occ == UNKNOWN, FREE, grid.occ).astype(np.int8), grid.resolution_m
    )
    return clear.navigable(params.turn_radius_m)


def _with_goals(
    grid: GridMap,
    frontiers: list[np.ndarray],
    steps: np.ndarray,
    goals_ok: np.ndarray,
    params: FrontierParams,
    room: bool,
) -> list[Frontier]:
    """The frontiers (bool masks) that have a goal among `goals_ok`, nearest first."""
    res = grid.resolution_m
    ox, oy = grid.origin_xy_m
    h, w = grid.shape
    out = []
    yy, xx = np.mgrid[0:h, 0:w]
    for mine in frontiers:
        dist = cv2.distanceTransform((~mine).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        dist_m = dist * res
        cand = goals_ok & (dist_m <= params.reach_m)
        if not cand.any():
            cand = goals_ok & (dist_m <= params.room_reach_m)
        if not cand.any():
            continue
        s = np.where(cand, steps, np.iinfo(np.int32).max)
        r, c = np.unravel_index(int(np.argmin(s)), s.shape)
        near = mine & ((yy - r) ** 2 + (xx - c) ** 2 <= (params.look_m / res) ** 2)
        ly, lx = (
            (yy[near].mean(), xx[near].mean()) if near.any() else (yy[mine].mean(), xx[mine].mean())
        )
        out.append(
            Frontier(
                goal=(ox + (c + 0.5) * res, oy + (r + 0.5) * res),
                look=(ox + (lx + 0.5) * res, oy + (ly + 0.5) * res),
                path_m=float(steps[r, c]) * res,
                cells=int(mine.sum()),
                room=room,
            )
        )
    return sorted(out, key=lambda f: f.path_m)
