"""Offline evaluation: replay scan events (with ground truth) through the filter and score it.

Summary figures (simulated / log seconds from the first event):
- converge_s: first time the filter reports converged with the estimate within tolerance
  (0.2 m and 5°); first_converged_s: first time it reports converged at all;
- rms_pos_m / rms_theta_deg: over all scans from converge_s on;
- longest_lost_s: the longest stretch after converge_s during which the estimate was out of
  tolerance or not converged; lost_reported_s: longest stretch the filter said "lost".
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from common.gridmap import GridMap
from services.localiser.logs import ScanEvent
from services.localiser.mcl import Localiser, LocaliserConfig
from services.localiser.motion import wrap_angle


@dataclass
class Summary:
    scans: int
    duration_s: float
    converge_s: float | None
    first_converged_s: float | None
    rms_pos_m: float | None
    rms_theta_deg: float | None
    longest_lost_s: float
    lost_reported_s: float
    final_err_m: float | None
    final_err_deg: float | None
    final_mode: str


@dataclass
class Evaluation:
    summary: Summary
    series: list[dict[str, Any]] = field(default_factory=list)  # sampled error over time

    def to_json(self) -> dict[str, Any]:
        return {"summary": asdict(self.summary), "series": self.series}


def _longest(flags: list[bool], times: list[float]) -> float:
    best = 0.0
    start: float | None = None
    for f, t in zip(flags, times, strict=True):
        if f and start is None:
            start = t
        elif not f and start is not None:
            best = max(best, t - start)
            start = None
    if start is not None:
        best = max(best, times[-1] - start)
    return best


def evaluate(
    grid: GridMap,
    events: Iterable[ScanEvent],
    cfg: LocaliserConfig | None = None,
    seed: int = 0,
    hint: tuple[float, float, float, float, float] | None = None,
    sample_every_s: float = 1.0,
    pos_tol_m: float = 0.2,
    theta_tol: float = math.radians(5.0),
) -> Evaluation:
    """Run the filter over `events`; hint = (x, y, theta, std_xy_m, std_theta) or None for
    global localisation."""
    loc = Localiser(grid, cfg, seed)
    if hint is not None:
        loc.set_pose_hint(*hint)
    times: list[float] = []
    errs: list[float | None] = []
    eths: list[float | None] = []
    conv: list[bool] = []
    modes: list[str] = []
    series: list[dict[str, Any]] = []
    t0: float | None = None
    next_sample = 0.0
    for ev in events:
        t0 = ev.t_s if t0 is None else t0
        t = ev.t_s - t0
        est = loc.on_scan(ev.scan, ev.odom)
        e = et = None
        if ev.truth is not None:
            e = math.hypot(est["x"] - ev.truth[0], est["y"] - ev.truth[1])
            et = abs(float(wrap_angle(est["theta"] - ev.truth[2])))
        times.append(t)
        errs.append(e)
        eths.append(et)
        conv.append(bool(est["converged"]))
        modes.append(est["mode"])
        if t >= next_sample:
            series.append(
                {
                    "t_s": round(t, 3),
                    "err_m": None if e is None else round(e, 4),
                    "err_deg": None if et is None else round(math.degrees(et), 3),
                    "mode": est["mode"],
                    "converged": bool(est["converged"]),
                    "particles": est["particles"],
                    "confidence": round(est["confidence"], 3),
                }
            )
            next_sample = t + sample_every_s
    if not times:
        raise ValueError("evaluate: the log holds no scan")
    ok = [
        c and e is not None and et is not None and e < pos_tol_m and et < theta_tol
        for c, e, et in zip(conv, errs, eths, strict=True)
    ]
    i0 = next((i for i, v in enumerate(ok) if v), None)
    first_conv = next((times[i] for i, c in enumerate(conv) if c), None)
    rms_p = rms_t = None
    longest = 0.0
    if i0 is not None:
        pe = np.array([v for v in errs[i0:] if v is not None])
        te = np.array([v for v in eths[i0:] if v is not None])
        rms_p = float(np.sqrt(np.mean(pe**2)))
        rms_t = float(math.degrees(np.sqrt(np.mean(te**2))))
        longest = _longest([not v for v in ok[i0:]], times[i0:])
    summary = Summary(
        scans=len(times),
        duration_s=times[-1],
        converge_s=None if i0 is None else times[i0],
        first_converged_s=first_conv,
        rms_pos_m=rms_p,
        rms_theta_deg=rms_t,
        longest_lost_s=longest,
        lost_reported_s=_longest([m == "lost" for m in modes], times),
        final_err_m=errs[-1],
        final_err_deg=None if eths[-1] is None else math.degrees(eths[-1]),  # type: ignore[arg-type]
        final_mode=modes[-1],
    )
    return Evaluation(summary, series)


def format_text(ev: Evaluation) -> str:
    lines = [f"{'t_s':>8} {'err_m':>8} {'err_deg':>8} {'mode':<9} {'conv':<5} {'parts':>6}"]
    for s in ev.series:
        em = "-" if s["err_m"] is None else f"{s['err_m']:.3f}"
        ed = "-" if s["err_deg"] is None else f"{s['err_deg']:.2f}"
        lines.append(
            f"{s['t_s']:>8.1f} {em:>8} {ed:>8} {s['mode']:<9} {s['converged']!s:<5} {s['particles']:>6}"
        )
    lines.append("")
    for k, v in asdict(ev.summary).items():
        lines.append(f"{k:<18} {'-' if v is None else (f'{v:.4g}' if isinstance(v, float) else v)}")
    return "\n".join(lines)
