"""The decision rules at their edges: each threshold fed a value exactly on it, each
parameter away from 1, each interval's half-width against an independent formula."""

import math

import numpy as np
import pytest
from scipy import stats

from sphstudy.analysis import rules
from sphstudy.analysis.reduce import Level


def _level(x, values, smoothing=math.nan, discretisation=math.nan, x_requested=None):
    """One level at ``x`` from per-seed ``values`` (seed i is ``values[i]``)."""
    return Level(x=x, x_requested=x if x_requested is None else x_requested, dependents={},
                 n_seeds=len(values), flags=[], mean=float(np.mean(values)), ci95=math.nan,
                 std=math.nan, linf=math.nan, smoothing=smoothing, discretisation=discretisation,
                 seed_values=[[s, v] for s, v in enumerate(values)])  # fmt: skip


def _noisy_line(n_levels, order=2.0, noise=0.1, rng_seed=4):
    rng = np.random.default_rng(rng_seed)
    x = [0.2 / 2**i for i in range(n_levels)]
    return [_level(xi, [xi**order * math.exp(noise * rng.standard_normal())]) for xi in x]


# ------------------------------------------------------------------ how many levels a fit needs
def test_a_fit_needs_exactly_two_degrees_of_freedom_four_levels_and_no_fewer():
    # given noisy single-seed lines of 3 and of 4 levels: the module asks for two degrees of
    # freedom of the residuals (n − 2 = 2), i.e. n = 4 levels
    three, four = _noisy_line(3), _noisy_line(4)
    # then 4 levels, exactly on the threshold, give an order over all four …
    fit = rules.fit_order(four)
    assert fit is not None and fit.levels == 4
    # … with the t quantile on 2 degrees of freedom times the slope's standard error
    reg = stats.linregress(np.log([lv.x for lv in four]), np.log([lv.mean for lv in four]))
    assert (fit.hi - fit.lo) / 2 == pytest.approx(stats.t.ppf(0.975, 2) * reg.stderr, rel=1e-10)
    # and 3 levels, one short, give none
    assert rules.fit_order(three) is None


def test_a_smaller_minimum_still_needs_one_degree_of_freedom():
    # given the minimum lowered to 2 levels: a line through two points has no residual and
    # so no interval; three levels (one degree of freedom) are the least that fit
    assert rules.fit_order(_noisy_line(2), min_levels=2) is None
    fit = rules.fit_order(_noisy_line(3), min_levels=2)
    assert fit is not None and fit.levels == 3
    assert fit.lo < fit.value < fit.hi


def test_an_interval_is_never_inverted_even_where_the_slope_is_undetermined():
    # given four levels all at one x: the slope has an infinite standard error
    levels = [_level(0.1, [v]) for v in (1.0, 2.0, 3.0, 4.0)]
    with np.errstate(divide="ignore", invalid="ignore"), pytest.warns(np.exceptions.RankWarning):
        fit = rules.fit_order(levels)
    # then whatever its width, its ends are in order around the value
    assert fit.lo <= fit.value <= fit.hi


# ------------------------------------------------------------------ ratio intervals
def test_the_ratio_interval_is_students_t_on_the_mean_log_ratio():
    # given five seeds whose log ratios are known exactly
    logs = np.array([0.1, -0.2, 0.3, 0.0, 0.25])
    denominator = {s: 2.0 + s for s in range(5)}
    numerator = {s: denominator[s] * math.exp(v) for s, v in enumerate(logs)}
    interval = rules.ratio_interval(numerator, denominator)
    # then it is exp of scipy's 95% t interval on their mean (S − 1 = 4 degrees of freedom,
    # scale the standard error sd/√S), the value the geometric mean of the ratios
    lo, hi = stats.t.interval(0.95, len(logs) - 1, loc=logs.mean(), scale=stats.sem(logs))
    assert interval.value == pytest.approx(math.exp(logs.mean()), rel=1e-12)
    assert interval.lo == pytest.approx(math.exp(lo), rel=1e-12)
    assert interval.hi == pytest.approx(math.exp(hi), rel=1e-12)


# ------------------------------------------------------------------ limited regimes
def _parts(smoothing, discretisation, scale=1.0):
    x = [0.2 / 2**i for i in range(len(smoothing))]
    return [_level(xi, [scale * (s + d)], scale * s, scale * d)
            for xi, s, d in zip(x, smoothing, discretisation, strict=True)]


@pytest.mark.parametrize("scale", [1.0, 1e-3, 1e4])
def test_a_regime_is_chosen_by_the_ratio_of_the_parts_whatever_their_units(scale):
    # given levels whose discretisation part is 4, 2 (exactly the dominance), 1.9 and 0.25
    # times the smoothing part, with a smoothing part of 0.5 (not 1), in any unit
    smoothing = [0.5, 0.5, 0.5, 0.5]
    discretisation = [2.0, 1.0, 0.95, 0.125]
    levels = _parts(smoothing, discretisation, scale)
    # then "discretisation ≥ 2 × smoothing" keeps the first two, the one on the threshold too
    assert rules.discretisation_limited(levels, 2.0) == levels[:2]
    # and "smoothing ≥ 4 × discretisation" keeps only the last (0.5 ≥ 4 × 0.125, on it)
    assert rules.smoothing_limited(levels, 4.0) == levels[3:]


def test_the_smoothing_regime_cap_keeps_a_level_exactly_at_the_cap():
    # given smoothing-dominated levels, and a cap on x equal to the second level's x
    levels = _parts([1.0] * 4, [0.1] * 4)
    cap = levels[1].x_requested
    # then the levels at and below the cap stay, the coarser one goes
    assert rules.smoothing_limited(levels, 2.0, cap) == levels[1:]


# ------------------------------------------------------------------ ordering of orders
def test_orders_at_the_same_key_are_never_compared_with_each_other():
    # given two kernels with the same key (β = 2) and very different orders, and a third at
    # β = 4 above both
    orders = {(2, "cubic"): rules.Order(6.0, 5.9, 6.1), (2, "w2"): rules.Order(3.0, 2.9, 3.1),
              (4, "poly5"): rules.Order(7.0, 6.9, 7.1)}  # fmt: skip
    # then only the pairs across keys count, and both are confirmed
    verdict, notes = rules.ordered(orders)
    assert verdict == "confirmed" and notes == []


# ------------------------------------------------------------------ printing
def test_an_interval_prints_one_value_only_when_its_ends_are_equal():
    # given a degenerate interval, a proper one and an inverted one
    assert str(rules.Interval(0.5, 0.5, 0.5)) == "0.5"
    assert str(rules.Interval(0.5, 0.25, 1.0)) == "0.5 [0.25, 1]"
    # then an inverted interval is printed with both ends, not hidden as a point
    assert str(rules.Interval(0.5, 1.0, 0.25)) == "0.5 [1, 0.25]"
