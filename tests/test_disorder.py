"""Disorder statistics: their one-walk sums are the estimators' own, and they mean what they say."""

import numpy as np
import pytest

from sphstudy.kernels import get_kernel
from sphstudy.metrics import log_counts, log_quantile
from sphstudy.operators import disorder_sums, evaluate
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("varied_h", [False, True])
def test_the_sums_are_the_estimates_of_one_and_of_the_coordinates(varied_h, dim, rng):
    # given a disordered box, h constant (the specialised passes) or varying ±20% particle
    # to particle (the general one)
    positions, n_targets, volumes, h = _random_box(dim, rng)
    hs = h * rng.uniform(0.8, 1.2, positions.shape[0]) if varied_h else h
    zeroth, matrix, nearest = disorder_sums(positions, n_targets, volumes, KERNELS, hs)
    ones = evaluate(positions, n_targets, volumes, np.ones(positions.shape[0]), KERNELS, hs,
                    ("standard",))  # fmt: skip
    columns = [evaluate(positions, n_targets, volumes, positions[:, j].copy(), KERNELS, hs,
                        ("difference",)) for j in range(dim)]  # fmt: skip
    for i, kernel in enumerate(KERNELS):
        # then Σ V ∇W is the standard estimate of A = 1, column j of M the difference of x_j
        want = ones.gradients[kernel.label]["standard"]
        assert np.abs(zeroth[i] - want).max() <= 1e-12 * np.abs(want).max()
        for j, c in enumerate(columns):
            want = c.gradients[kernel.label]["difference"]
            assert np.abs(matrix[i][:, :, j] - want).max() <= 1e-12 * np.abs(want).max()
    # and the nearest distance is the brute-force one
    d = np.linalg.norm(positions[:n_targets, None] - positions[None], axis=2)
    d[np.arange(n_targets), np.arange(n_targets)] = np.inf
    np.testing.assert_allclose(nearest, d.min(axis=1), rtol=1e-14)


def test_quantiles_are_exact_where_the_extremes_agree_and_within_a_bin_otherwise():
    # given values spread over five decades, and one constant set
    values = 1.003 * np.logspace(-3, 2, 1001)  # (off the bin edges, which are powers 10^(i/100))
    counts = log_counts(values)
    # then the median over-states by at most one bin (1/100 decade) and never under-states
    median = log_quantile(counts, 0.5, values.min(), values.max())
    assert np.median(values) <= median <= np.median(values) * 10**0.01
    assert log_quantile(log_counts(np.full(7, 1.0)), 0.99, 1.0, 1.0) == 1.0
    # a zero sits in the floor bin, and a NaN ranks above every finite value
    assert log_quantile(log_counts(np.zeros(3)), 0.5) <= 1e-17
    assert log_quantile(log_counts(np.array([1.0, np.nan, np.nan])), 0.9) == np.inf
