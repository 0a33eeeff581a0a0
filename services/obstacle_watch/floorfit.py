"""The floor as this frame sees it: a robust plane fit on the pixels near the calibrated floor.

A camera mount is never calibrated exactly (a 1 deg pitch error lifts the floor 7 cm at 4 m),
so the watch refits z_f = a x + b y + c (robot frame, m) on frames that show enough floor,
and measures the band from that plane; with too little floor it keeps the calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .points import CameraGeometry, Floor, projector_for

CALIBRATED: Floor = (0.0, 0.0, 0.0)
NEAR_SIGMA_M = 0.002  # depth noise floor of a near point (m)
NOISE_PER_M2 = 0.0015  # and its growth with range: sigma = 1.5 mm x z^2 (Khoshelham 2012)


@dataclass(frozen=True)
class FloorFit:
    plane: Floor  # (a, b, c): floor height z_f = a x + b y + c in the robot frame, m
    residual_m: float  # robust std of the floor about the plane, at the nearest points' noise
    points: int  # floor points the plane rests on
    ok: bool  # False: too little floor or an implausible plane; `plane` is the calibration
    reason: str = ""

    @property
    def tilt_deg(self) -> float:
        return math.degrees(math.atan(math.hypot(self.plane[0], self.plane[1])))


def fit_floor(
    depth_mm: np.ndarray,
    g: CameraGeometry,
    search_m: float = 0.10,
    max_range_m: float = 4.5,
    stride: int = 8,
    min_fraction: float = 0.05,
    max_tilt_deg: float = 3.0,
    max_offset_m: float = 0.06,
    min_depth_m: float = 0.5,
    calibrated: Floor = CALIBRATED,
) -> FloorFit:
    """Fit the floor on every `stride`-th pixel within +-`search_m` of the calibrated floor and
    `max_range_m` ahead; refused (calibration kept) when fewer than `min_fraction` of the
    sampled pixels are floor, the floor spans less than `min_depth_m` ahead (10-90 %), or the
    plane is more than `max_tilt_deg` / `max_offset_m` off. `calibrated` is the floor the mount
    implies (z = 0, or a sideways slope for a rolled camera); a refusal returns it."""
    fit = _fit_above(
        depth_mm,
        g,
        search_m,
        max_range_m,
        stride,
        min_fraction,
        max_tilt_deg,
        max_offset_m,
        min_depth_m,
        calibrated,
    )
    if fit.ok:  # heights were measured above the calibrated floor: add it back
        plane = tuple(float(p + q) for p, q in zip(fit.plane, calibrated, strict=True))
        return FloorFit(plane, fit.residual_m, fit.points, True)  # type: ignore[arg-type]
    return FloorFit(calibrated, fit.residual_m, fit.points, False, fit.reason)


def _fit_above(
    depth_mm: np.ndarray,
    g: CameraGeometry,
    search_m: float,
    max_range_m: float,
    stride: int,
    min_fraction: float,
    max_tilt_deg: float,
    max_offset_m: float,
    min_depth_m: float,
    calibrated: Floor,
) -> FloorFit:
    """`fit_floor` in heights above the calibrated floor: the plane is its offset from it."""
    proj = projector_for(g, -search_m, search_m, stride, calibrated)
    pts = proj.points(depth_mm)
    pts = pts[pts[:, 0] <= max_range_m].astype(np.float64)
    need = max(50, int(min_fraction * proj.pixels))
    if len(pts) < need:
        return FloorFit(CALIBRATED, 0.0, len(pts), False, f"{len(pts)} floor points < {need}")
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    deep = 2.56 * float(x.std())  # the 10-90 % span of a normal spread (percentiles cost ms)
    if deep < min_depth_m:  # e.g. the foot of a wall: no slope ahead can be measured
        return FloorFit(CALIBRATED, 0.0, len(pts), False, f"floor seen over {deep:.2f} m only")
    # a sideways slope needs floor seen across the view; else only pitch and height are fitted
    wide = 2.56 * float(y.std()) >= 0.3
    cols = [x, y, np.ones_like(x)] if wide else [x, np.ones_like(x)]
    design = np.stack(cols, axis=1)
    # depth noise grows with range squared: weigh each point by 1 / its variance, so the
    # far floor (noisy, quantised) cannot tilt the plane fitted to the near floor
    rng_m = np.hypot(x, y)
    w = 1.0 / (NEAR_SIGMA_M**2 + (NOISE_PER_M2 * rng_m**2) ** 2)
    keep = np.ones(len(z), dtype=bool)
    coef = np.zeros(design.shape[1])
    sigma = search_m
    for _ in range(3):  # least squares, then again on the points near it (objects' feet out)
        if keep.sum() < need:
            return FloorFit(CALIBRATED, 0.0, int(keep.sum()), False, "too few floor inliers")
        dk, wk = design[keep], w[keep]
        try:
            coef = np.linalg.solve(dk.T @ (dk * wk[:, None]), dk.T @ (wk * z[keep]))  # 3 x 3
        except np.linalg.LinAlgError:
            return FloorFit(CALIBRATED, 0.0, int(keep.sum()), False, "degenerate floor points")
        res = z - design @ coef
        scale = np.sqrt(w / w.max())  # residuals in units of the nearest points' noise
        sigma = 1.4826 * float(np.median(np.abs(res[keep] * scale[keep])))
        keep = np.abs(res) * scale <= max(3.0 * sigma, 0.005)
    a, b, c = (coef[0], coef[1], coef[2]) if wide else (coef[0], 0.0, coef[1])
    plane = (float(a), float(b), float(c))
    fit = FloorFit(plane, sigma, int(keep.sum()), True)
    if sigma > search_m / 3:
        return FloorFit(CALIBRATED, sigma, fit.points, False, f"no plane: residual {sigma:.3f} m")
    if fit.tilt_deg > max_tilt_deg or abs(c) > max_offset_m:
        why = f"floor fit {fit.tilt_deg:.1f} deg, {c * 100:.1f} cm off the calibration"
        return FloorFit(CALIBRATED, sigma, fit.points, False, why)
    return fit


def deviation_m(p: Floor, q: Floor, range_m: float) -> float:
    """The largest height difference of two floor planes within `range_m` ahead and
    `range_m` / 2 to each side (the depth camera's view)."""
    return abs(p[2] - q[2]) + abs(p[0] - q[0]) * range_m + abs(p[1] - q[1]) * range_m / 2
