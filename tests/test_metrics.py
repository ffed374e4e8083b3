"""Error norms: definitions and the reduction-friendly split into partial sums."""

import math

import numpy as np
import pytest

from sphstudy.core import metrics


def test_l2_of_a_constant_error_is_that_error_over_the_scale():
    exact = np.zeros((10, 3))
    estimate = np.tile([0.3, 0.4, 0.0], (10, 1))
    norms = metrics.error_norms(estimate, exact + [1.0, 0, 0], np.full(10, 0.1), scale=2.0)
    assert norms["l2"] == pytest.approx(np.hypot(0.7, 0.4) / 2.0)
    assert norms["linf"] == pytest.approx(np.hypot(0.7, 0.4) / 2.0)


def test_partial_sums_reduce_to_the_whole():
    # given any split of the particles (as ranks would hold them)
    rng = np.random.default_rng(1)
    est, ex, vol = rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), rng.uniform(1, 2, 50)
    whole = metrics.error_norms(est, ex, vol, 1.5, smoothing_factor=0.9)
    parts = [metrics.partial_sums(est[s], ex[s], vol[s], 0.9) for s in np.array_split(
        np.arange(50), 4)]  # fmt: skip
    total = {k: sum(p[k] for p in parts) for k in metrics.SUM_KEYS}
    total["max_error"] = max(p["max_error"] for p in parts)
    # then the norms from reduced sums equal the single-set norms
    for key, value in metrics.finish(total, 1.5).items():
        assert value == pytest.approx(whole[key], rel=1e-14)


def test_smoothing_and_discretisation_parts_add_up():
    ex = np.tile([1.0, 0, 0], (4, 1))
    est = 0.95 * ex + [0.0, 0.01, 0.0]
    n = metrics.error_norms(est, ex, np.ones(4), 1.0, smoothing_factor=0.97)
    assert n["l2_smoothing"] == pytest.approx(0.03)
    assert n["l2_discretisation"] == pytest.approx(np.hypot(0.02, 0.01))


def test_norms_on_unequal_volumes_are_the_hand_computed_ones():
    # given three particles of volumes 1, 2 and 5 with errors 3, 0 and (1, 1) (issue 20:
    # uniform volumes summing to one let a missing weight or a missing /ΣV pass)
    estimate = np.array([[3.0, 0.0], [1.0, 1.0], [2.0, 3.0]])
    exact = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    volumes = np.array([1.0, 2.0, 5.0])
    norms = metrics.error_norms(estimate, exact, volumes, scale=2.0, smoothing_factor=0.5)
    # then L2 = √((1·9 + 2·0 + 5·2) / 8) / 2, by hand
    assert norms["l2"] == pytest.approx(math.sqrt(19 / 8) / 2, rel=1e-15)
    # and the relative L2 is √(Σ V|e|² / Σ V|∇A|²) = √(19 / (2·2 + 5·5)), with its root
    assert norms["l2_relative"] == pytest.approx(math.sqrt(19 / 29), rel=1e-15)
    # and L∞ is the largest |e| over the scale, unweighted: 3 / 2
    assert norms["linf"] == pytest.approx(1.5, rel=1e-15)
    # and the split at Ŵ = 0.5: smoothing error −½∇A, discretisation the rest, by hand
    smoothing = math.sqrt((2 * 2 * 0.25 + 5 * 5 * 0.25) / 8) / 2
    rest = (estimate - exact) - (-0.5) * exact
    discretisation = math.sqrt(np.sum(volumes * np.sum(rest**2, axis=1)) / 8) / 2
    assert norms["l2_smoothing"] == pytest.approx(smoothing, rel=1e-15)
    assert norms["l2_discretisation"] == pytest.approx(discretisation, rel=1e-15)


def test_the_sampled_l2_standard_error_is_the_delta_method_on_scipys_sem():
    # given 50 sampled targets of equal volume with random errors (issue 20: a standard
    # error twice too large passed the fast tests)
    from scipy.stats import sem

    rng = np.random.default_rng(11)
    estimate, exact = rng.normal(size=(50, 3)), np.zeros((50, 3))
    sums = metrics.partial_sums(estimate, exact, np.full(50, 0.3))
    squares = np.sum(estimate**2, axis=1)
    # then it is sem(|e|²) / (2 √mean|e|²) over the scale (delta method for the root)
    expected = sem(squares) / (2 * math.sqrt(squares.mean())) / 1.7
    assert metrics.sampled_l2_stderr(sums, 1.7) == pytest.approx(expected, rel=1e-12)


def test_conservation_is_the_hand_computed_ratio_on_unequal_volumes():
    # given three targets of volumes 1, 2, 3 with gradients (1, 0), (0, 2), (−1, 1)
    estimate = np.array([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]])
    volumes = np.array([1.0, 2.0, 3.0])
    # when the conservation sums are taken
    sums = metrics.conservation_sums(estimate, volumes)
    # then ΣV ĝ = (1 − 3, 4 + 3) and ΣV|ĝ| = 1 + 4 + 3√2, by hand
    assert sums["sum_0"] == pytest.approx(-2.0, rel=1e-15)
    assert sums["sum_1"] == pytest.approx(7.0, rel=1e-15)
    assert sums["sum_abs"] == pytest.approx(5.0 + 3.0 * math.sqrt(2.0), rel=1e-15)
    # and the ratio is |(−2, 7)| / (5 + 3√2) = √53 / (5 + 3√2)
    expected = math.sqrt(53.0) / (5.0 + 3.0 * math.sqrt(2.0))
    assert metrics.conservation(sums) == pytest.approx(expected, rel=1e-15)


def test_condition_counts_cover_twenty_decades_at_a_hundred_bins_each():
    # given κ = 1, 10^0.505, 10^19.995, 10^25 (past the range), an inf, a NaN
    cond = np.array([1.0, 10**0.505, 10**19.995, 1e25, np.inf, np.nan])
    # when counted with the limit 10^8
    counts = metrics.condition_counts(cond, 1e8)
    # then the histogram has 20 · 100 bins, then the inf, NaN and ill counts
    assert counts.shape == (2003,)
    hist = counts[:-3]
    # and 1 is in bin 0, 10^0.505 in bin 50, 10^19.995 and 10^25 share the last one
    assert hist[0] == 1 and hist[50] == 1 and hist[1999] == 2 and hist.sum() == 4
    # and the ill-conditioned ones are those above the limit or not finite (four)
    assert list(counts[-3:]) == [1, 1, 4]


def test_log_counts_cover_1e_minus_18_to_1e6_and_clip_at_both_ends():
    # given values below the floor, at 1, above the top, and a non-finite one
    values = np.array([1e-20, 0.0, 1.0, 10**-2.995, 1e9, np.inf])
    # when counted
    counts = metrics.log_counts(values)
    # then there are 24 decades of 100 bins, then the non-finite count
    assert counts.shape == (2401,)
    hist = counts[:-1]
    # and the floor bin holds 1e-20 and 0, 1 sits 18 decades up (bin 1800), 10^-2.995 in
    # bin 1500, and 1e9 in the last bin
    assert hist[0] == 2 and hist[1800] == 1 and hist[1500] == 1 and hist[2399] == 1
    assert hist.sum() == 5 and counts[-1] == 1


def test_log_quantile_is_the_upper_edge_of_the_bin_clipped_to_the_extremes():
    # given one value 10^-2.995 (bin 1500 of the [1e-18, 1e6] histogram)
    counts = metrics.log_counts(np.array([10**-2.995]))
    # then without extremes the quantile is that bin's upper edge, 10^(−18 + 1501/100)
    assert metrics.log_quantile(counts, 0.5) == pytest.approx(10**-2.99, rel=1e-12)
    # and the extremes clip it from above and from below
    assert metrics.log_quantile(counts, 0.5, 0.0, 1e-3) == 1e-3
    assert metrics.log_quantile(counts, 0.5, 2e-3) == 2e-3
    # and nothing counted gives NaN
    assert math.isnan(metrics.log_quantile(np.zeros(2401, dtype=np.int64), 0.5))


def test_condition_median_of_equal_values_is_their_bin_edge_capped_at_the_maximum():
    # given 9 matrices of κ = 10^2.005 (bin 200) and one of 10^3.005 (bin 300)
    cond = np.array([10**2.005] * 9 + [10**3.005])
    counts = metrics.condition_counts(cond, 1e8)
    # when the statistics are read with a maximum far above
    stats = metrics.condition_stats(counts, 1e6)
    # then the median and the 99th percentile are the upper edges 10^2.01 and 10^3.01
    assert stats["cond_median"] == pytest.approx(10**2.01, rel=1e-12)
    assert stats["cond_p99"] == pytest.approx(10**3.01, rel=1e-12)
    # and with the exact maximum 10^3.005 the 99th percentile is capped there
    assert metrics.condition_stats(counts, 10**3.005)["cond_p99"] == 10**3.005
    assert stats["ill_conditioned"] == 0 and stats["cond_max"] == 1e6


def test_a_percentile_among_the_singular_matrices_is_infinite():
    # given 98 matrices of κ = 10^2.005 and 2 singular ones (κ = ∞): 2% above every bin
    cond = np.array([10**2.005] * 98 + [np.inf] * 2)
    stats = metrics.condition_stats(metrics.condition_counts(cond, 1e8), 10**2.005)
    # then the median is finite (the bin's edge, capped at the maximum) but the 99th
    # percentile falls among the infinite values, and the maximum is infinite
    assert stats["cond_median"] == 10**2.005
    assert stats["cond_p99"] == math.inf and stats["cond_max"] == math.inf
    assert stats["ill_conditioned"] == 2


def test_sampled_l2_standard_error_of_a_hand_sample():
    # given two targets of volumes 1 and 3 with |e|² = 4 and 0 (|e| = 2 and 0)
    sums = metrics.partial_sums(np.array([[2.0], [0.0]]), np.zeros((2, 1)), np.array([1.0, 3.0]))
    # then m = 4/4 = 1, m4 = 16/4 = 4 and s = √((4 − 1)/1) / (2·1) over the scale 2
    assert metrics.sampled_l2_stderr(sums, 2.0) == pytest.approx(math.sqrt(3.0) / 4.0, rel=1e-15)
    # and a single target, or no error at all, has no standard error
    one = metrics.partial_sums(np.array([[2.0]]), np.zeros((1, 1)), np.ones(1))
    assert math.isnan(metrics.sampled_l2_stderr(one, 1.0))
    zero = metrics.partial_sums(np.zeros((3, 1)), np.zeros((3, 1)), np.ones(3))
    assert math.isnan(metrics.sampled_l2_stderr(zero, 1.0))


def test_an_empty_rank_adds_nothing_to_the_sums_or_the_maximum():
    # given a rank that holds no targets
    empty = metrics.partial_sums(np.empty((0, 3)), np.empty((0, 3)), np.empty(0), 0.9)
    # then every sum and the maximum error are 0, so a max over ranks is the others' max
    assert all(empty[k] == 0.0 for k in metrics.SUM_KEYS + metrics.MAX_KEYS)


def test_zeros_reach_the_floor_bin_through_the_floor_not_an_invalid_cast():
    # given zeros (log10 0 = −inf: only the floor 1e-18 keeps the bin index finite)
    import warnings

    with warnings.catch_warnings():
        # then counting them raises no invalid-value warning (a cast of −inf to an
        # integer is undefined) and they land in the first bin
        warnings.simplefilter("error")
        counts = metrics.log_counts(np.zeros(4))
    assert counts[0] == 4 and counts.sum() == 4


def test_a_scalar_estimate_is_a_one_component_vector():
    # given a scalar quantity (a Laplacian) as 1-D arrays, errors 3 and −1 on volumes 1, 3
    estimate, exact, volumes = np.array([4.0, 1.0]), np.array([1.0, 2.0]), np.array([1.0, 3.0])
    # when its norms are taken
    norms = metrics.error_norms(estimate, exact, volumes, scale=1.0)
    # then they are those of the same values as (n, 1) columns: √((9 + 3)/4) and max 3
    columns = metrics.error_norms(estimate[:, None], exact[:, None], volumes, 1.0)
    assert all(norms[k] == columns[k] for k in ("l2", "l2_relative", "linf"))
    assert norms["l2"] == pytest.approx(math.sqrt(3.0), rel=1e-15)
    assert norms["linf"] == 3.0
