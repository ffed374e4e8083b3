"""The h forms (gather, scatter, mean_h, mean_kernel) against dense references and theory.

The reference writes each form's pair kernel from its definition on dense pair
arrays (tests/reference.py), sharing nothing with the passes; the two passes (the
general one and the pair-symmetric one of the basic estimators) must agree with it
and with each other, and the corrected forms must stay first-order consistent.
"""

import numpy as np
import pytest

from sphstudy.core.estimators import H_FORMS
from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from tests.reference import reference_gradient
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]
BASIC = ("standard", "difference", "symmetric")
ESTIMATORS = ("standard", "difference", "symmetric", "shepard", "corrected", "rk1")


def _graded_h(positions, h, amplitude=0.3):
    """h varying smoothly by ±``amplitude`` along x, as on a graded box."""
    return h * (1.0 + amplitude * np.sin(2 * np.pi * positions[:, 0]))


@pytest.mark.parametrize("form", H_FORMS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_each_form_matches_its_dense_reference(form, dim, rng):
    # given a disordered box with an h per particle
    positions, n_targets, volumes, h = _random_box(dim, rng)
    hs = _graded_h(positions, h)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions @ np.ones(dim))
    for kernel in KERNELS:
        # when the general pass and the pair-symmetric pass evaluate the form
        general = evaluate(positions, n_targets, volumes, values, [kernel], hs,
                           ("standard", "difference", "symmetric", "corrected", "shepard"),
                           h_form=form).gradients[kernel.label]  # fmt: skip
        symmetric = evaluate(positions, n_targets, volumes, values, [kernel], hs, BASIC,
                             h_form=form).gradients[kernel.label]  # fmt: skip
        # then both are the reference, written from the form's definition (Shepard's
        # needs W itself, not only ∇W, at the form's pair h)
        for name in ("standard", "difference", "symmetric", "corrected", "shepard"):
            want = reference_gradient(name, positions, n_targets, volumes, values, kernel,
                                      (form, hs))  # fmt: skip
            scale = max(np.max(np.abs(want)), 1.0)
            assert np.max(np.abs(general[name] - want)) <= 1e-12 * scale, (kernel.name, name)
            if name in BASIC:
                assert np.max(np.abs(symmetric[name] - want)) <= 1e-12 * scale, name


def test_the_forms_differ_where_h_varies_and_the_symmetric_ones_conserve(rng):
    # given a periodic-free disordered box with a varying h
    positions, n_targets, volumes, h = _random_box(3, rng)
    hs = _graded_h(positions, h)
    values = np.sin(3.0 * positions[:, 0] + 1.0)
    # when every form evaluates the standard gradient
    grads = {form: evaluate(positions, n_targets, volumes, values, KERNELS[:1], hs,
                            ("standard",), h_form=form).gradients["cubic"]["standard"]
             for form in H_FORMS}  # fmt: skip
    # then no two forms agree (each is a different kernel of the pair)
    for i, a in enumerate(H_FORMS):
        for b in H_FORMS[i + 1:]:
            assert np.max(np.abs(grads[a] - grads[b])) > 1e-6, (a, b)
    # and with every particle a target, a symmetrised kernel gives ∇W_ab = −∇W_ba, so
    # Σ_a V_a Σ_b V_b ∇W_ab = 0 (the momentum-conserving property), but gather does not
    n = positions.shape[0]
    ones = np.ones(n)
    residual = {}
    for form in H_FORMS:
        s = evaluate(positions, n, volumes, ones, KERNELS[:1], hs, ("standard",),
                     h_form=form).gradients["cubic"]["standard"]  # fmt: skip
        residual[form] = np.abs(volumes @ s).max() / (volumes @ np.abs(s).sum(axis=1))
    assert residual["mean_h"] < 1e-13 and residual["mean_kernel"] < 1e-13
    assert residual["gather"] > 1e-6 and residual["scatter"] > 1e-6


@pytest.mark.parametrize("form", H_FORMS)
@pytest.mark.parametrize("name", ["corrected", "rk1"])
def test_first_order_forms_reproduce_linear_fields_for_every_form(form, name, rng):
    # given a jittered box whose spacing and h are graded along x (a = 0.4)
    n = 12
    xi = (np.indices((n, n, n)).reshape(3, -1).T + 0.5) / n
    xi += 0.1 / n * rng.standard_normal(xi.shape)
    positions = xi.copy()
    positions[:, 0] = xi[:, 0] - 0.4 / (2 * np.pi) * np.cos(2 * np.pi * xi[:, 0])
    spacing = (1 + 0.4 * np.sin(2 * np.pi * xi[:, 0])) / n
    hs = 1.3 * np.cbrt(spacing / n**2)
    volumes = spacing / n**2
    inside = np.all((positions > 0.35) & (positions < 0.65), axis=1)
    order = np.concatenate([np.flatnonzero(inside), np.flatnonzero(~inside)])
    positions, hs, volumes = positions[order], hs[order], volumes[order]
    slope = np.array([1.5, -2.0, 0.5])
    values = positions @ slope + 3.0
    # when the estimator runs in the form
    est = evaluate(positions, int(inside.sum()), volumes, values, KERNELS, hs, (name,),
                   h_form=form)  # fmt: skip
    # then the gradient is the slope to round-off
    for kernel in KERNELS:
        err = np.abs(est.gradients[kernel.label][name] - slope).max()
        assert err < 1e-12, (kernel.name, err)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("form", H_FORMS)
def test_with_one_h_every_form_gives_the_gather_bits(form, dtype, rng):
    # given a box with one h for every particle, in either precision
    positions, n_targets, volumes, h = _random_box(3, rng)
    values = np.sin(3.0 * positions[:, 0])
    # when each form evaluates every estimator (the general pass runs the form's code)
    gather = evaluate(positions, n_targets, volumes, values, KERNELS, h, ESTIMATORS, dtype=dtype)
    other = evaluate(positions, n_targets, volumes, values, KERNELS, h, ESTIMATORS, h_form=form,
                     dtype=dtype)  # fmt: skip
    # then the bits are those of the gather form
    for kernel in KERNELS:
        for name in ESTIMATORS:
            assert np.array_equal(other.gradients[kernel.label][name],
                                  gather.gradients[kernel.label][name]), name


def test_an_unknown_form_is_refused_naming_the_allowed_ones(rng):
    positions, n_targets, volumes, h = _random_box(2, rng)
    with pytest.raises(ValueError, match="unknown h_form 'gathered'.*mean_kernel"):
        evaluate(positions, n_targets, volumes, np.zeros(len(positions)), KERNELS, h,
                 ("standard",), h_form="gathered")  # fmt: skip


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_both_passes_give_the_same_grad_h_gradient(dim, rng):
    # given a box with a varying h and some ∇h per target
    positions, n_targets, volumes, h = _random_box(dim, rng)
    hs = _graded_h(positions, h) * rng.uniform(0.97, 1.03, positions.shape[0])
    values = np.sin(3.0 * positions[:, 0] + 1.0) + positions[:, -1]
    grad_h = rng.standard_normal((n_targets, dim))
    # when standard_gradh runs alone (the pair-symmetric pass) and beside shepard (general)
    alone = evaluate(positions, n_targets, volumes, values, KERNELS, hs, ("standard_gradh",),
                     grad_h=grad_h)  # fmt: skip
    fused = evaluate(positions, n_targets, volumes, values, KERNELS, hs,
                     ("standard_gradh", "shepard"), grad_h=grad_h)  # fmt: skip
    # then the two implementations of Σ V A [∇W + ∂W/∂h ∇h] agree to round-off
    for kernel in KERNELS:
        a = alone.gradients[kernel.label]["standard_gradh"]
        b = fused.gradients[kernel.label]["standard_gradh"]
        assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max(), kernel.name
