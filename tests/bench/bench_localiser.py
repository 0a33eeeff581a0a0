"""Localiser benchmark: update time per frame, global localisation, tracking, kidnapping and the
thesis' 6-heading filter.

Run: .venv/bin/python -m tests.bench.bench_localiser   (about 1.5 minutes on 2 cores, plus about
4 minutes for the Freiburg 079 CARMEN log when ../shared/data/carmen_fr079 is present)
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from common import config
from common.carmen import read_carmen_log
from common.geometry import wrap_angle
from common.gridmap import GridMap, load_map_server
from common.paths import ROOT
from evaluation.localiser.evaluate import evaluate_seeds
from evaluation.localiser.raysim import KINECT_LASER, SimRobot, simulate_scan
from evaluation.localiser.scenarios import global_trial, random_start, route_trial
from evaluation.localiser.synthmap import ROUTE, rooms_and_corridor
from evaluation.localiser.thesis_filter import ThesisConfig, run_thesis_localisation
from services.localiser.beams import beams_from_scan
from services.localiser.estimate import pose_stats
from services.localiser.main import LocaliserServiceConfig
from services.localiser.mcl import Localiser
from services.localiser.motion import sample_motion
from services.localiser.sampling import (
    KldConfig,
    kld_count,
    low_variance_indices,
    normalise_log,
)
from services.localiser.scanfit import propose
from tests.bench.report import record, section
from tests.support import DATA

WILLOW = DATA / "willow_office" / "willow-2010-02-18-0.10.yaml"
FR079 = ROOT.parent / "shared" / "data" / "carmen_fr079"  # GPL: used in place, never copied
CARMEN_MAX_RANGE_M = 8.0
CARMEN_PARAMS = ROOT / "deploy" / "localiser" / "carmen.yaml"  # the CARMEN robot's filter


def bench_update(grid: GridMap, name: str) -> None:
    """One filter frame at a fixed particle count: motion, likelihood field over 30 beams,
    weights, KLD count + low-variance resampling, estimate."""
    loc = Localiser(grid, seed=0)
    rng = np.random.default_rng(0)
    start = random_start(grid, rng)
    scan = simulate_scan(grid, start, KINECT_LASER, rng)
    beams = beams_from_scan(scan, loc.cfg.max_beams)
    for n in (500, 2_000, 20_000):
        p = np.empty((n, 3))
        p[:, 0] = rng.normal(start[0], 0.3, n)
        p[:, 1] = rng.normal(start[1], 0.3, n)
        p[:, 2] = rng.normal(start[2], 0.2, n)
        kld = KldConfig(min_particles=n, max_particles=n)
        times = []
        for _ in range(30):
            t0 = time.perf_counter()
            sample_motion(p, (0.01, 0.03, 0.0), loc.cfg.noise, rng)
            ll = loc.field.scan_log_likelihood(p, beams.bx, beams.by)
            w = normalise_log(0.5 * ll)
            m = kld_count(p, w, kld, rng)
            p = p[low_variance_indices(w, m, rng)]
            pose_stats(p, np.full(m, 1.0 / m))
            times.append(time.perf_counter() - t0)
        ref = "target <= 20 ms" if n == 2_000 else "target <= 20 ms at 2000 particles"
        record(f"localiser.{name}.update_ms.{n}", 1e3 * statistics.median(times), "ms", ref)


def bench_search(grid: GridMap, name: str) -> None:
    loc = Localiser(grid, seed=1)
    rng = np.random.default_rng(1)
    rx = rng.uniform(-3, 3, 72)
    ry = rng.uniform(-3, 3, 72)
    t0 = time.perf_counter()
    propose(loc.coarse, loc.field, loc.navigable, rx, ry, 5_000, rng)
    record(
        f"localiser.{name}.scanfit_search_ms",
        1e3 * (time.perf_counter() - t0),
        "ms",
        "once per global start / recovery",
    )


def bench_global(grid: GridMap, name: str, starts: int = 20) -> None:
    ok = 0
    times: list[float] = []
    false_conv = 0
    for seed in range(starts):
        r = global_trial(grid, 1_000 + seed)
        ok += r.success
        false_conv += r.false_converged
        if r.success and r.converge_s is not None:
            times.append(r.converge_s)
    record(
        f"localiser.{name}.global_success_pct",
        100.0 * ok / starts,
        "%",
        f"thesis 20 %; target >= 95 % over {starts} starts, one turn + <= 2 m, 57° FOV",
    )
    record(
        f"localiser.{name}.global_median_converge_s",
        statistics.median(times) if times else math.nan,
        "s",
        "thesis 110-150 s",
    )
    record(
        f"localiser.{name}.global_false_converged_runs",
        float(false_conv),
        "runs",
        "reported converged while > 0.2 m / 5° off at some step",
    )


def bench_tracking_and_kidnap(grid: GridMap) -> None:
    s = route_trial(grid, ROUTE, seed=3, slip=0.02)
    e = np.array([x.err_m for x in s])
    th = np.array([x.err_theta for x in s])
    record(
        "localiser.synth.tracking_rms_cm",
        100 * math.sqrt(np.mean(e**2)),
        "cm",
        f"target <= 5 cm, {s[-1].t_s:.0f} s drive, 2 % wheel slip",
    )
    record(
        "localiser.synth.tracking_rms_deg",
        math.degrees(math.sqrt(np.mean(th**2))),
        "deg",
        "target <= 2°",
    )
    worst = 0.0
    for k in range(4):
        target = random_start(grid, np.random.default_rng(50 + k))
        s = route_trial(grid, ROUTE, seed=60 + k, kidnap_at_s=20.0, kidnap_to=target)
        lost = next((x.t_s for x in s if x.t_s >= 20.0 and x.estimate["mode"] == "lost"), None)
        back = next(
            (
                x.t_s
                for x in s
                if lost is not None and x.t_s > lost and x.estimate["converged"] and x.correct
            ),
            math.inf,
        )
        worst = max(worst, back - 20.0)
    record("localiser.synth.kidnap_relocalise_worst_s", worst, "s", "target <= 30 s (4 kidnaps)")


def bench_thesis_filter(grid: GridMap, starts: int = 10) -> None:
    ok = 0
    times = []
    for seed in range(starts):
        rng = np.random.default_rng(seed)
        start = random_start(grid, rng)
        zone = (start[0] - 1.0, start[1] - 1.0, start[0] + 1.0, start[1] + 1.0)
        robot = SimRobot(grid, start.copy(), rng)
        r = run_thesis_localisation(grid, robot, ThesisConfig(zone=zone), seed)
        err = math.hypot(r.x - robot.pose[0], r.y - robot.pose[1])
        eth = abs(wrap_angle(r.theta - robot.pose[2]))
        if r.accepted and err < 0.2 and eth < math.radians(5):
            ok += 1
            times.append(robot.time_s)
    record(
        "localiser.synth.thesis_filter_success_pct",
        100.0 * ok / starts,
        "%",
        "thesis 20 % (real robot); here raysim, 2 m x 2 m start zone",
    )
    record(
        "localiser.synth.thesis_filter_median_s",
        statistics.median(times) if times else math.nan,
        "s",
        "thesis 110-150 s",
    )


def bench_carmen(folder: Path, name: str, seeds: int = 5) -> None:
    """Global localisation + tracking on a real CARMEN log: motion from the raw ODOM lines,
    the corrected FLASER poses as truth, `seeds` filter seeds; the filter of the CARMEN robot
    profile (CARMEN_PARAMS: the service's filter with that robot's odometry noise, 8 m)."""
    logs = sorted(folder.glob("*.log.gz")) + sorted(folder.glob("*.log"))
    maps = sorted(folder.glob("*.yaml"))
    if not logs or not maps:
        print(f"  skipped: no CARMEN log and map in {folder}", flush=True)
        return
    cfg = config.load(LocaliserServiceConfig, "localiser", CARMEN_PARAMS, {}).filter
    cfg = replace(cfg, max_range_m=CARMEN_MAX_RANGE_M)
    grid = load_map_server(maps[0])
    r = read_carmen_log(logs[0], max_range_m=CARMEN_MAX_RANGE_M)
    res = evaluate_seeds(grid, r.events, cfg, range(seeds))
    a = res["aggregate"]
    p = f"localiser.{name}"
    nan = math.nan

    def v(key: str, scale: float = 1.0) -> float:
        return nan if a[key] is None else scale * float(a[key])

    record(
        f"{p}.scans_dropped",
        float(r.scans_dropped),
        "scans",
        f"of {r.scans_in}; ODOM {r.odom_lines} lines, {r.odom_reordered} reordered",
    )
    record(
        f"{p}.global_success",
        float(a["success"]),
        "runs",
        f"of {a['runs']} seeds, global start, raw ODOM odometry, {CARMEN_PARAMS.name}; target all",
    )
    record(
        f"{p}.converge_max_s",
        v("max_converge_s"),
        "s",
        "slowest seed to converge within 0.2 m / 5°",
    )
    record(f"{p}.converge_max_m", v("max_converge_m"), "m", "distance driven by then")
    record(
        f"{p}.rms_pos_worst_cm", v("worst_rms_pos_m", 100), "cm", "after convergence, worst seed"
    )
    record(
        f"{p}.rms_theta_worst_deg", v("worst_rms_theta_deg"), "deg", "after convergence, worst seed"
    )
    record(f"{p}.max_pos_m", v("max_pos_m"), "m", "largest error after convergence, any seed")
    record(
        f"{p}.max_theta_deg", v("max_theta_deg"), "deg", "largest heading error after convergence"
    )
    record(
        f"{p}.within_0.3m_10deg_min_pct",
        v("min_within_frac", 100),
        "%",
        "worst seed; target >= 99 % of scans after convergence",
    )
    record(
        f"{p}.false_confidence_scans",
        float(a["false_conf"]),
        "scans",
        "reported converged while > 0.5 m or 10° off, all seeds; target 0",
    )


def main() -> None:
    synth = rooms_and_corridor()
    section("localiser: update time per frame (30 beams, synthetic site)")
    bench_update(synth, "synth")
    maps = [("synth", synth)]
    if WILLOW.exists():
        willow = load_map_server(WILLOW)
        maps.append(("willow", willow))
    section("localiser: scan-fit search (72 sweep points)")
    for name, g in maps:
        bench_search(g, name)
    for name, g in maps:
        section(f"localiser: global localisation, {name}, 20 seeded starts, no hint")
        bench_global(g, name)
    section("localiser: tracking and kidnapping (synthetic site)")
    bench_tracking_and_kidnap(synth)
    section("localiser: the thesis' 6-heading filter (synthetic site)")
    bench_thesis_filter(synth)
    section("localiser: Freiburg 079 CARMEN log, raw odometry, 5 seeds, global start")
    bench_carmen(FR079, "fr079")


if __name__ == "__main__":
    main()
