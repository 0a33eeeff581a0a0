"""Synthetic raw scans with a known answer: a room (floor, walls, boxes, a table) sampled as a
noisy, unevenly dense point cloud, moved by a rigid transform so the floor is not the XY plane.

Used by the tests and the benchmark; `Room.truth_grid` is the ground-truth map in the world frame
(floor z = 0) against which a built map is scored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap


@dataclass
class Box:
    x0: float
    y0: float
    x1: float
    y1: float
    z1: float  # height of the top
    z0: float = 0.0  # bottom (a table top has z0 > 0)
    top: bool = True


@dataclass
class Room:
    width_m: float = 6.0  # along x
    depth_m: float = 4.0  # along y
    wall_height_m: float = 2.4
    walls: tuple[bool, bool, bool, bool] = (True, True, True, True)  # y=0, x=W, y=D, x=0
    ceiling: bool = False
    boxes: list[Box] = field(default_factory=list)

    def surfaces(self) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
        """(name, corner, edge_u, edge_v) parallelograms making up the scene."""
        w, d, h = self.width_m, self.depth_m, self.wall_height_m
        out = [("floor", np.array([0, 0, 0.0]), np.array([w, 0, 0.0]), np.array([0, d, 0.0]))]
        walls = [
            (np.array([0, 0, 0.0]), np.array([w, 0, 0.0])),
            (np.array([w, 0, 0.0]), np.array([0, d, 0.0])),
            (np.array([0, d, 0.0]), np.array([w, 0, 0.0])),
            (np.array([0, 0, 0.0]), np.array([0, d, 0.0])),
        ]
        for on, (c, u) in zip(self.walls, walls, strict=True):
            if on:
                out.append(("wall", c, u, np.array([0, 0, h])))
        if self.ceiling:
            out.append(
                ("ceiling", np.array([0, 0, h]), np.array([w, 0, 0.0]), np.array([0, d, 0.0]))
            )
        for b in self.boxes:
            sx, sy, sz = b.x1 - b.x0, b.y1 - b.y0, b.z1 - b.z0
            c = np.array([b.x0, b.y0, b.z0])
            ez = np.array([0, 0, sz])
            out += [
                ("box", c, np.array([sx, 0, 0]), ez),
                ("box", c, np.array([0, sy, 0]), ez),
                ("box", c + np.array([sx, 0, 0]), np.array([0, sy, 0]), ez),
                ("box", c + np.array([0, sy, 0]), np.array([sx, 0, 0]), ez),
            ]
            if b.top:
                out.append(("box", c + ez, np.array([sx, 0, 0]), np.array([0, sy, 0])))
            if b.z0 > 0:  # underside of a table top
                out.append(("box", c, np.array([sx, 0, 0]), np.array([0, sy, 0])))
        return out

    def truth_grid(
        self, resolution_m: float = 0.05, margin_m: float = 0.5, max_z_m: float = 0.45
    ) -> GridMap:
        """World-frame map: FREE room floor, OCCUPIED walls and anything below max_z_m."""
        n_x = math.ceil((self.width_m + 2 * margin_m) / resolution_m)
        n_y = math.ceil((self.depth_m + 2 * margin_m) / resolution_m)
        origin = (-margin_m, -margin_m)
        xs = origin[0] + (np.arange(n_x) + 0.5) * resolution_m
        ys = origin[1] + (np.arange(n_y) + 0.5) * resolution_m
        gx, gy = np.meshgrid(xs, ys)
        occ = np.full((n_y, n_x), UNKNOWN, np.int8)
        inside = (gx > 0) & (gx < self.width_m) & (gy > 0) & (gy < self.depth_m)
        occ[inside] = FREE
        half = 0.5 * resolution_m

        def cover(x0: float, y0: float, x1: float, y1: float) -> None:
            occ[(gx + half > x0) & (gx - half < x1) & (gy + half > y0) & (gy - half < y1)] = (
                OCCUPIED
            )

        w, d, t = self.width_m, self.depth_m, 1e-3
        for on, rect in zip(
            self.walls,
            [(0, -t, w, t), (w - t, 0, w + t, d), (0, d - t, w, d + t), (-t, 0, t, d)],
            strict=True,
        ):
            if on:
                cover(*rect)
        for b in self.boxes:
            if b.z0 < max_z_m:
                cover(b.x0, b.y0, b.x1, b.y1)
        return GridMap(occ, resolution_m, origin)


def table(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    height_m: float = 0.75,
    leg_m: float = 0.05,
    top_m: float = 0.03,
) -> list[Box]:
    """A table: a top above the obstacle band and four legs standing on the floor."""
    legs = [
        Box(x, y, x + leg_m, y + leg_m, height_m - top_m, top=False)
        for x in (x0, x1 - leg_m)
        for y in (y0, y1 - leg_m)
    ]
    return [*legs, Box(x0, y0, x1, y1, height_m, z0=height_m - top_m)]


def default_room() -> Room:
    return Room(
        boxes=[
            Box(1.0, 1.0, 1.6, 1.5, 0.4),
            Box(4.2, 2.6, 4.8, 3.6, 0.9),
            Box(2.9, 0.0, 3.3, 0.5, 0.3),
            *table(2.0, 2.4, 3.4, 3.4),
        ]
    )


def random_pose(rng: np.random.Generator, tilt_deg: float = 35.0) -> np.ndarray:
    """A rigid 4x4 transform: tilt about a random horizontal axis, any yaw, a shift."""
    yaw = rng.uniform(-math.pi, math.pi)
    axis = np.array([math.cos(yaw + 1.0), math.sin(yaw + 1.0), 0.0])
    ang = math.radians(tilt_deg)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r_tilt = np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * k @ k
    r_yaw = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    )
    t = np.eye(4)
    t[:3, :3] = r_tilt @ r_yaw
    t[:3, 3] = rng.uniform(-3, 3, 3)
    return t


def sample_raw_scan(
    room: Room,
    n_points: int,
    rng: np.random.Generator,
    *,
    noise_m: float = 0.008,
    outlier_fraction: float = 0.002,
    pose: np.ndarray | None = None,
    uneven: bool = True,
) -> np.ndarray:
    """float64 [N, 3] points on the room's surfaces, in the scan frame (`pose` @ world)."""
    surf = room.surfaces()
    area = np.array([np.linalg.norm(np.cross(u, v)) for _, _, u, v in surf])
    weight = area * (rng.uniform(0.4, 2.0, len(surf)) if uneven else 1.0)
    n_out = int(outlier_fraction * n_points)
    counts = rng.multinomial(n_points - n_out, weight / weight.sum())
    parts = []
    for (_, c, u, v), n in zip(surf, counts, strict=True):
        if n == 0:
            continue
        ab = rng.random((n, 2), dtype=np.float64)
        if uneven:  # density falls off across the surface, as with a moving scanner
            ab[:, 0] = ab[:, 0] ** rng.uniform(0.7, 1.4)
        parts.append(c + ab[:, :1] * u + ab[:, 1:] * v)
    pts = np.vstack(parts)
    pts += rng.normal(0.0, noise_m, pts.shape)
    lo = np.array([0, 0, 0.0])
    hi = np.array([room.width_m, room.depth_m, room.wall_height_m])
    pts = np.vstack([pts, lo + rng.random((n_out, 3)) * (hi - lo)])
    rng.shuffle(pts)
    if pose is not None:
        pts = pts @ pose[:3, :3].T + pose[:3, 3]
    return pts


@dataclass
class Score:
    iou: float  # navigable area: built vs truth, on the truth grid
    obstacle_cells_navigable: int  # truth OCCUPIED cells whose centre is navigable in the build
    truth_cells: int
    built_cells: int


def score_map(
    built: GridMap,
    truth: GridMap,
    world_to_map: np.ndarray,
    robot_radius_m: float = 0.27,
    truth_navigable: np.ndarray | None = None,
    truth_obstacles: np.ndarray | None = None,
) -> Score:
    """Compare the navigable layers on the truth grid's cells.

    `world_to_map` (4x4) takes truth coordinates to the built map's frame (for a synthetic scan:
    build transform @ scan pose). The truth's navigable cells default to
    `truth.navigable(robot_radius_m)` and its obstacle cells to `truth.occ == OCCUPIED`; pass
    them (bool arrays of truth's shape) when the truth comes as separate layers.
    """
    xy = truth.cell_centres() @ world_to_map[:2, :2].T + world_to_map[:2, 3]
    built_nav = built.lookup(built.navigable(robot_radius_m), xy, False)
    if truth_navigable is None:
        truth_navigable = truth.navigable(robot_radius_m)
    if truth_obstacles is None:
        truth_obstacles = truth.occ == OCCUPIED
    truth_nav = np.asarray(truth_navigable, bool).ravel()
    union = np.count_nonzero(built_nav | truth_nav)
    inter = np.count_nonzero(built_nav & truth_nav)
    obstacle = np.count_nonzero(built_nav & np.asarray(truth_obstacles, bool).ravel())
    return Score(
        inter / union if union else 0.0, int(obstacle), int(truth_nav.sum()), int(built_nav.sum())
    )
