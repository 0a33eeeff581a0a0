"""Offline evaluation: replay scan events (with ground truth) through the filter and score it.

Summary figures (log seconds from the first event; scans counted from 0):
- converge_s / converge_scan / converge_m: first scan where the filter reports converged with
  the estimate within tolerance (0.2 m and 5°), and the distance the truth travelled up to it;
  first_converged_s: first time it reports converged at all;
- after convergence (all scans from converge_scan on): rms_pos_m / rms_theta_deg,
  max_pos_m / max_theta_deg, within_frac (share of scans within 0.3 m and 10°);
- false_conf / false_conf_frac: scans (of all) reported converged while more than 0.5 m or
  10° off, and their share of the scans reported converged;
- longest_lost_s / longest_lost_scans: the longest stretch after convergence with the estimate
  out of tolerance or not converged; lost_reported_s: longest stretch the filter said "lost".
With `per_scan` (stamps too coarse to separate scans) every figure in seconds is None.
`evaluate_seeds` runs several filter seeds over one log and aggregates them.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from common.geometry import wrap_angle
from common.gridmap import GridMap
from common.scanlog import ScanEvent
from services.localiser.mcl import Localiser, LocaliserConfig

WITHIN_POS_M, WITHIN_THETA = 0.3, math.radians(10.0)
FALSE_POS_M, FALSE_THETA = 0.5, math.radians(10.0)


@dataclass
class Summary:
    scans: int
    duration_s: float | None
    converge_s: float | None
    converge_scan: int | None
    converge_m: float | None
    first_converged_s: float | None
    rms_pos_m: float | None
    rms_theta_deg: float | None
    max_pos_m: float | None
    max_theta_deg: float | None
    within_frac: float | None
    converged_scans: int
    false_conf: int
    false_conf_frac: float | None
    longest_lost_s: float | None
    longest_lost_scans: int
    lost_reported_s: float | None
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
    """Longest stretch of True flags, measured on `times` (seconds or scan indices)."""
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
    per_scan: bool = False,
) -> Evaluation:
    """Run the filter over `events`; hint = (x, y, theta, std_xy_m, std_theta) or None for
    global localisation; per_scan: the stamps cannot separate scans (series by scan index)."""
    loc = Localiser(grid, cfg, seed)
    if hint is not None:
        loc.set_pose_hint(*hint)
    times: list[float] = []
    errs: list[float | None] = []
    eths: list[float | None] = []
    conv: list[bool] = []
    modes: list[str] = []
    travel: list[float] = []  # truth distance since the previous scan, m
    last_truth: tuple[float, float, float] | None = None
    series: list[dict[str, Any]] = []
    t0: float | None = None
    next_sample = 0.0
    for ev in events:
        t0 = ev.t_s if t0 is None else t0
        t = float(len(times)) if per_scan else ev.t_s - t0
        d = 0.0
        if ev.truth is not None and last_truth is not None:
            d = math.hypot(ev.truth[0] - last_truth[0], ev.truth[1] - last_truth[1])
        travel.append(d)
        last_truth = ev.truth if ev.truth is not None else last_truth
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
                    "scan": len(times) - 1,
                    "t_s": None if per_scan else round(t, 3),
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
    idx = [float(i) for i in range(len(times))]
    ok = [
        c and e is not None and et is not None and e < pos_tol_m and et < theta_tol
        for c, e, et in zip(conv, errs, eths, strict=True)
    ]
    i0 = next((i for i, v in enumerate(ok) if v), None)
    first_conv = next((times[i] for i, c in enumerate(conv) if c), None)
    false = [
        c and e is not None and et is not None and (e > FALSE_POS_M or et > FALSE_THETA)
        for c, e, et in zip(conv, errs, eths, strict=True)
    ]
    n_conv = sum(conv)
    rms_p = rms_t = max_p = max_t = within = None
    longest = longest_n = 0.0
    conv_m = None
    if i0 is not None:
        pe = np.array([v for v in errs[i0:] if v is not None])
        te = np.array([v for v in eths[i0:] if v is not None])
        rms_p = float(np.sqrt(np.mean(pe**2)))
        rms_t = float(math.degrees(np.sqrt(np.mean(te**2))))
        max_p, max_t = float(pe.max()), float(math.degrees(te.max()))
        within = float(np.mean((pe <= WITHIN_POS_M) & (te <= WITHIN_THETA)))
        longest = _longest([not v for v in ok[i0:]], times[i0:])
        longest_n = _longest([not v for v in ok[i0:]], idx[i0:])
        conv_m = float(sum(travel[1 : i0 + 1]))

    def s_(v: float | None) -> float | None:  # seconds mean nothing on coarse stamps
        return None if per_scan else v

    summary = Summary(
        scans=len(times),
        duration_s=s_(times[-1]),
        converge_s=s_(None if i0 is None else times[i0]),
        converge_scan=i0,
        converge_m=conv_m,
        first_converged_s=s_(first_conv),
        rms_pos_m=rms_p,
        rms_theta_deg=rms_t,
        max_pos_m=max_p,
        max_theta_deg=max_t,
        within_frac=within,
        converged_scans=n_conv,
        false_conf=sum(false),
        false_conf_frac=sum(false) / n_conv if n_conv else None,
        longest_lost_s=s_(longest),
        longest_lost_scans=int(longest_n),
        lost_reported_s=s_(_longest([m == "lost" for m in modes], times)),
        final_err_m=errs[-1],
        final_err_deg=None if eths[-1] is None else math.degrees(eths[-1]),  # type: ignore[arg-type]
        final_mode=modes[-1],
    )
    return Evaluation(summary, series)


def evaluate_seeds(
    grid: GridMap,
    events: list[ScanEvent],
    cfg: LocaliserConfig | None = None,
    seeds: Iterable[int] = range(5),
    hint: tuple[float, float, float, float, float] | None = None,
    per_scan: bool = False,
) -> dict[str, Any]:
    """The filter over one log once per seed: {"seeds": [summary...], "aggregate": {...}}.

    aggregate: success (runs that converged within tolerance) of runs; median / max converge
    time, scan and distance of those; worst rms / max errors and lowest within_frac over them;
    false_conf summed over every run and the worst false_conf_frac."""
    runs = [
        {
            "seed": k,
            **asdict(evaluate(grid, events, cfg, seed=k, hint=hint, per_scan=per_scan).summary),
        }
        for k in seeds
    ]
    ok = [r for r in runs if r["converge_scan"] is not None]

    def pick(key: str, how: Callable[[list[float]], float]) -> float | None:
        vals = [r[key] for r in ok if r[key] is not None]
        return how(vals) if vals else None

    agg = {
        "runs": len(runs),
        "success": len(ok),
        "median_converge_s": pick("converge_s", statistics.median),
        "max_converge_s": pick("converge_s", max),
        "median_converge_scan": pick("converge_scan", statistics.median),
        "max_converge_scan": pick("converge_scan", max),
        "median_converge_m": pick("converge_m", statistics.median),
        "max_converge_m": pick("converge_m", max),
        "worst_rms_pos_m": pick("rms_pos_m", max),
        "worst_rms_theta_deg": pick("rms_theta_deg", max),
        "max_pos_m": pick("max_pos_m", max),
        "max_theta_deg": pick("max_theta_deg", max),
        "min_within_frac": pick("within_frac", min),
        "mean_within_frac": pick("within_frac", statistics.fmean),
        "false_conf": sum(r["false_conf"] for r in runs),
        "worst_false_conf_frac": max(
            (r["false_conf_frac"] for r in runs if r["false_conf_frac"] is not None), default=None
        ),
    }
    return {"seeds": runs, "aggregate": agg}


def format_text(ev: Evaluation) -> str:
    lines = [
        f"{'t_s':>8} {'scan':>6} {'err_m':>8} {'err_deg':>8} {'mode':<9} {'conv':<5} {'parts':>6}"
    ]
    for s in ev.series:
        em = "-" if s["err_m"] is None else f"{s['err_m']:.3f}"
        ed = "-" if s["err_deg"] is None else f"{s['err_deg']:.2f}"
        ts = "-" if s["t_s"] is None else f"{s['t_s']:.1f}"
        lines.append(
            f"{ts:>8} {s['scan']:>6} {em:>8} {ed:>8} {s['mode']:<9} {s['converged']!s:<5} {s['particles']:>6}"
        )
    lines.append("")
    for k, v in asdict(ev.summary).items():
        lines.append(f"{k:<18} {'-' if v is None else (f'{v:.4g}' if isinstance(v, float) else v)}")
    return "\n".join(lines)


def format_seeds(res: dict[str, Any]) -> str:
    """One line per seed and the aggregate, for `evaluate --seeds N`."""
    keys = (
        "converge_s",
        "converge_scan",
        "converge_m",
        "rms_pos_m",
        "max_pos_m",
        "rms_theta_deg",
        "max_theta_deg",
        "within_frac",
        "false_conf",
        "final_mode",
    )

    def f(v: Any) -> str:
        return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))

    lines = ["seed " + " ".join(f"{k:>13}" for k in keys)]
    for r in res["seeds"]:
        lines.append(f"{r['seed']:>4} " + " ".join(f"{f(r[key]):>13}" for key in keys))
    lines.append("")
    for k, v in res["aggregate"].items():
        lines.append(f"{k:<22} {f(v)}")
    return "\n".join(lines)
