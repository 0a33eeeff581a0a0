"""Primitive solids of a world and their meshes.

Every wall piece, piece of furniture and actor is one or more `Solid`: a vertical prism with a
box (oriented rectangle) or disc footprint spanning heights z0..z1 above the floor. The same
primitives drive the triangle mesh (rendering), the ground-truth grid and the collision check,
so the three always agree. World frame: x, y on the floor, z up, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.o3d import o3d

CYLINDER_SEGMENTS = 24


@dataclass(frozen=True)
class Solid:
    kind: str  # "box" | "cylinder"
    name: str
    group: str  # "wall" | "furniture" | "actor"
    cx: float
    cy: float
    z0: float
    z1: float
    sx: float = 0.0  # box length along yaw (m)
    sy: float = 0.0  # box width across yaw (m)
    yaw: float = 0.0  # rad
    radius: float = 0.0  # cylinder

    def footprint(self) -> np.ndarray:
        """Footprint outline [N, 2] (counter-clockwise); a cylinder as a polygon around it."""
        if self.kind == "box":
            hx, hy = self.sx / 2, self.sy / 2
            local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            rot = np.array([[c, -s], [s, c]])
            return local @ rot.T + (self.cx, self.cy)
        a = np.linspace(0, 2 * math.pi, CYLINDER_SEGMENTS, endpoint=False)
        # circumscribed polygon, so it never under-covers the disc
        r = self.radius / math.cos(math.pi / CYLINDER_SEGMENTS)
        return np.stack([self.cx + r * np.cos(a), self.cy + r * np.sin(a)], axis=1)

    def overlaps_height(self, lo: float, hi: float) -> bool:
        return self.z0 < hi and self.z1 > lo

    def moved(self, cx: float, cy: float, yaw: float) -> Solid:
        return Solid(
            self.kind,
            self.name,
            self.group,
            cx,
            cy,
            self.z0,
            self.z1,
            self.sx,
            self.sy,
            yaw,
            self.radius,
        )


def wall_piece(
    name: str, p0: np.ndarray, p1: np.ndarray, thickness: float, z0: float, z1: float
) -> Solid:
    """One straight wall piece from p0 to p1 (its centre line), heights z0..z1."""
    d = p1 - p0
    mid = (p0 + p1) / 2
    return Solid(
        "box",
        name,
        "wall",
        float(mid[0]),
        float(mid[1]),
        z0,
        z1,
        sx=float(np.hypot(*d)),
        sy=thickness,
        yaw=math.atan2(d[1], d[0]),
    )


def solid_mesh(solid: Solid, local: bool = False) -> o3d.geometry.TriangleMesh:
    """Closed triangle mesh of a solid, in the world frame (or its own frame if `local`)."""
    h = solid.z1 - solid.z0
    if solid.kind == "box":
        m = o3d.geometry.TriangleMesh.create_box(solid.sx, solid.sy, h)
        m.translate((-solid.sx / 2, -solid.sy / 2, 0.0))
    else:
        m = o3d.geometry.TriangleMesh.create_cylinder(solid.radius, h, CYLINDER_SEGMENTS, 1)
        m.translate((0.0, 0.0, h / 2))
    m.translate((0.0, 0.0, solid.z0))
    if not local:
        c, s = math.cos(solid.yaw), math.sin(solid.yaw)
        tf = np.eye(4)
        tf[:2, :2] = [[c, -s], [s, c]]
        tf[:2, 3] = (solid.cx, solid.cy)
        m.transform(tf)
    return m


def polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple polygon; returns vertex index triples (CCW)."""
    idx = list(range(len(poly)))
    if polygon_area(poly) < 0:
        idx.reverse()
    tris: list[tuple[int, int, int]] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * len(poly) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            a, b, c = idx[k - 1], idx[k], idx[(k + 1) % n]
            pa, pb, pc = poly[a], poly[b], poly[c]
            cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
            if cross <= 1e-12:
                continue  # reflex or degenerate corner
            others = [poly[j] for j in idx if j not in (a, b, c)]
            if any(_in_triangle(p, pa, pb, pc) for p in others):
                continue
            tris.append((a, b, c))
            del idx[k]
            break
        else:
            raise ValueError("floor outline is not a simple polygon (self-intersecting?)")
    tris.append((idx[0], idx[1], idx[2]))
    return np.array(tris, dtype=np.int32)


def _in_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    def side(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> float:
        return float((p1[0] - p3[0]) * (p2[1] - p3[1]) - (p2[0] - p3[0]) * (p1[1] - p3[1]))

    d1, d2, d3 = side(p, a, b), side(p, b, c), side(p, c, a)
    has_neg = d1 < 0 or d2 < 0 or d3 < 0
    has_pos = d1 > 0 or d2 > 0 or d3 > 0
    return not (has_neg and has_pos)


def horizontal_polygon_mesh(poly: np.ndarray, z: float, up: bool) -> o3d.geometry.TriangleMesh:
    """The floor (normal up) or ceiling (normal down) over a polygon."""
    tris = triangulate_polygon(poly)
    if not up:
        tris = tris[:, ::-1]
    verts = np.column_stack([poly, np.full(len(poly), z)])
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(verts), o3d.utility.Vector3iVector(np.ascontiguousarray(tris))
    )
    return m


def points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points [N, 2]."""
    x, y = pts[..., 0], pts[..., 1]
    inside = np.zeros(x.shape, dtype=bool)
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        if y0 == y1:
            continue
        crosses = (y0 > y) != (y1 > y)
        xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xi)
    return inside


def rotate_rows(v: np.ndarray, rot: np.ndarray, out: np.ndarray) -> None:
    """out[i] = rot @ v[i] for row vectors [N, 3]; column-wise, which beats a BLAS call with
    an inner dimension of 3 (and does not contend for threads)."""
    for j in range(3):
        np.multiply(v[:, 0], rot[j, 0], out=out[:, j])
        out[:, j] += v[:, 1] * rot[j, 1]
        out[:, j] += v[:, 2] * rot[j, 2]
