"""Lattice stability: kernel criteria, linear theory of the pressure force, the dynamic check."""

import math

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.stability import (
    GROWTH_THRESHOLD,
    dispersion,
    linear_growth_rate,
    pairing,
    swegle,
    tensile_run,
)

CUBIC = get_kernel("cubic")


@pytest.mark.parametrize("name", ["cubic", "quintic", "wendland_c4", "poly5", "gaussian"])
def test_second_derivative_is_the_derivative_of_the_first(name):
    # given a kernel's exact f' and the new f''
    kernel = get_kernel(name)
    q = np.linspace(0.01, kernel.kappa - 0.01, 4001)
    step = 1e-6
    # when f' is differenced centrally away from the knots
    fd = (kernel.dshape(q + step) - kernel.dshape(q - step)) / (2 * step)
    knots = [float(p.lo) for p in kernel.pieces[1:]]
    away = np.all([np.abs(q - k) > 2 * step for k in knots], axis=0) if knots else True
    # then they agree to the differencing error
    np.testing.assert_allclose(kernel.d2shape(q)[away], fd[away], atol=1e-6)


def test_cubic_inflection_point_sets_the_swegle_sign():
    # given the cubic spline, whose f'' = -3 + 4.5 q changes sign at q = 2/3
    # then W'' at the neighbour distance is negative inside and positive outside
    assert swegle(CUBIC, 0.6) < 0 < swegle(CUBIC, 0.7)
    assert swegle(CUBIC, 1.0) == pytest.approx(2.0 / 3.0 * 1.5)  # σ₁ f''(1) = (2/3)(1.5)


def test_dispersion_has_the_sound_speed_and_the_zigzag_limits():
    # given the linearised lattice
    for form in ("symmetric", "standard"):
        # when P₀ = 0, long waves are sound waves: ω² → c²k²
        k = np.array([1e-3])
        assert dispersion(CUBIC, 0.5, 0.0, form, k, sound_speed=2.0)[0] == pytest.approx(
            4.0 * k[0] ** 2, rel=1e-5)
    # and the zig-zag mode k = π/Δx feels no sound speed (the density does not change)
    zig = np.array([math.pi])
    a = dispersion(CUBIC, 1.0, -0.3, "symmetric", zig, sound_speed=1.0)
    b = dispersion(CUBIC, 1.0, -0.3, "symmetric", zig, sound_speed=5.0)
    assert a == pytest.approx(b, rel=1e-12) and a[0] < 0


@pytest.mark.parametrize("form", ["symmetric", "standard"])
@pytest.mark.parametrize("name,dx_over_h", [("cubic", 1.0), ("cubic", 0.8),
                                            ("wendland_c2", 0.6), ("quintic", 1.2)])
def test_measured_growth_rate_is_the_linear_theory_rate(name, dx_over_h, form):
    # given a lattice in tension, perturbed by 1e-6 Δx
    kernel = get_kernel(name)
    # when it moves under the SPH pressure force
    run = tensile_run(kernel, dx_over_h, -0.5, form)
    # then the disorder grows, at the fastest linear rate of the box within 8%
    # (the measured slope starts while slower modes still contribute)
    assert run.unstable
    assert run.rate_measured == pytest.approx(run.rate_predicted, rel=0.08)


def test_dynamic_check_finds_tensile_instability_where_swegle_predicts_it():
    # given the cubic spline in mild tension (P₀ = -0.1 ρ₀c²), symmetric force (the
    # standard form's rates are 1/√2 of these, too slow to cross the threshold in
    # the same window at Δx/h = 0.8; the rate test above covers that form)
    for dx_over_h in (0.4, 0.5, 0.6, 0.8, 1.0, 1.2):  # 0.7 is marginal: W'' ≈ 0.1
        # when the perturbed lattice is evolved for 20 Δx/c
        run = tensile_run(CUBIC, dx_over_h, -0.1, "symmetric")
        # then it is unstable exactly where W''(Δx) > 0 (outside the inflection point)
        assert run.unstable == (swegle(CUBIC, dx_over_h) > 0), (dx_over_h, run)


def test_compression_pairs_only_kernels_with_negative_fourier_lobes():
    # given compression (P₀ = +0.5 ρ₀c²) at Δx/h = 0.6, where W''(Δx) < 0 for both kernels
    poly5, wendland = get_kernel("poly5"), get_kernel("wendland_c2")
    assert swegle(poly5, 0.6) < 0 and swegle(wendland, 0.45) < 0
    # when each lattice is evolved
    # then poly5, whose Fourier transform goes negative within the lattice's
    # wavenumbers, pairs; Wendland C2, whose transform is positive, does not
    assert pairing(poly5, 1, 0.6) < 0 and tensile_run(poly5, 0.6, 0.5, "symmetric").unstable
    assert pairing(wendland, 1, 0.45) > 0
    run = tensile_run(wendland, 0.45, 0.5, "symmetric")
    assert not run.unstable and run.rate_predicted == 0.0


def test_stable_lattice_keeps_its_disorder_bounded():
    # given a compressed Wendland lattice, linearly stable
    assert linear_growth_rate(get_kernel("wendland_c4"), 0.8, 0.5, "symmetric", 64) == 0.0
    # when evolved, then its disorder stays within a small factor of the start
    run = tensile_run(get_kernel("wendland_c4"), 0.8, 0.5, "symmetric")
    assert run.growth < GROWTH_THRESHOLD / 10


def test_box_too_small_for_the_support_is_refused():
    with pytest.raises(ValueError, match="half the box"):
        tensile_run(CUBIC, 0.1, -0.1, "symmetric", n=16)


def test_theory_stability_prints_the_criteria_the_module_computes():
    import json
    import subprocess
    import sys

    # given the command-line view of the diagnostics
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "theory", "--kernel", "cubic",
                           "--stability", "--format", "json"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = {r["dx_over_h"]: r for r in json.loads(proc.stdout)["rows"]}
    # then each number is the library's, e.g. Swegle's sign flips between 0.6 and 0.7
    assert rows[0.6]["h3_W2_at_dx"] == pytest.approx(swegle(CUBIC, 0.6))
    assert rows[0.6]["h3_W2_at_dx"] < 0 < rows[0.7]["h3_W2_at_dx"]
    assert rows[1.0]["growth_tension_symmetric"] == pytest.approx(
        linear_growth_rate(CUBIC, 1.0, -0.1, "symmetric", 64))
