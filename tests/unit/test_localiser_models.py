"""Localiser building blocks: motion model, likelihood field, KLD, resampling, estimates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.gridmap import FREE, OCCUPIED, UNKNOWN, GridMap
from services.localiser.beams import ScanError, beams_from_scan
from services.localiser.estimate import pose_stats, weighted_pose
from services.localiser.field import LikelihoodField, obstacle_mask
from services.localiser.motion import (
    OdometryNoise,
    integrate_wheels,
    odometry_delta,
    sample_motion,
)
from services.localiser.sampling import (
    KldConfig,
    effective_sample_size,
    kld_bound,
    kld_count,
    low_variance_indices,
    normalise_log,
)


def test_integrate_wheels_straight_turn_and_arc():
    p0 = np.array([1.0, 2.0, math.pi / 2])
    straight = integrate_wheels(p0, 0.5, 0.5, 0.36)
    assert straight == pytest.approx([1.0, 2.5, math.pi / 2], abs=1e-9)
    spin = integrate_wheels(p0, -0.18 * math.pi / 2, 0.18 * math.pi / 2, 0.36)
    assert spin[:2] == pytest.approx([1.0, 2.0], abs=1e-9)
    assert spin[2] == pytest.approx(-math.pi, abs=1e-9) or spin[2] == pytest.approx(math.pi)
    # quarter circle of radius 1 m to the left, starting along +x from the origin
    arc = integrate_wheels(np.zeros(3), (1 - 0.18) * math.pi / 2, (1 + 0.18) * math.pi / 2, 0.36)
    assert arc == pytest.approx([1.0, 1.0, math.pi / 2], abs=1e-9)


def test_odometry_delta_forward_backward_and_spin():
    r1, t, r2 = odometry_delta(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, math.pi / 2]))
    assert (r1, t, r2) == pytest.approx((math.pi / 2, 1.0, 0.0))
    r1, t, r2 = odometry_delta(np.array([0.0, 0.0, 0.0]), np.array([-0.5, 0.0, 0.0]))
    assert t == pytest.approx(-0.5) and r1 == pytest.approx(0.0) and r2 == pytest.approx(0.0)
    r1, t, r2 = odometry_delta(np.array([1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.3]))
    assert (r1, t, r2) == pytest.approx((0.0, 0.0, 0.3))


def test_motion_model_mean_and_spread():
    rng = np.random.default_rng(1)
    noise = OdometryNoise(
        alpha1=0.05, alpha2=0.02, alpha3=0.04, alpha4=0.0, min_xy_m=0, min_theta=0
    )
    p = np.zeros((40_000, 3))
    sample_motion(p, (0.0, 1.0, 0.0), noise, rng)
    # E[trans * cos(rot1)] = exp(-var(rot1) / 2) for a Gaussian rot1 of variance alpha2 * trans²
    assert p[:, 0].mean() == pytest.approx(math.exp(-0.02 / 2), abs=0.003)
    assert p[:, 1].mean() == pytest.approx(0.0, abs=0.005)
    assert p[:, 0].std() == pytest.approx(math.sqrt(0.04), rel=0.05)  # alpha3 * trans²
    # heading spread: rot1 and rot2 each sqrt(alpha2) * trans
    assert p[:, 2].std() == pytest.approx(math.sqrt(2 * 0.02), rel=0.05)
    # lateral spread comes from rot1: y ≈ trans * rot1
    assert p[:, 1].std() == pytest.approx(math.sqrt(0.02), rel=0.05)
    spin = np.zeros((40_000, 3))
    sample_motion(spin, (0.0, 0.0, math.pi / 2), noise, rng)
    assert np.abs(spin[:, :2]).max() < 1e-12  # no translation noise from a pure spin here
    assert spin[:, 2].mean() == pytest.approx(math.pi / 2, abs=0.005)
    assert spin[:, 2].std() == pytest.approx(math.sqrt(0.05) * math.pi / 2, rel=0.05)


def _dot_map() -> GridMap:
    occ = np.full((10, 10), FREE, np.int8)
    occ[5, 5] = OCCUPIED
    return GridMap(occ, 0.1, (0.0, 0.0))


def test_likelihood_field_matches_hand_computed_values():
    f = LikelihoodField(
        _dot_map(),
        sigma_hit_m=0.1,
        z_hit=0.8,
        z_rand=0.2,
        max_range_m=5.0,
        max_dist_m=1.0,
        table_res_m=0.1,
    )

    def p(d: float) -> float:
        return 0.8 * math.exp(-0.5 * (d / 0.1) ** 2) / (math.sqrt(2 * math.pi) * 0.1) + 0.2 / 5.0

    # cell (8, 5) centre is 3 cells from the obstacle centre: 0.3 m - half a cell to its edge
    x, y = 0.85, 0.55
    assert float(f.distance(np.array(x), np.array(y))) == pytest.approx(0.25, abs=1e-6)
    assert float(f.log_prob(np.array(x), np.array(y))) == pytest.approx(math.log(p(0.25)), rel=1e-5)
    # inside the obstacle cell: half a cell to its surface; diagonal neighbour: sqrt(2) cells
    assert float(f.distance(np.array(0.55), np.array(0.55))) == pytest.approx(0.05, abs=1e-6)
    d_diag = math.sqrt(2) * 0.1 - 0.05
    assert float(f.distance(np.array(0.65), np.array(0.65))) == pytest.approx(d_diag, abs=1e-6)
    # outside the map: max_dist_m
    assert float(f.log_prob(np.array(-0.5), np.array(0.5))) == pytest.approx(
        math.log(p(1.0)), rel=1e-5
    )
    # scan likelihood = sum of point log p at the rotated, translated end points
    particle = np.array([[0.35, 0.55, 0.0], [0.55, 0.25, math.pi / 2]])
    bx, by = np.array([0.2, 0.5]), np.array([0.0, 0.0])
    ll = f.scan_log_likelihood(particle, bx, by)
    want0 = math.log(p(0.05)) + math.log(p(0.25))  # end points (0.55,0.55) and (0.85,0.55)
    want1 = math.log(p(0.05)) + math.log(p(0.15))  # (0.55,0.45) and (0.55,0.75)
    assert ll == pytest.approx([want0, want1], rel=1e-5)


def test_fine_table_is_zero_on_the_wall_surface_and_grows_both_ways():
    occ = np.full((20, 20), FREE, np.int8)
    occ[:, 10:12] = OCCUPIED  # a wall 0.1 m thick from x = 0.5 to 0.6
    f = LikelihoodField(GridMap(occ, 0.05), table_res_m=0.0125, max_dist_m=1.0)
    xs = np.array([0.40, 0.49, 0.505, 0.55, 0.595, 0.70])
    d = f.distance(xs, np.full(xs.size, 0.5))
    assert d == pytest.approx([0.1, 0.01, 0.005, 0.05, 0.005, 0.1], abs=0.0063)


def test_surface_inset_moves_the_zero_half_a_cell_into_the_wall():
    """A surface runs, on average, through the middle of its boundary cells: with the inset
    the field is zero there and half a cell at the boundary, and symmetric about the zero."""
    occ = np.full((20, 20), FREE, np.int8)
    occ[:, 10:12] = OCCUPIED  # wall cells from x = 0.5 to 0.6
    f = LikelihoodField(
        GridMap(occ, 0.05), table_res_m=0.0125, max_dist_m=1.0, surface_inset_m=0.025
    )
    xs = np.array([0.40, 0.475, 0.50, 0.525, 0.55, 0.575, 0.60])
    d = f.distance(xs, np.full(xs.size, 0.5))
    assert d == pytest.approx([0.125, 0.05, 0.025, 0.0, 0.025, 0.0, 0.025], abs=0.0063)


def test_unknown_bordering_free_counts_as_wall():
    occ = np.full((6, 6), UNKNOWN, np.int8)
    occ[2:4, 2:4] = FREE
    m = obstacle_mask(GridMap(occ, 0.1))
    assert m[1, 2] and m[2, 1] and not m[0, 0] and not m[2, 2]
    assert not obstacle_mask(GridMap(occ, 0.1), unknown_edges=False).any()


def test_kld_bound_and_count_respect_limits():
    assert float(kld_bound(1, 0.05, 2.326)) == 1.0
    b = kld_bound(np.arange(2, 200), 0.05, 2.326)
    assert np.all(np.diff(b) > 0)
    assert float(kld_bound(10, 0.05, 2.326)) == pytest.approx(216, abs=2)
    cfg = KldConfig(min_particles=300, max_particles=5_000)
    rng = np.random.default_rng(0)
    tight = np.tile([1.0, 1.0, 0.2], (2_000, 1)) + rng.normal(0, 1e-4, (2_000, 3))
    w = np.full(2_000, 1 / 2_000)
    assert kld_count(tight, w, cfg, rng) == 300
    wide = np.column_stack(
        [rng.uniform(0, 50, 2_000), rng.uniform(0, 50, 2_000), rng.uniform(-3, 3, 2_000)]
    )
    assert kld_count(wide, w, cfg, rng) == 5_000
    mid = np.column_stack(
        [rng.normal(0, 0.15, 2_000), rng.normal(0, 0.15, 2_000), rng.normal(0, 0.05, 2_000)]
    )
    n = kld_count(mid, w, cfg, rng)
    assert 300 < n < 5_000
    with pytest.raises(ValueError, match="min_particles"):
        KldConfig(min_particles=10, max_particles=5)


def test_low_variance_resampling_is_proportional_and_normalised():
    rng = np.random.default_rng(3)
    w = np.array([0.5, 0.25, 0.25, 0.0])
    idx = low_variance_indices(w, 8, rng)
    assert np.bincount(idx, minlength=4).tolist() == [4, 2, 2, 0]
    w = normalise_log(rng.normal(0, 5, 1_000))
    assert w.sum() == pytest.approx(1.0)
    counts = np.bincount(low_variance_indices(w, 10_000, rng), minlength=1_000)
    assert np.all(np.abs(counts - w * 10_000) <= 1.0 + 1e-9)  # systematic: within one copy
    assert effective_sample_size(np.full(100, 0.01)) == pytest.approx(100)
    assert effective_sample_size(np.eye(1, 100)[0]) == pytest.approx(1)


def test_heading_statistics_are_circular_and_cluster_picks_a_mode():
    p = np.array([[0.0, 0.0, math.pi - 0.01], [0.0, 0.0, -math.pi + 0.01]])
    mean, cov = weighted_pose(p, np.ones(2))
    assert abs(abs(mean[2]) - math.pi) < 1e-9
    assert math.sqrt(cov[2, 2]) == pytest.approx(0.01, abs=1e-9)
    rng = np.random.default_rng(0)
    a = np.column_stack(
        [rng.normal(1, 0.03, 700), rng.normal(1, 0.03, 700), rng.normal(0, 0.02, 700)]
    )
    b = np.column_stack(
        [rng.normal(5, 0.03, 300), rng.normal(5, 0.03, 300), rng.normal(2, 0.02, 300)]
    )
    st = pose_stats(np.vstack([a, b]), np.ones(1_000))
    assert (st.x, st.y) == pytest.approx((1.0, 1.0), abs=0.01)
    assert st.cluster_weight == pytest.approx(0.7, abs=0.01)
    assert st.std_xy_m < 0.05


def test_bad_scan_names_the_field():
    good = {
        "angle_min": -0.5,
        "angle_increment": 0.01,
        "range_min_m": 0.5,
        "range_max_m": 5.5,
        "ranges_m": np.array([1.0, np.nan, 7.0, 0.2, 2.0], np.float32),
    }
    b = beams_from_scan(good)
    assert b.size == 2 and b.ranges_m.tolist() == [1.0, 2.0]
    bad = dict(good)
    del bad["angle_increment"]
    with pytest.raises(ScanError, match="angle_increment"):
        beams_from_scan(bad)
    with pytest.raises(ScanError, match="range_max_m"):
        beams_from_scan({**good, "range_max_m": 0.1})
