"""The report's decision rules: intervals on fitted orders, and each rule fed data where its
claim is false (it must say contradicted), true (confirmed) and undecidable (inconclusive)."""

import math

import numpy as np
import pytest
from scipy import stats

from sphstudy.analysis import rules
from sphstudy.analysis.reduce import Level


def _line(x, errors_by_seed, smoothing=None, discretisation=None):
    """Levels (coarsest first) from per-seed errors: errors_by_seed[s][i] at x[i]."""
    levels = []
    for i, xi in enumerate(x):
        values = [e[i] for e in errors_by_seed]
        levels.append(Level(
            x=xi, x_requested=xi, dependents={}, n_seeds=len(values), flags=[],
            mean=float(np.mean(values)), ci95=math.nan, std=math.nan, linf=math.nan,
            smoothing=smoothing[i] if smoothing is not None else math.nan,
            discretisation=discretisation[i] if discretisation is not None else math.nan,
            seed_values=[[s, v] for s, v in enumerate(values)]))
    return levels


X = [0.2 / 2**i for i in range(6)]


def _power(order, noise=0.0, seeds=1, coefficient=1.0, rng_seed=0):
    rng = np.random.default_rng(rng_seed)
    return [[coefficient * xi**order * math.exp(noise * rng.standard_normal()) for xi in X]
            for _ in range(seeds)]


# ------------------------------------------------------------------ the interval itself
def test_an_exact_power_law_has_its_order_and_a_zero_width_interval():
    # given errors exactly ∝ x², one realisation
    fit = rules.fit_order(_line(X, _power(2.0)))
    # then the order is 2 to round-off and the interval collapses onto it
    assert fit.value == pytest.approx(2.0, abs=1e-12)
    assert fit.hi - fit.lo == pytest.approx(0.0, abs=1e-10)


def test_the_misfit_half_width_is_the_t_quantile_times_the_slopes_standard_error():
    # given a noisy single-seed line: then the half-width is t(n−2)·se of scipy's linregress
    errors = _power(1.5, noise=0.1)
    fit = rules.fit_order(_line(X, errors))
    reg = stats.linregress(np.log(X), np.log(errors[0]))
    assert fit.value == pytest.approx(reg.slope, rel=1e-12)
    expected = stats.t.ppf(0.975, len(X) - 2) * reg.stderr
    assert (fit.hi - fit.lo) / 2 == pytest.approx(expected, rel=1e-10)


def test_the_seed_spread_widens_the_interval_when_each_seed_is_a_straight_line():
    # given seeds that are exact power laws with different orders (no misfit of the mean
    # curve to speak of, but the realisations disagree)
    seeds = [[xi ** (2.0 + d) for xi in X] for d in (-0.3, 0.0, 0.3, -0.2, 0.2)]
    fit = rules.fit_order(_line(X, seeds))
    slopes = [2.0 + d for d in (-0.3, 0.0, 0.3, -0.2, 0.2)]
    seed_half = stats.t.ppf(0.975, 4) * np.std(slopes, ddof=1) / math.sqrt(5)
    # then the half-width is at least the seeds' t·sd/√S
    assert (fit.hi - fit.lo) / 2 >= seed_half * (1 - 1e-12)
    assert fit.seeds == 5


def test_too_few_levels_decide_nothing():
    # given three levels: then no order (a fit needs MIN_LEVELS), and every rule is untested
    levels = _line(X[:3], _power(2.0))[:3]
    assert rules.fit_order(levels) is None
    assert rules.side(None, 0.0) == rules.band(None, 2.0, 0.1) == "untested"


def test_the_interval_covers_the_true_order_about_95_percent_of_the_time():
    # given many noisy realisations of a true order 1: the nominal 95% interval covers it
    # in 90–99% of 400 trials (binomial 99.9% range around 0.95 is about 0.92–0.98)
    covered = 0
    for trial in range(400):
        fit = rules.fit_order(_line(X, _power(1.0, noise=0.2, rng_seed=trial)))
        covered += fit.lo <= 1.0 <= fit.hi
    assert 0.90 <= covered / 400 <= 0.99


# ------------------------------------------------------------------ three-way verdicts
@pytest.mark.parametrize("order, claimed, expected", [
    (-1.0, "below", "confirmed"),  # the error grows as h falls: "does not converge" holds
    (1.0, "below", "contradicted"),  # a converging line fed to "does not converge"
    (1.0, "above", "confirmed"),
    (-1.0, "above", "contradicted"),  # a diverging line fed to "keeps converging"
])
def test_side_rules_confirm_true_claims_and_contradict_false_ones(order, claimed, expected):
    fit = rules.fit_order(_line(X, _power(order, noise=0.02, seeds=5)))
    assert rules.side(fit, 0.0, claimed) == expected


def test_a_side_rule_is_inconclusive_when_the_interval_straddles_the_threshold():
    # given a flat but noisy line (order ~0, wide interval)
    fit = rules.fit_order(_line(X, _power(0.0, noise=0.3, seeds=3)))
    assert fit.lo < 0 < fit.hi
    assert rules.side(fit, 0.0, "below") == rules.side(fit, 0.0, "above") == "inconclusive"


def test_a_band_rule_contradicts_an_order_outside_it_and_is_inconclusive_on_its_edge():
    second = rules.fit_order(_line(X, _power(2.0, noise=0.01, seeds=5)))
    first = rules.fit_order(_line(X, _power(1.0, noise=0.01, seeds=5)))
    # the knife-edge of the old rule: 1.79 against "≥ 1.8" from too few levels
    edge = rules.Order(1.79, 1.6, 1.98, 4, 3)
    assert rules.band(second, 2.0, 0.2) == "confirmed"
    assert rules.band(first, 2.0, 0.2) == "contradicted"
    assert rules.band(edge, 2.0, 0.2) == "inconclusive"


def test_combine_lets_one_contradiction_decide_and_ignores_lines_it_could_not_judge():
    assert rules.combine(["confirmed", "confirmed"]) == "confirmed"
    assert rules.combine(["confirmed", "contradicted", "inconclusive"]) == "contradicted"
    assert rules.combine(["confirmed", "inconclusive"]) == "inconclusive"
    assert rules.combine(["untested", "confirmed"]) == "confirmed"
    assert rules.combine(["untested"]) == rules.combine([]) == "untested"


def test_ratio_rule_pairs_by_seed_and_contradicts_a_ratio_on_the_wrong_side():
    rng = np.random.default_rng(3)
    standard = {s: 1.0 + 0.1 * rng.standard_normal() for s in range(5)}
    better = {s: 0.3 * v for s, v in standard.items()}
    worse = {s: 3.0 * v for s, v in standard.items()}
    assert rules.side(rules.ratio_interval(better, standard), 1.0, "below") == "confirmed"
    assert rules.side(rules.ratio_interval(worse, standard), 1.0, "below") == "contradicted"
    # one realisation of a disordered set decides nothing; of a perfect lattice it is exact
    assert rules.ratio_interval({0: 0.3}, {0: 1.0}) is None
    assert rules.ratio_interval({0: 0.3}, {0: 1.0}, deterministic=True).value == pytest.approx(0.3)


def test_ordered_rule_contradicts_slopes_that_fall_as_the_key_grows():
    rising = {(2, "cubic"): rules.Order(3.0, 2.9, 3.1), (4, "poly5"): rules.Order(6.0, 5.9, 6.1)}
    falling = {(2, "cubic"): rules.Order(6.0, 5.9, 6.1), (4, "poly5"): rules.Order(3.0, 2.9, 3.1)}
    close = {(2, "cubic"): rules.Order(4.0, 3.5, 4.5), (3, "w2"): rules.Order(4.1, 3.6, 4.6)}
    assert rules.ordered(rising)[0] == "confirmed"
    verdict, notes = rules.ordered(falling)
    assert verdict == "contradicted" and notes
    assert rules.ordered(close)[0] == "inconclusive"


# ------------------------------------------------------------------ divergence vs a floor
def _dip_then_floor():
    """A perfect lattice's line: smoothing ∝ x² minus a floor, cancelling near x = 0.05."""
    x = [0.2 / 1.5**i for i in range(8)]
    floor = 0.0025
    errors = [abs(xi**2 - floor) + 1e-6 for xi in x]
    return x, errors, floor


def test_a_cancellation_dip_rising_to_the_lattice_floor_is_not_divergence():
    # given the perfect-lattice line itself, fed to the rule as if it were disordered: its
    # finest levels rise (negative order) — the old finest-half rule said "diverges"
    x, errors, _ = _dip_then_floor()
    line = _line(x, [errors])
    fit = rules.fit_order(rules.finest(line))
    assert fit.value < 0  # the trap: a negative order with nothing diverging
    verdict, numbers = rules.grows_above_floor(line, line)
    # then the rule sees the error sitting on the lattice's own floor and says contradicted
    assert verdict == "contradicted"
    assert numbers["ratio"].value == pytest.approx(1.0)


def test_a_disordered_error_growing_far_above_the_lattice_floor_is_divergence():
    # given the lattice line and a disordered one growing as 1/x well above it, 5 seeds
    x, errors, _ = _dip_then_floor()
    rng = np.random.default_rng(1)
    disordered = [[0.01 / xi * math.exp(0.05 * rng.standard_normal()) for xi in x]
                  for _ in range(5)]
    verdict, numbers = rules.grows_above_floor(_line(x, disordered), _line(x, [errors]))
    assert verdict == "confirmed"
    assert numbers["order"].hi < 0 and numbers["ratio"].lo > 3
