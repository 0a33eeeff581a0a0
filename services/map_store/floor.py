"""Choosing the floor plane and the transform that puts it at z = 0 with normal +Z.

The floor is not merely the largest plane: a wall or a table top can be larger. A candidate must
(1) have its normal within `max_tilt_deg` of the expected up, and (2) carry the scene: little of
the cloud's mass may lie below it. Among candidates that pass, the one with most inliers wins.

When up is not known, it is inferred from the plane candidates themselves: every plane normal
(either sign) with almost no mass on its negative side is a possible up; the floor is also
perpendicular to the walls, so a candidate scores its own inliers plus the inliers of planes
perpendicular to it plus the points standing on it (up to `stand_m` above it, outside every
candidate plane: furniture rests on the floor). If the best two non-parallel candidates score within `ambiguity_ratio` of each
other the floor cannot be told apart and `FloorNotFound` is raised instead of guessing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.o3d import o3d
from common.plane import lsq_plane, ransac_plane


class FloorNotFound(ValueError):
    """No plane in the cloud qualifies as the floor (or several do equally well)."""


@dataclass(frozen=True)
class Plane:
    normal: np.ndarray  # unit [3]
    offset: float  # plane: normal . p + offset = 0
    inliers: int

    def signed_distance(self, pts: np.ndarray) -> np.ndarray:
        return pts @ self.normal + self.offset

    def flipped(self) -> Plane:
        return Plane(-self.normal, -self.offset, self.inliers)


@dataclass(frozen=True)
class FloorChoice:
    plane: Plane  # normal points up
    up: np.ndarray
    up_source: str  # "given" | "gravity: <where>" | "inferred"
    below_fraction: float
    candidates: int


def find_planes(
    pts: np.ndarray,
    distance_m: float,
    max_planes: int,
    min_fraction: float,
    iterations: int,
    seed: int,
) -> list[Plane]:
    """Sequential RANSAC: the largest planes, each fitted on what the previous ones left.

    Deterministic for a given seed: the samples come from one numpy generator (Open3D's
    multi-threaded RANSAC stops early at a thread-timing dependent iteration).
    """
    o3d.utility.random.seed(seed)  # Open3D's own state, for any later Open3D sampling
    rng = np.random.default_rng(seed)
    rest = pts
    planes: list[Plane] = []
    min_inliers = max(3, int(min_fraction * len(pts)))
    while len(planes) < max_planes and len(rest) >= min_inliers:
        inl_mask = ransac_plane(rest, distance_m, iterations, rng)
        if inl_mask is None or int(inl_mask.sum()) < min_inliers:
            break
        inl = rest[inl_mask]
        normal, offset = lsq_plane(inl, np.array([0.0, 0.0, 1.0]), 0.0)  # side is chosen later
        planes.append(Plane(normal, offset, len(inl)))
        rest = rest[~inl_mask]
    return planes


def refit(pts: np.ndarray, plane: Plane, band_m: float) -> Plane:
    """The plane refitted (least squares) on all points within `band_m`; the normal keeps its side."""
    inl = pts[np.abs(plane.signed_distance(pts)) <= band_m]
    if len(inl) < 3:
        return plane
    n, d = lsq_plane(inl, plane.normal, plane.offset)
    return Plane(n, d, len(inl))


def refine(
    pts: np.ndarray, plane: Plane, band_m: float, min_band_m: float = 0.01, rounds: int = 8
) -> Plane:
    """The plane refitted on its inliers with a band that shrinks to the sensor's noise level.

    Each round fits least squares on the points within the band, then sets the band to 3 robust
    standard deviations (1.4826 MAD) of their residuals, never below `min_band_m`: objects
    standing on the floor and the slope a wide band lets in fall out, the floor's noise stays.
    """
    for _ in range(rounds):
        r = plane.signed_distance(pts)
        inl = np.abs(r) <= band_m
        if np.count_nonzero(inl) < 3:
            break
        n, d = lsq_plane(pts[inl], plane.normal, plane.offset)
        plane = Plane(n, d, int(np.count_nonzero(inl)))
        r = plane.signed_distance(pts[inl])
        sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        new_band = max(min_band_m, 3.0 * sigma)
        if abs(new_band - band_m) < 1e-4:
            break
        band_m = min(band_m, new_band)
    return plane


def below_fraction(plane: Plane, pts: np.ndarray, tol_m: float) -> float:
    return float(np.mean(plane.signed_distance(pts) < -tol_m))


def choose_floor(
    pts: np.ndarray,
    planes: list[Plane],
    up: np.ndarray | None,
    *,
    up_source: str,
    max_tilt_deg: float,
    below_tol_m: float,
    max_below_fraction: float,
    ambiguity_ratio: float,
    viewpoint: np.ndarray | None = None,
    stand_m: float = 0.45,
    min_camera_height_m: float = 0.3,
    camera_up: np.ndarray | None = None,
    max_camera_tilt_deg: float = 70.0,
) -> FloorChoice:
    """The floor among `planes`, or FloorNotFound saying that no floor was found and why.

    `viewpoint` (the sensor's position, when known) must be at least `min_camera_height_m` above
    the floor: a table top is close below a hand-held or robot-mounted camera, a floor is not.
    `camera_up` (the image's up direction of a single camera frame) must be within
    `max_camera_tilt_deg` of an inferred up: a camera looking at a wall does not see it as the
    ground below it.
    """
    if not planes:
        raise FloorNotFound(
            "no floor found: no plane in the cloud (too few points or no flat surface)"
        )
    checks = _Checks(viewpoint, min_camera_height_m, camera_up, max_camera_tilt_deg)
    if up is not None:
        return _choose_with_up(
            pts,
            planes,
            up / np.linalg.norm(up),
            up_source,
            max_tilt_deg,
            below_tol_m,
            max_below_fraction,
            checks,
        )
    return _infer(
        pts,
        planes,
        max_tilt_deg,
        below_tol_m,
        max_below_fraction,
        ambiguity_ratio,
        checks,
        stand_m,
    )


@dataclass(frozen=True)
class _Checks:
    """What the camera tells about a candidate floor (normal oriented up)."""

    viewpoint: np.ndarray | None
    min_height_m: float
    camera_up: np.ndarray | None
    max_tilt_deg: float

    def refusal(self, q: Plane, inferred: bool) -> str | None:
        """Why `q` cannot be the floor, or None."""
        if self.viewpoint is not None:
            h = float(q.signed_distance(np.asarray(self.viewpoint, float)[None])[0])
            if h < 0:
                return f"{q.inliers} pts with the camera {-h:.2f} m below it"
            if h < self.min_height_m:
                return (
                    f"{q.inliers} pts only {h:.2f} m below the camera: a table or a shelf, "
                    f"not a floor (a floor is at least {self.min_height_m:g} m below)"
                )
        if inferred and self.camera_up is not None:
            cu = self.camera_up / np.linalg.norm(self.camera_up)
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(q.normal @ cu)))))
            if tilt > self.max_tilt_deg:
                return (
                    f"{q.inliers} pts facing {tilt:.0f} deg away from the camera's up: a wall, "
                    "not a floor"
                )
        return None


def _choose_with_up(pts, planes, up, up_source, max_tilt_deg, below_tol_m, max_below, checks):
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    rejected = []
    best: tuple[Plane, float] | None = None
    for p in planes:
        q = p if p.normal @ up >= 0 else p.flipped()
        tilt = math.degrees(math.acos(min(1.0, float(q.normal @ up))))
        if q.normal @ up < cos_tilt:
            rejected.append(f"{q.inliers} pts tilted {tilt:.0f} deg")
            continue
        bf = below_fraction(q, pts, below_tol_m)
        if bf > max_below:
            rejected.append(f"{q.inliers} pts with {100 * bf:.0f}% of the cloud below it")
            continue
        why = checks.refusal(q, inferred=False)
        if why is not None:
            rejected.append(why)
            continue
        if best is None or q.inliers > best[0].inliers:
            best = (q, bf)
    if best is None:
        raise FloorNotFound(
            f"no floor found: no plane within {max_tilt_deg:g} deg of up {np.round(up, 3).tolist()} with at most "
            f"{100 * max_below:g}% of the cloud below it; candidates: {'; '.join(rejected)}"
        )
    return FloorChoice(best[0], up, up_source, best[1], len(planes))


def _infer(pts, planes, max_tilt_deg, below_tol_m, max_below, ratio, checks, stand_m):
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    sin_perp = math.sin(math.radians(max_tilt_deg))
    in_plane = np.zeros(len(pts), bool)
    for p in planes:
        in_plane |= np.abs(p.signed_distance(pts)) <= below_tol_m
    loose = pts[~in_plane]
    scored: list[tuple[float, Plane, float]] = []
    refused: list[str] = []
    for p in planes:
        for q in (p, p.flipped()):
            bf = below_fraction(q, pts, below_tol_m)
            if bf > max_below:
                continue
            why = checks.refusal(q, inferred=True)
            if why is not None:
                if not why.startswith(f"{q.inliers} pts with the camera"):
                    refused.append(why)
                continue
            perp = sum(
                o.inliers for o in planes if o is not p and abs(o.normal @ q.normal) < sin_perp
            )
            h = q.signed_distance(loose)
            standing = int(np.count_nonzero((h > below_tol_m) & (h <= stand_m)))
            scored.append((q.inliers + perp + standing, q, bf))
    if not scored:
        if refused:
            raise FloorNotFound("no floor found: " + "; ".join(refused))
        raise FloorNotFound(
            "no floor found: cannot infer up, no plane has the scene on one side of it; "
            "pass --up X,Y,Z"
        )
    scored.sort(key=lambda s: -s[0])
    best = scored[0]
    rival = next((s for s in scored[1:] if s[1].normal @ best[1].normal < cos_tilt), None)
    if rival is not None and best[0] < ratio * rival[0]:
        raise FloorNotFound(
            "no floor found: cannot tell the floor apart, planes with normals "
            f"{np.round(best[1].normal, 2).tolist()} and {np.round(rival[1].normal, 2).tolist()} "
            "both have the scene on one side; pass --up X,Y,Z or store gravity with the scan"
        )
    return FloorChoice(best[1], best[1].normal.copy(), "inferred", best[2], len(planes))


def floor_transform(plane: Plane) -> np.ndarray:
    """4x4 rigid transform taking the plane (normal up) to z = 0 with normal +Z.

    The rotation is the smallest one that turns the normal onto +Z, so the scan's heading is kept.
    """
    n = plane.normal / np.linalg.norm(plane.normal)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(n, z)
    s = float(np.linalg.norm(v))
    c = float(n @ z)
    if s < 1e-12:
        r = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        r = np.eye(3) + k + k @ k * ((1 - c) / s**2)
    t = np.eye(4)
    t[:3, :3] = r
    # a point on the plane, -offset * n, must land at z = 0
    t[2, 3] = plane.offset
    return t
