"""Correlative scan matching against a likelihood field.

Poses are (x m, y m, theta rad). `Field` is a smoothed hit score of a point set on a grid
(1 at a point, exp(-d^2 / 2 sigma^2) at distance d), with a max-pooled copy over blocks of
`coarse_cells` cells: the coarse score of an offset bounds the fine score of every offset in the
block it starts, so a coarse pass over the window picks a few blocks and only those are searched
cell by cell (the two-level form of Olson's / Cartographer's branch-and-bound). Scores are
weighted by a Gaussian of the offset from the prior. The answer is the best cell and angle
step (5 cm, 0.5 degrees by default), with `Window.subcell` moved to the vertex of a parabola
through the weighted scores either side in x, y and heading where they curve down clearly (a
flat direction keeps the grid's answer). With `Window.min_curvature_ratio`, the correction is
kept only along the directions the scan pins down (`observable`): a corridor's length stays
with the prior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from common.geometry import wrap_angle

Pose = tuple[float, float, float]
PEAK_MIN_CURVATURE = 1e-3  # score units per step^2


@dataclass(frozen=True)
class Window:
    """Search window around a prior pose: +-xy_m in x and y, +-theta_rad in heading.

    Scores are weighted by a Gaussian of the offset from the prior (sd `prior_sd_xy_m`,
    `prior_sd_theta_rad`): where the scan cannot tell offsets apart (a corridor's length) the
    prior wins instead of whichever offset comes first."""

    xy_m: float
    theta_rad: float
    theta_step_rad: float
    prior_sd_xy_m: float = math.inf
    prior_sd_theta_rad: float = math.inf
    subcell: bool = False  # parabolic interpolation of the score peak
    # the correction is kept only along the directions the scan pins down: where the score's
    # curvature in x, y is below this share of its sharpest direction's (a corridor's length
    # seen by a narrow scan), the prior's position stays (`observable`); 0: keep all of it
    min_curvature_ratio: float = 0.0


@dataclass
class Match:
    pose: Pose
    score: float  # mean field value of the scan points at the pose, 0..1


class Field:
    """Likelihood field of world points (N x 2, m) on cells of `resolution_m`."""

    def __init__(
        self,
        points: np.ndarray,
        resolution_m: float = 0.05,
        sigma_m: float = 0.05,
        margin_m: float = 1.0,
        coarse_cells: int = 4,
        outlines: list[np.ndarray] | None = None,
        max_gap_m: float = 0.5,
    ) -> None:
        """`outlines`: scans as world points in beam order; neighbours closer than `max_gap_m`
        are joined by a segment, so a wall scores along its length, not only at the points a
        scan happened to hit (scans seen from one robot-fixed angle pattern would otherwise
        pull every match back onto the previous scan)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] == 0:
            raise ValueError("a field needs at least one point")
        self.res = resolution_m
        self.k = coarse_cells
        lo = pts.min(axis=0) - margin_m
        hi = pts.max(axis=0) + margin_m
        self.origin = lo
        w, h = (np.ceil((hi - lo) / resolution_m).astype(int) + 2).tolist()
        self.shape = (h, w)
        ij = np.floor((pts - lo) / resolution_m).astype(np.int64)
        img = np.full((h, w), 255, np.uint8)
        img[ij[:, 1], ij[:, 0]] = 0
        for line in outlines or []:
            _draw_outline(img, (line - lo) / resolution_m, max_gap_m / resolution_m)
        dist = cv2.distanceTransform(img, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * resolution_m
        score = np.exp(-(dist**2) / (2 * sigma_m**2)).astype(np.float32)
        _zero_border(score)
        # coarse[y, x] = max of score[y:y+k, x:x+k]: dilate with the anchor at the kernel's corner
        coarse = cv2.dilate(score, np.ones((self.k, self.k), np.uint8), anchor=(0, 0))
        _zero_border(coarse)
        self.fine_flat = score.ravel()
        self.coarse_flat = coarse.ravel()
        self.score = score

    def cells(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer cell indices (ix, iy) of world points (..., 2)."""
        c = np.floor((world - self.origin) / self.res).astype(np.int64)
        return c[..., 0], c[..., 1]


def _draw_outline(img: np.ndarray, cells: np.ndarray, max_gap_cells: float) -> None:
    if len(cells) < 2:
        return
    gap = np.hypot(*np.diff(cells, axis=0).T)
    ends = np.nonzero(gap > max_gap_cells)[0] + 1
    runs = [r for r in np.split(np.floor(cells).astype(np.int32), ends) if len(r) >= 2]
    if runs:
        cv2.polylines(img, [r.reshape(-1, 1, 2) for r in runs], False, 0, 1)


def _zero_border(a: np.ndarray) -> None:
    a[0, :] = a[-1, :] = 0
    a[:, 0] = a[:, -1] = 0


def transform(points: np.ndarray, pose: Pose) -> np.ndarray:
    """Robot-frame points (N x 2) into the frame `pose` is given in."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    p = np.asarray(points, dtype=np.float64)
    return np.column_stack(
        [pose[0] + c * p[:, 0] - s * p[:, 1], pose[1] + s * p[:, 0] + c * p[:, 1]]
    )


def score_at(field: Field, points: np.ndarray, pose: Pose) -> float:
    ix, iy = field.cells(transform(points, pose))
    h, w = field.shape
    ix, iy = np.clip(ix, 0, w - 1), np.clip(iy, 0, h - 1)
    return float(field.fine_flat[iy * w + ix].mean())


def match(
    field: Field,
    points: np.ndarray,
    prior: Pose,
    window: Window,
    candidates: int = 6,
) -> Match:
    """Best pose of robot-frame `points` (N x 2) in `field` within `window` of `prior`."""
    pts = np.asarray(points, dtype=np.float64)
    h, w = field.shape
    k = field.k
    n_xy = math.ceil(window.xy_m / field.res)
    n_th = max(0, math.floor(window.theta_rad / window.theta_step_rad))
    dth = np.arange(-n_th, n_th + 1) * window.theta_step_rad
    ths = prior[2] + dth
    c, s = np.cos(ths)[:, None], np.sin(ths)[:, None]
    wx = prior[0] + c * pts[None, :, 0] - s * pts[None, :, 1]  # [T, N]
    wy = prior[1] + s * pts[None, :, 0] + c * pts[None, :, 1]
    bx = np.floor((wx - field.origin[0]) / field.res).astype(np.int64) - n_xy
    by = np.floor((wy - field.origin[1]) / field.res).astype(np.int64) - n_xy
    span = 2 * n_xy + 1
    starts = np.arange(0, span, k)  # first fine offset of each coarse block
    # prior weights; a coarse block takes the weight of its offset nearest the prior (a bound)
    near = np.maximum(0, np.maximum(starts - n_xy, n_xy - (starts + k - 1))) * field.res
    w_th = np.exp(-0.5 * (dth / window.prior_sd_theta_rad) ** 2)
    w_b = np.exp(-0.5 * (near / window.prior_sd_xy_m) ** 2)
    coarse = _lookup(field.coarse_flat, w, h, bx, by, starts, starts)  # [T, B, B]
    coarse *= w_th[:, None, None] * w_b[None, :, None] * w_b[None, None, :]
    order = np.argsort(coarse.ravel())[::-1][:candidates]
    best = (-1.0, 0, 0, 0)
    fine_off = np.arange(k)
    for flat in order:
        t, j, i = np.unravel_index(flat, coarse.shape)
        if coarse[t, j, i] <= best[0]:
            break  # bound: no remaining block can beat the best cell found
        offs_x = starts[i] + fine_off
        offs_y = starts[j] + fine_off
        offs_x, offs_y = offs_x[offs_x < span], offs_y[offs_y < span]
        sc = _lookup(field.fine_flat, w, h, bx[t : t + 1], by[t : t + 1], offs_y, offs_x)[0]
        d2 = ((offs_y[:, None] - n_xy) ** 2 + (offs_x[None, :] - n_xy) ** 2) * field.res**2
        sc = sc * w_th[t] * np.exp(-0.5 * d2 / window.prior_sd_xy_m**2)
        jj, ii = np.unravel_index(int(np.argmax(sc)), sc.shape)
        if sc[jj, ii] > best[0]:
            best = (float(sc[jj, ii]), int(t), int(offs_y[jj]), int(offs_x[ii]))
    s0, t, oy, ox = best

    def weighted(tt: int, yy: int, xx: int) -> float:
        if not (0 <= tt < len(ths) and 0 <= yy < span and 0 <= xx < span):
            return -1.0
        v = _lookup(
            field.fine_flat, w, h, bx[tt : tt + 1], by[tt : tt + 1], np.array([yy]), np.array([xx])
        )
        d2 = ((yy - n_xy) ** 2 + (xx - n_xy) ** 2) * field.res**2
        return float(v[0, 0, 0]) * float(w_th[tt]) * math.exp(-0.5 * d2 / window.prior_sd_xy_m**2)

    fx = fy = ft = 0.0
    if window.subcell:
        fx = _peak(weighted(t, oy, ox - 1), s0, weighted(t, oy, ox + 1))
        fy = _peak(weighted(t, oy - 1, ox), s0, weighted(t, oy + 1, ox))
        ft = _peak(weighted(t - 1, oy, ox), s0, weighted(t + 1, oy, ox))
    pose = (
        prior[0] + (ox + fx - n_xy) * field.res,
        prior[1] + (oy + fy - n_xy) * field.res,
        float(wrap_angle(float(ths[t]) + ft * window.theta_step_rad)),
    )
    if window.min_curvature_ratio > 0:
        pose = observable(field, pts, prior, pose, window.min_curvature_ratio)
    return Match(pose, score_at(field, pts, pose))  # unweighted: comparable across windows


def observable(field: Field, points: np.ndarray, prior: Pose, pose: Pose, ratio: float) -> Pose:
    """`pose` with its correction from `prior` in x, y kept only along the directions where the
    score curves down at least `ratio` times as sharply as in its sharpest one (finite
    differences one cell either side). A scan that sees only a corridor's side walls cannot tell
    where along the corridor it is: the score is flat that way, and the best cell along it is
    noise, which a match would otherwise add to the pose every scan."""
    h = field.res
    x, y, th = pose

    def s(dx: float, dy: float) -> float:
        return score_at(field, points, (x + dx, y + dy, th))

    s0 = s(0.0, 0.0)
    hxx = (s(h, 0.0) - 2 * s0 + s(-h, 0.0)) / h**2
    hyy = (s(0.0, h) - 2 * s0 + s(0.0, -h)) / h**2
    hxy = (s(h, h) - s(h, -h) - s(-h, h) + s(-h, -h)) / (4 * h**2)
    curv, axes = np.linalg.eigh(-np.array([[hxx, hxy], [hxy, hyy]]))
    if curv[1] <= 0:  # no direction curves down: nothing is pinned
        return (prior[0], prior[1], th)
    pinned = axes[:, curv >= ratio * curv[1]]  # the directions the scan pins down
    kept = pinned @ (pinned.T @ np.array([x - prior[0], y - prior[1]]))
    return (prior[0] + float(kept[0]), prior[1] + float(kept[1]), th)


def _peak(before: float, at: float, after: float) -> float:
    """Offset (steps, within +-0.5) of the vertex of the parabola through three samples; 0 where
    they do not curve down clearly (a flat direction keeps the grid's answer)."""
    den = before - 2.0 * at + after
    if before < 0 or after < 0 or den > -PEAK_MIN_CURVATURE:
        return 0.0
    return float(np.clip(0.5 * (before - after) / den, -0.5, 0.5))


def _lookup(
    flat: np.ndarray,
    w: int,
    h: int,
    bx: np.ndarray,
    by: np.ndarray,
    offs_y: np.ndarray,
    offs_x: np.ndarray,
) -> np.ndarray:
    """Mean of `flat` over the points for each angle and (offs_y, offs_x): [T, Y, X]."""
    ix = np.clip(bx[:, :, None] + offs_x[None, None, :], 0, w - 1)  # [T, N, X]
    iy = np.clip(by[:, :, None] + offs_y[None, None, :], 0, h - 1)  # [T, N, Y]
    vals = flat[iy[:, :, :, None] * w + ix[:, :, None, :]]  # [T, N, Y, X]
    return vals.mean(axis=1)


def se2_matrix(pose: Pose) -> np.ndarray:
    """4x4 planar transform of a pose (rotation about z, translation in x, y)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[0, 3], m[1, 3] = pose[0], pose[1]
    return m


def se2_from_matrix(m: np.ndarray) -> Pose:
    """The planar part of a 4x4 transform (roll, pitch and z dropped)."""
    return (float(m[0, 3]), float(m[1, 3]), math.atan2(float(m[1, 0]), float(m[0, 0])))
