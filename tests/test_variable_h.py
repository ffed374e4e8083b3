"""A smoothing length per particle: the gather form against the reference, and constant h.

Gather form: every estimate at target a uses the kernel at a's own h_a, so the
per-target reference is the scalar-h reference evaluated at h = h_a for that target
alone, which shares no code with the per-particle plumbing of the pass.
"""

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import FIXED_H_GRADIENTS, LAPLACIAN_ESTIMATORS, evaluate
from tests.reference import reference_gradient, reference_laplacian
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]


def _varied_h(positions, h, rng):
    """h that varies by ±25% smoothly in space plus ±5% particle to particle."""
    smooth = 1.0 + 0.25 * np.sin(2 * np.pi * positions[:, 0])
    return h * smooth * rng.uniform(0.95, 1.05, positions.shape[0])


def _alone(positions, a):
    """Positions reordered so that particle a comes first (the reference's target)."""
    order = np.concatenate([[a], np.delete(np.arange(positions.shape[0]), a)])
    return order


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
def test_per_particle_h_matches_the_reference_at_each_targets_own_h(dim, kernel, rng):
    # given a disordered box with an h per particle
    positions, n_targets, volumes, h = _random_box(dim, rng)
    hs = _varied_h(positions, h, rng)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions @ np.ones(dim))
    # when every estimator runs with the per-particle h
    est = evaluate(positions, n_targets, volumes, values, [kernel], hs,
                   gradients=FIXED_H_GRADIENTS, laplacians=LAPLACIAN_ESTIMATORS)  # fmt: skip
    # then each target's estimate is the scalar-h reference at its own h_a
    for a in range(0, n_targets, max(1, n_targets // 12)):
        order = _alone(positions, a)
        args = (positions[order], 1, volumes[order], values[order], kernel, hs[a])
        for name in FIXED_H_GRADIENTS:
            want = reference_gradient(name, *args)[0]
            got = est.gradients[kernel.label][name][a]
            assert np.max(np.abs(got - want)) <= 1e-12 * max(np.max(np.abs(want)), 1.0), name
        for name in LAPLACIAN_ESTIMATORS:
            want = reference_laplacian(name, *args)[0]
            got = est.laplacians[kernel.label][name][a]
            assert abs(got - want) <= 1e-9 * max(abs(want), 1.0), name


def test_a_constant_h_array_gives_the_scalar_bits(rng):
    # given one box, evaluated once with a scalar h and once with that h per particle
    positions, n_targets, volumes, h = _random_box(3, rng)
    values = np.sin(3.0 * positions[:, 0])
    for gradients in (("standard", "difference", "symmetric"), FIXED_H_GRADIENTS):
        scalar = evaluate(positions, n_targets, volumes, values, KERNELS, h, gradients,
                          LAPLACIAN_ESTIMATORS)  # fmt: skip
        array = evaluate(positions, n_targets, volumes, values, KERNELS,
                         np.full(positions.shape[0], h), gradients, LAPLACIAN_ESTIMATORS)
        # then every estimate is bit for bit the same
        for kernel in KERNELS:
            for name in gradients:
                np.testing.assert_array_equal(array.gradients[kernel.label][name],
                                              scalar.gradients[kernel.label][name])
            for name in LAPLACIAN_ESTIMATORS:
                np.testing.assert_array_equal(array.laplacians[kernel.label][name],
                                              scalar.laplacians[kernel.label][name])


@pytest.mark.parametrize("name", ["corrected", "rk1"])
def test_corrected_forms_reproduce_linear_fields_with_varying_h(name, rng):
    # given a linear field on a disordered box with h varying by ±25%
    positions, n_targets, volumes, h = _random_box(3, rng)
    hs = _varied_h(positions, h, rng)
    slope = np.array([0.7, -1.3, 2.1])
    values = 0.4 + positions @ slope
    est = evaluate(positions, n_targets, volumes, values, KERNELS, hs, (name, "difference"))
    for kernel in KERNELS:
        # then the first-order consistent forms are exact to round-off
        got = est.gradients[kernel.label][name]
        assert np.max(np.abs(got - slope)) <= 1e-12 * np.max(np.abs(slope)), kernel.label
        # and the difference form of a constant field is zero
    const = evaluate(positions, n_targets, volumes, np.full(positions.shape[0], 3.0), KERNELS,
                     hs, ("difference",))  # fmt: skip
    for kernel in KERNELS:
        assert np.max(np.abs(const.gradients[kernel.label]["difference"])) <= 1e-12


def test_h_must_be_positive_and_one_per_particle(rng):
    positions, n_targets, volumes, h = _random_box(2, rng)
    values = np.zeros(positions.shape[0])
    bad = np.full(positions.shape[0], h)
    bad[3] = -h
    with pytest.raises(ValueError, match="positive"):
        evaluate(positions, n_targets, volumes, values, KERNELS, bad)
    with pytest.raises(ValueError, match="one value per particle"):
        evaluate(positions, n_targets, volumes, values, KERNELS, np.full(5, h))


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_the_pair_symmetric_pass_with_varying_h_matches_the_reference(dim, rng):
    # given a disordered box with h varying ±25% in space and ±5% particle to particle
    positions, n_targets, volumes, h = _random_box(dim, rng)
    hs = _varied_h(positions, h, rng)
    values = np.cos(2.5 * positions[:, 0] - 0.3) + positions @ np.linspace(0.2, 0.6, dim)
    basic = ("standard", "difference", "symmetric")
    # when only the basic forms are asked (each pair visited once, each side at its own h)
    pairs = evaluate(positions, n_targets, volumes, values, KERNELS, hs, basic)
    # and when the general pass computes them beside the others (each target walks alone)
    general = evaluate(positions, n_targets, volumes, values, KERNELS, hs, FIXED_H_GRADIENTS)
    # then both agree to round-off, neighbour counts included
    np.testing.assert_array_equal(pairs.neighbour_count, general.neighbour_count)
    for kernel in KERNELS:
        for name in basic:
            want = general.gradients[kernel.label][name]
            got = pairs.gradients[kernel.label][name]
            assert np.abs(got - want).max() <= 1e-13 * np.abs(want).max(), name
    # and each target's estimate is the scalar-h reference at its own h_a
    for a in range(0, n_targets, max(1, n_targets // 8)):
        order = _alone(positions, a)
        args = (positions[order], 1, volumes[order], values[order], KERNELS[0], hs[a])
        for name in basic:
            want = reference_gradient(name, *args)[0]
            got = pairs.gradients[KERNELS[0].label][name][a]
            assert np.abs(got - want).max() <= 1e-12 * max(np.abs(want).max(), 1.0), name
