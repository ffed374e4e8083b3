"""Disorder statistics: their one-walk sums are the estimators' own, and they mean what they say."""

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel
from sphstudy.core.metrics import log_counts, log_quantile
from sphstudy.core.operators import disorder_sums, evaluate, nearest_distances
from tests.cover import cover_then_product
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]


@pytest.mark.parametrize(("varied_h", "dim"), cover_then_product([False, True], [1, 2, 3]))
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


@pytest.mark.parametrize(("dtype", "dim"), cover_then_product(
    [np.float64, np.float32], [1, 3], ids=lambda v: v.__name__ if isinstance(v, type) else str(v)))
def test_the_gradient_pass_adds_the_same_sums_as_the_disorder_walk(dim, dtype, rng):
    # given a disordered box at one h, in either precision (float32 reads its runs on to
    # whole vectors, the lanes past a run masked)
    positions, n_targets, volumes, h = _random_box(dim, rng)
    tol = 1e-13 if dtype == np.float64 else 1e-5
    zeroth, matrix, nearest = disorder_sums(positions, n_targets, volumes, KERNELS, h,
                                            dtype=dtype)  # fmt: skip
    # when the standard pass is asked to add the disorder sums to its walk
    est = evaluate(positions, n_targets, volumes, np.ones(positions.shape[0]), KERNELS, h,
                   ("standard",), dtype=dtype, disorder=True)  # fmt: skip
    added_zeroth, added_matrix = est.disorder
    # then they are the disorder walk's to round-off (the order of the additions differs)
    assert np.abs(added_zeroth - zeroth).max() <= tol * np.abs(zeroth).max()
    assert np.abs(added_matrix - matrix).max() <= tol * np.abs(matrix).max()
    # and Σ V ∇W is the standard estimate of A = 1, which that pass also returned
    for i, kernel in enumerate(KERNELS):
        want = est.gradients[kernel.label]["standard"]
        assert np.abs(added_zeroth[i] - want).max() <= tol * np.abs(want).max()
    # and the nearest distance alone is the disorder walk's, bit for bit, and the
    # brute-force one to the rounding of the positions to the precision
    alone = nearest_distances(positions, n_targets, KERNELS, h, dtype=dtype)
    np.testing.assert_array_equal(alone, nearest)
    d = np.linalg.norm(positions[:n_targets, None] - positions[None], axis=2)
    d[np.arange(n_targets), np.arange(n_targets)] = np.inf
    rounding = 4 * np.finfo(dtype).eps * np.abs(positions).max()
    np.testing.assert_allclose(alone, d.min(axis=1), rtol=0, atol=rounding)


def test_a_pass_that_cannot_add_the_sums_says_so(rng):
    # given a box and an estimator of the general pass (corrected), or an h per particle
    positions, n_targets, volumes, h = _random_box(3, rng)
    ones = np.ones(positions.shape[0])
    hs = h * rng.uniform(0.8, 1.2, positions.shape[0])
    # then no sums come back, so that measure_disorder walks for them
    assert evaluate(positions, n_targets, volumes, ones, KERNELS, h, ("corrected",),
                    disorder=True).disorder is None  # fmt: skip
    assert evaluate(positions, n_targets, volumes, ones, KERNELS, hs, ("standard",),
                    disorder=True).disorder is None  # fmt: skip
    with pytest.raises(ValueError, match="one-h walk"):
        nearest_distances(positions, n_targets, KERNELS, hs)


def test_the_statistics_are_the_same_whichever_walk_summed_them():
    from sphstudy.core.boxes import BoxGeometry
    from sphstudy.core.fields import PlaneWave
    from sphstudy.particles.case import build_periodic_set, measure_set
    from sphstudy.particles.disorder import finish_disorder, measure_disorder

    # given a jittered periodic box, its disorder statistics from their own walk
    n, kernel = 12, KERNELS[0]
    dx = 1.0 / n
    geom = BoxGeometry(3, n, 1.0, dx, 2 * dx, 0.5, 2 * dx, 2 * dx, 1, (1, 0, 0), kernel.kappa)
    alone = build_periodic_set(geom, sigma_over_dx=0.2, seed=3)
    want = finish_disorder(measure_disorder(alone, [kernel])[0], [kernel])
    # when the standard pass over the same set added the sums instead
    fused = build_periodic_set(geom, sigma_over_dx=0.2, seed=3)
    measure_set(fused, [kernel], PlaneWave(geom.wave_vector), ("standard",), disorder=True)
    assert "disorder_sums" in fused.cache
    got = finish_disorder(measure_disorder(fused, [kernel])[0], [kernel])
    # then every statistic agrees (to round-off, inside the same 1/100-decade bins), and the
    # sums are used once
    for key, value in want[kernel.label].items():
        assert got[kernel.label][key] == pytest.approx(value, rel=1e-12), key
    assert "disorder_sums" not in fused.cache
