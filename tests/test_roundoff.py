"""Round-off floors: the residual against the exact lattice value, float32 against float64.

Model: lattice positions are rounded to the working precision, an absolute error
~ε L in every separation (L the box, ≥ λ), i.e. a relative error ε L/h in each
kernel gradient.  The ``difference`` form sums (A_b − A_a)∇W, terms of the size
of the result, so its floor is ~ε L/h ∝ ε (h/λ)^-1 at a fixed number of
wavelengths; the ``standard`` form sums A_b ∇W, terms 1/(kh) times larger than
the result that cancel, so its floor is ~ε (L/h)/(kh) ∝ ε (h/λ)^-2.  Both scale
with ε, so float32's floor is float64's times ε₃₂/ε₆₄ = 2^29.
"""

import math

import numpy as np
import pytest

from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box
from sphstudy.particles.case import build_periodic_set, evaluate_set

CUBIC = get_kernel("cubic")
H_OVER_LAMBDA = (1e-2, 1e-3, 1e-4)


def _floors(dtype):
    """Lattice residual of standard and difference along h/λ (1D, Δx/h = 0.5, one λ)."""
    out = {"standard": [], "difference": []}
    for h_over_lambda in H_OVER_LAMBDA:
        geom = size_box(1, 0.5, h_over_lambda, CUBIC.kappa)
        assert geom.wavelengths == 1
        pset = build_periodic_set(geom, 0.0, dtype=dtype)
        res = evaluate_set(pset, [CUBIC], PlaneWave(geom.wave_vector), tuple(out), (),
                           "nominal", dtype, perfect_lattice=True)  # fmt: skip
        for name in out:
            out[name].append(res["kernels"][CUBIC.label]["gradient"][name]["lattice_residual"])
    return {name: np.array(v) for name, v in out.items()}


@pytest.fixture(scope="module")
def floors():
    return {"float64": _floors(np.float64), "float32": _floors(np.float32)}


def _slope(values):
    return float(np.polyfit(np.log(H_OVER_LAMBDA), np.log(values), 1)[0])


def test_lattice_residual_is_round_off_at_moderate_resolution():
    # given a perfect 3D lattice, where theory gives every estimate exactly
    geom = size_box(3, 0.5, 0.1, CUBIC.kappa)
    pset = build_periodic_set(geom, 0.0)
    # when the closed-form estimators are evaluated in float64
    res = evaluate_set(pset, [CUBIC], PlaneWave(geom.wave_vector),
                       ("standard", "shepard", "corrected"), (), "nominal", perfect_lattice=True)
    # then each differs from its exact lattice value, particle by particle, by round-off
    for name, norms in res["kernels"][CUBIC.label]["gradient"].items():
        assert norms["lattice_residual"] < 1e-14, name
        assert norms["l2"] > 1e-3  # while the error itself is not small


def test_floors_follow_the_round_off_model_slopes(floors):
    # then in both precisions the difference floor rises as (h/λ)^-1, standard as (h/λ)^-2
    for precision, f in floors.items():
        assert -1.3 < _slope(f["difference"]) < -0.7, precision
        assert -2.4 < _slope(f["standard"]) < -1.6, precision


def test_float32_floor_is_float64_floor_times_the_epsilon_ratio(floors):
    # given the same boxes in both precisions
    expected = np.finfo(np.float32).eps / np.finfo(np.float64).eps  # 2^29
    ratio = floors["float32"]["difference"] / floors["float64"]["difference"]
    # then the floors differ by ε₃₂/ε₆₄ to within a factor of 3 (the constant of a
    # random accumulation is not exact) at every resolution
    assert np.all(np.abs(np.log10(ratio / expected)) < math.log10(3.0)), ratio / expected


def test_standard_form_cancellation_costs_one_over_kh(floors):
    # the standard floor exceeds the difference floor by ~1/(kh), growing as h/λ falls
    f = floors["float64"]
    gain = f["standard"] / f["difference"]
    kh = 2 * math.pi * np.array(H_OVER_LAMBDA)
    assert np.all(np.diff(gain) > 0)
    assert -1.4 < float(np.polyfit(np.log(kh), np.log(gain), 1)[0]) < -0.6
