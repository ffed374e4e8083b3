"""Error norms: definitions and the reduction-friendly split into partial sums."""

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
