"""Ill-conditioned corrections: κ₁ recorded per particle, fallbacks exactly where the rule says."""

import numpy as np
import pytest

from sphstudy.core import metrics
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box
from sphstudy.core.operators import FALLBACK_BITS, condition_limit, evaluate
from sphstudy.particles.case import build_periodic_set, evaluate_set
from tests.reference import reference_gradient, reference_matrices

KERNEL = get_kernel("cubic")
# Every test of the slab asks for the same gradients, so the file compiles one pass per
# dtype rather than one per test (from an empty cache, seconds each): an estimator's values
# do not depend on which others share its pass (test_operators: fused equals separate).
SLAB_GRADIENTS = ("corrected", "rk1", "difference", "shepard")


def _flattened_slab(rng, dtype=np.float64):
    """3D particles squeezed into a slab whose thickness falls from 0.1 h to 1e-6 h along x.

    The z-rows of the correction and moment matrices scale with the thickness
    squared, so κ₁ ~ (h/thickness)² sweeps from ~1e2 to ~1e12 across the targets
    and straddles both precisions' limits.  Targets are the particles whose
    support lies inside the slab's x-y extent.
    """
    n = 900
    h = 0.12
    xy = rng.uniform(0.0, 1.0, (n, 2))
    inner = (xy[:, 0] - 2.2 * h) / (1.0 - 4.4 * h)  # 0 … 1 across the targets
    thickness = h * 10.0 ** (-1.0 - 5.0 * inner)
    z = thickness * rng.uniform(-1.0, 1.0, n)
    positions = np.column_stack([xy, z]).astype(dtype)
    inside = np.all((xy > 2.2 * h) & (xy < 1.0 - 2.2 * h), axis=1)
    order = np.concatenate([np.flatnonzero(inside), np.flatnonzero(~inside)])
    volumes = rng.uniform(0.8, 1.2, n) / n
    return positions[order], int(inside.sum()), volumes[order], h


def _kappa1(matrices):
    return np.array([np.linalg.cond(m, 1) for m in matrices])


@pytest.mark.parametrize("name", ["corrected", "rk1"])
def test_recorded_condition_number_is_the_matrix_one_norm_condition(name, rng):
    # given a slab whose correction matrices are badly but finitely conditioned
    positions, n_targets, volumes, h = _flattened_slab(rng)
    values = np.sin(4.0 * positions[:, 0]) + positions[:, 1]
    # when the pass inverts them
    est = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=SLAB_GRADIENTS)
    got = est.condition[KERNEL.label][name]
    # then κ₁ agrees with numpy's on the reference matrices to the accuracy κ₁ε allows
    want = _kappa1(reference_matrices(name, positions, n_targets, volumes, KERNEL, h))
    assert want.min() < condition_limit(np.float32)  # the sweep spans both limits
    assert want.max() > 10 * condition_limit(np.float64)
    assert np.all(np.abs(got / want - 1.0) <= 1e-14 * want + 1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["float64", "float32"])
@pytest.mark.parametrize("name", ["corrected", "rk1"])
def test_fallbacks_happen_exactly_where_condition_exceeds_limit(name, dtype, rng):
    # given particles whose κ₁ straddles the limit of the working precision
    positions, n_targets, volumes, h = _flattened_slab(rng)
    values = np.sin(4.0 * positions[:, 0]) + positions[:, 1]
    limit = condition_limit(dtype)
    # when the estimator runs in that precision
    est = evaluate(positions, n_targets, volumes, values, [KERNEL], h,
                   gradients=SLAB_GRADIENTS, dtype=dtype)  # fmt: skip
    flags = est.fallback_flags[KERNEL.label] & FALLBACK_BITS[name] != 0
    # then exactly the particles the rule names fall back (judged on float64 matrices of
    # the rounded positions, away from the limit by more than round-off can move κ₁)
    rounded = positions.astype(dtype).astype(float)
    cond = _kappa1(reference_matrices(name, rounded, n_targets, volumes.astype(dtype), KERNEL, h))
    clear = np.abs(np.log(cond / limit)) > (0.05 if dtype == np.float32 else 1e-6)
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(flags[clear], cond[clear] > limit)
    assert 10 <= np.count_nonzero(flags) <= n_targets - 10  # both sides are populated
    # and a particle that falls back carries the uncorrected estimate it corrects
    fallback_to = {"corrected": "difference", "rk1": "shepard"}[name]
    got = est.gradients[KERNEL.label]
    np.testing.assert_array_equal(got[name][flags], got[fallback_to][flags])


def test_well_conditioned_particles_keep_the_exact_correction(rng):
    # given the slab (float64)
    positions, n_targets, volumes, h = _flattened_slab(rng)
    values = 2.0 + 3.0 * positions[:, 0] - positions[:, 1] + 0.5 * positions[:, 2]
    # when the corrected gradient of a linear field is evaluated
    est = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=SLAB_GRADIENTS)
    cond = est.condition[KERNEL.label]["corrected"]
    ok = cond <= condition_limit(np.float64)
    # then where it did not fall back it reproduces the gradient to round-off × κ₁
    err = np.abs(est.gradients[KERNEL.label]["corrected"][ok] - [3.0, -1.0, 0.5]).max(axis=1)
    assert np.all(err <= 1e-14 * cond[ok] * 10.0)
    want = reference_gradient("corrected", positions, n_targets, volumes, values, KERNEL, h)[ok]
    assert np.allclose(est.gradients[KERNEL.label]["corrected"][ok], want, atol=1e-6)


def test_perfect_lattice_correction_matrix_is_perfectly_conditioned():
    # given a perfect periodic lattice, whose correction matrix is a multiple of I
    geom = size_box(3, 0.5, 0.1, KERNEL.kappa)
    pset = build_periodic_set(geom, 0.0)
    # when the corrected and rk1 gradients are evaluated
    res = evaluate_set(pset, [KERNEL], PlaneWave(geom.wave_vector), ("corrected", "rk1"))
    cond = res["kernels"][KERNEL.label]["conditioning"]
    # then κ₁ is 1 to round-off for both, median to maximum, and nothing falls back
    for name in ("corrected", "rk1"):
        assert cond[name]["cond_max"] == pytest.approx(1.0, abs=1e-12)
        assert cond[name]["cond_median"] == pytest.approx(1.0, abs=1e-12)
        assert cond[name]["ill_conditioned"] == 0


def test_condition_stats_quantiles_within_one_bin_and_counts_exact(rng):
    # given condition numbers over 12 decades, a few infinite and NaN ones
    cond = 10.0 ** rng.uniform(0.0, 12.0, 5000)
    cond[:7] = np.inf
    cond[7:10] = np.nan
    limit = 1e8
    # when they are counted in three rank-sized parts and the counts summed
    parts = np.array_split(cond, 3)
    counts = sum(metrics.condition_counts(p, limit) for p in parts)
    stats = metrics.condition_stats(counts, np.nanmax(np.where(np.isinf(cond), np.nan, cond)))
    # then the counts equal those of the whole, the ill count is exact
    np.testing.assert_array_equal(counts, metrics.condition_counts(cond, limit))
    assert stats["ill_conditioned"] == np.count_nonzero(~(cond <= limit))
    # and the quantiles (NaN and inf ranked highest) are within one bin above the exact ones
    ranked = np.where(np.isfinite(cond), cond, np.inf)
    bin_factor = 10.0 ** (1.0 / metrics.CONDITION_BINS_PER_DECADE)
    for key, q in (("cond_median", 50), ("cond_p99", 99)):
        exact = np.percentile(ranked, q, method="inverted_cdf")
        assert exact <= stats[key] <= exact * bin_factor, key
    assert np.isnan(stats["cond_max"])  # a NaN matrix makes the worst case undefined


def test_nonfinite_estimate_flags_its_case_with_the_reason():
    # given a periodic box whose field is NaN at one particle
    from sphstudy.campaign.runner import _record_status

    geom = size_box(3, 0.5, 0.1, KERNEL.kappa)
    pset = build_periodic_set(geom, 0.1)

    class Poisoned(PlaneWave):
        def value(self, x):
            out = super().value(x)
            out[0] = np.nan
            return out

    # when the corrected gradient is evaluated
    res = evaluate_set(pset, [KERNEL], Poisoned(geom.wave_vector), ("corrected",))
    k = res["kernels"][KERNEL.label]
    # then the norms are NaN, the non-finite values are counted and the status says why
    status, reason = _record_status(k["gradient"]["corrected"], k["fallbacks"]["corrected"])
    assert status == "non-finite"
    assert k["gradient"]["corrected"]["nonfinite_values"] > 0
    assert "non-finite" in reason and "values" in reason


def test_a_nan_in_the_matrix_is_never_taken_for_a_regular_one(rng):
    # given a disordered box where one particle's volume is NaN
    positions, n_targets, volumes, h = _flattened_slab(rng)
    positions[:, 2] = rng.uniform(-0.3, 0.3, len(positions))  # a full 3D support
    volumes = volumes.copy()
    volumes[0] = np.nan  # a target: it and its neighbouring targets see it
    values = positions[:, 0].copy()
    # when the corrected gradient is evaluated
    est = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=SLAB_GRADIENTS)
    cond = est.condition[KERNEL.label]["corrected"]
    flags = est.fallback_flags[KERNEL.label] & FALLBACK_BITS["corrected"] != 0
    # then every target whose matrix saw it has κ₁ = NaN and falls back; no other does
    touched = np.isnan(cond)
    assert touched.any() and not touched.all()
    np.testing.assert_array_equal(flags, touched)


def test_a_corrected_laplacian_that_falls_back_carries_brookshaws_value(rng):
    # given the slab, where the corrected Laplacian's system is singular for the thinnest
    # supports (issue 20: no test drove this fallback, so returning 0 passed)
    positions, n_targets, volumes, h = _flattened_slab(rng)
    values = np.sin(4.0 * positions[:, 0]) + positions[:, 1] ** 2
    est = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=("corrected",),
                   laplacians=("brookshaw", "corrected"))  # fmt: skip
    label = KERNEL.label
    flags = est.fallback_flags[label] & FALLBACK_BITS["laplacian_corrected"] != 0
    cond = est.condition[label]["laplacian_corrected"]
    laps = est.laplacians[label]
    # then particles fall back and keep well-conditioned company (both sides populated)
    assert 10 <= np.count_nonzero(flags) <= n_targets - 10
    # and exactly those whose recorded κ₁ is above the limit (or undefined: a singular
    # system records NaN) fall back, each with Brookshaw's value
    limit = condition_limit(np.float64)
    np.testing.assert_array_equal(flags, ~(cond <= limit))
    np.testing.assert_array_equal(laps["corrected"][flags], laps["brookshaw"][flags])
    assert np.all(np.isfinite(laps["corrected"]))


def test_a_corrected_laplacian_asked_for_alone_falls_back_to_brookshaws_value(rng):
    # given the slab, and the corrected Laplacian asked for without Brookshaw's (before the
    # registry said that it reads Brookshaw's sum, such a pass never summed it, and a
    # particle that fell back got 0)
    positions, n_targets, volumes, h = _flattened_slab(rng)
    values = np.sin(4.0 * positions[:, 0]) + positions[:, 1] ** 2
    alone = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=(),
                     laplacians=("corrected",))  # fmt: skip
    brookshaw = evaluate(positions, n_targets, volumes, values, [KERNEL], h, gradients=(),
                         laplacians=("brookshaw",))  # fmt: skip
    label = KERNEL.label
    flags = alone.fallback_flags[label] & FALLBACK_BITS["laplacian_corrected"] != 0
    # then the particles that fall back carry Brookshaw's value, as in the pass with both,
    # to the round-off of its sum (a pass of other sums adds it in another order)
    assert 10 <= np.count_nonzero(flags) <= n_targets - 10
    want = brookshaw.laplacians[label]["brookshaw"][flags]
    got = alone.laplacians[label]["corrected"][flags]
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))
