"""The localiser in the full simulator (every service a real process): global localisation over
seeded random starts, kidnap recovery, tracking during a drive.

Takes ~6 minutes (20 starts on `default` and on `office_loop`, kidnaps and a tracking drive on
each, all in real time, maps from 3 M-point raw scans); run alone with `python -m tests.bench.bench_localiser_sim`.
"""

from __future__ import annotations

import sys

from evaluation.localiser.simeval import SimEvalResult, SimEvalSpec, format_text, run_simeval
from tests.bench.report import record, section

RUNS = [("default", 20), ("office_loop", 20)]
SEED = 0
KIDNAPS = 3


def report(res: SimEvalResult) -> None:
    s = res.summary()
    w, n = res.world, s["starts"]
    p = f"localiser_sim.{w}"
    record(
        f"{p}.global_success",
        100 * s["success_rate"],
        "%",
        f"thesis 20 %; target >= 95 % ({n} starts, seed {SEED}, 1 turn + <= 2 m)",
    )
    record(f"{p}.global_median_converge_s", s["median_converge_s"], "s", "thesis 110-150 s")
    record(f"{p}.global_max_converge_s", s["max_converge_s"], "s", "thesis 110-150 s (median)")
    record(
        f"{p}.global_wrong_converged_trials",
        s["wrong_converged_trials"],
        "trials",
        "target 0 (converged reported at a wrong pose)",
    )
    if res.kidnaps:
        record(
            f"{p}.kidnap_recovered",
            s["kidnap_recovered"],
            f"of {s['kidnaps']}",
            f"target {s['kidnaps']} of {s['kidnaps']}",
        )
        record(f"{p}.kidnap_lost_median_s", s["kidnap_median_lost_s"], "s", "target <= 30 s")
        record(f"{p}.kidnap_recover_max_s", s["kidnap_max_recover_s"], "s", "target <= 30 s")
    tr = res.tracking
    if tr is not None and tr.poses:
        ref = f"target <= 5 cm ({tr.driven_m:.1f} m drive)"
        record(f"{p}.tracking_rms_cm", 100 * tr.rms_m, "cm", ref)
        record(f"{p}.tracking_rms_deg", tr.rms_deg, "deg", "target <= 2 deg")
        record(f"{p}.tracking_max_cm", 100 * tr.max_m, "cm", "global success tolerance 20 cm")
        record(
            f"{p}.tracking_rms_cm_best_lag",
            100 * tr.rms_m_best_lag,
            "cm",
            f"tracking_rms_cm, truth {tr.best_lag_ms:+d} ms off the pose stamps",
        )
    record(f"{p}.wall_s", res.wall_s, "s", "under ~15 min for 20 starts")


def main() -> None:
    for world, starts in RUNS:
        section(f"localiser in the simulator: {world}, {starts} seeded starts, no hint")
        res = run_simeval(
            SimEvalSpec(world=world, starts=starts, seed=SEED, kidnaps=KIDNAPS, log=sys.stderr)
        )
        print(format_text(res), flush=True)
        report(res)


if __name__ == "__main__":
    main()
