"""Error norms: definitions and the reduction-friendly split into partial sums."""

import math

import numpy as np
import pytest

from sphstudy import metrics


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
