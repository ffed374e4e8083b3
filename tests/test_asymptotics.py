"""The paper's leading-order asymptotics against the exact lattice sums and the computation.

Tolerances come from measured behaviour (numbers quoted beside each): convergence
rates are checked at the finest pair, where the measured rate is within the quoted
distance of the predicted one and that distance halves per halving of Δx/h or kh.
"""

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy import stats

from sphstudy.core import asymptotics as asy
from sphstudy.core import theory
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box
from sphstudy.particles.case import build_periodic_set, evaluate_set

SHIPPED = ["cubic", "quintic", "wendland_c2", "wendland_c4", "poly5", "gaussian"]
KH = 0.05  # small enough that kh-corrections (O((kh)²)) are below every tolerance here


def _exact_discretisation(kernel, dx_over_h, kh=KH):
    """theory's exact signed relative discretisation error of the 1D standard gradient."""
    gh = theory.real_space_sums(kernel, 1, dx_over_h, np.array([kh])).gh[0]
    return (gh - kernel.fourier(np.array([kh]), 1)[0] * kh) / kh


def _rate(x, y):
    return math.log(y[0] / y[1]) / math.log(x[0] / x[1])


# ----------------------------------------------------------------- smoothing
@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("name", SHIPPED)
def test_smoothing_series_error_falls_like_the_next_term(name, dim):
    # given the exact 1 − Ŵ(kh) of the kernel's Fourier transform at kh = 0.4 and 0.2
    kernel = get_kernel(name)
    kh = np.array([0.4, 0.2])
    exact = 1.0 - kernel.fourier(kh, dim)
    for terms in (1, 2):
        # when the Taylor series keeps `terms` terms
        series = asy.smoothing_series(kernel, dim, kh, terms)
        rel = np.abs(series / exact - 1.0)
        # then its relative error falls like the first dropped term, (kh)^(2 terms):
        # measured rates 2.00-2.02 (terms 1) and 3.99-4.03 (terms 2) over all kernels and d
        assert _rate(kh, rel) == pytest.approx(2 * terms, abs=0.05)
    # and the normalised L2 part is |1 − Ŵ| times the rms of cos, as theory's
    assert asy.smoothing_error(kernel, dim, kh, terms=4) == pytest.approx(
        np.abs(exact) * math.sqrt(0.5), rel=1e-6)


def test_smoothing_moments_are_exact_rationals_with_the_known_angular_factors():
    # given the cubic spline, whose 1D second moment is 1/3 by hand (∫q²w = 2σ₁∫q²f)
    moments = {d: asy.smoothing_moments("cubic", d, 2) for d in (1, 2, 3)}
    # then they are exact Fractions, μ₂ = 1/3 in 1D
    assert moments[1][0] == Fraction(1, 3)
    assert all(isinstance(m, Fraction) for ms in moments.values() for m in ms)
    # and in d dimensions μ₂ is the radial second moment over d (∫x² = ∫|q|²/d)
    k = get_kernel("cubic")
    x, w = np.polynomial.legendre.leggauss(60)
    for d in (2, 3):
        radial = 0.0
        for lo, hi in ((0, 1), (1, 2)):
            q = lo + (x + 1) * (hi - lo) / 2
            radial += np.sum(w * (hi - lo) / 2 * q**2 * k.w(q, d) * q ** (d - 1))
        surface = 2 * np.pi if d == 2 else 4 * np.pi
        assert float(moments[d][0]) == pytest.approx(surface * radial / d, rel=1e-13)


@pytest.mark.parametrize("name", ["cubic", "quintic", "wendland_c2", "wendland_c4", "poly5"])
def test_integration_by_parts_gives_the_papers_smoothing_term(name):
    # given a kernel continuous at its support edge
    m2 = asy.smoothing_moments(name, 1, 1)[0]
    # then ∫ q³ w′ dq = −3 M₂ exactly
    third = asy.derivative_third_moment(name)
    assert third == -3 * m2
    # and the paper's h²A‴/6 ∫s³W′ds, with A‴ = −k²A′, is the series' leading term (kh)²M₂/2
    kh = np.array([0.1, 0.3])
    assert np.allclose(-(kh**2) / 6 * float(third), asy.smoothing_series(name, 1, kh, 1),
                       rtol=1e-15)  # fmt: skip


def test_truncated_gaussian_keeps_the_boundary_term_of_the_integration_by_parts():
    # given the Gaussian cut at κ = 3 (it jumps there by σ₁e^{−9})
    kernel = get_kernel("gaussian")
    m2 = asy.smoothing_moments(kernel, 1, 1)[0]
    edge = kernel.normalisation(1) * math.exp(-9.0)
    # then the classical ∫ q³ w′ misses the δ at ±κ: it is −3M₂ + 2κ³ w(κ⁻)
    assert asy.derivative_third_moment(kernel) == pytest.approx(-3 * m2 + 2 * 27 * edge,
                                                                rel=1e-12)  # fmt: skip


# ----------------------------------------------------------------- 1D Euler–Maclaurin
def _generic(kernel, m):
    """Δx/h = κ/(6m + 0.3): every breakpoint's lattice offset θ fixed along m = 1, 2, 4, ..."""
    return kernel.kappa / (6 * m + 0.3)


# expected rate of (leading EM / exact − 1): the gap to the next nonzero order
NEXT_GAP = {"cubic": (1, 1), "quintic": (1, 1), "wendland_c2": (1, 2), "wendland_c4": (1, 2),
            "poly5": (1, 2), "gaussian": (1, 2)}  # (generic, aligned)  # fmt: skip


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("aligned", [False, True])
def test_leading_euler_maclaurin_term_approaches_the_exact_sum_at_the_next_orders_rate(name,
                                                                                       aligned):
    # given two fine lattices along the aligned (2κ/(2n+1)) or a generic sequence, with
    # the interior breakpoints at the same offsets θ on both
    kernel = get_kernel(name)
    dx = ([float(asy.aligned_dx_over_h(kernel, n)) for n in (23, 47)] if aligned
          else [_generic(kernel, m) for m in (4, 8)])  # fmt: skip
    # when the leading term alone predicts theory's exact discretisation part
    rel = [abs(float(asy.discretisation_series_1d(kernel, d, KH, terms=1))
               / _exact_discretisation(kernel, d) - 1.0) for d in dx]  # fmt: skip
    # then the ratio tends to 1 (measured |ratio − 1| ≤ 0.084 at the finer one) ...
    assert rel[1] < 0.1
    # ... at the rate of the next nonzero order: measured 0.98-1.17 where the gap is 1,
    # 2.00-2.05 where it is 2 (every odd Bernoulli factor vanishes at θ = 0 and ½)
    expected = NEXT_GAP[name][aligned]
    assert _rate(dx, rel) == pytest.approx(expected, abs=0.2)


@pytest.mark.parametrize("name", ["cubic", "quintic", "wendland_c2", "wendland_c4",
                                  "wendland_c6", "poly5", "poly2"])  # fmt: skip
def test_full_euler_maclaurin_series_is_the_exact_lattice_sum_for_polynomial_kernels(name):
    # given polynomial pieces, for which the series converges for kΔx < 2π
    kernel = get_kernel(name)
    dx = [0.7, 0.37, float(asy.aligned_dx_over_h(kernel, 3)), _generic(kernel, 8)]
    for d in dx:
        for kh in (0.05, 0.3):
            # when every order is summed
            full = float(asy.discretisation_series_1d(kernel, d, kh, terms=None))
            # then it is theory's exact sum to round-off (measured ≤ 1.2e-15)
            assert full == pytest.approx(_exact_discretisation(kernel, d, kh), abs=1e-14)


def test_truncated_gaussian_series_with_its_floor_matches_the_exact_sum():
    # given the Gaussian at Δx/h with the support edge off the lattice (κ/Δ = n + ½)
    kernel = get_kernel("gaussian")
    for n in (10, 15, 23, 47):
        d = kernel.kappa / (n + 0.5)
        # then floor + the asymptotic series to order 12 is the exact sum
        # (measured ≤ 6e-14 at Δx/h = 0.29; the neglected aliasing e^{−π²/Δ²} is smaller)
        assert float(asy.discretisation_series_1d(kernel, d, KH, terms=None)) == pytest.approx(
            _exact_discretisation(kernel, d), abs=1e-13)
    # and the floor alone is what is left as Δx/h → 0: −2 sin(kκh) w(κ)/(kh)
    floor = -2 * math.sin(KH * 3) * kernel.normalisation(1) * math.exp(-9) / KH
    assert float(asy.discretisation_series_1d(kernel, 0.01, KH, terms=1)) == pytest.approx(floor)


def test_l2_discretisation_part_has_theorys_normalisation():
    # given a 1D box and theory's prediction for it
    kernel = get_kernel("wendland_c4")
    geom = size_box(1, 0.5, 0.05, kernel.kappa)
    pred = theory.predict(kernel, geom)
    kh = float(np.linalg.norm(geom.wave_vector) * geom.h)
    # then the full series gives its l2_discretisation_standard
    assert float(asy.discretisation_error_1d(kernel, 0.5, kh, terms=None)) == pytest.approx(
        pred["l2_discretisation_standard"], rel=1e-10)
    # and arrays broadcast
    out = asy.discretisation_error_1d("cubic", np.array([[0.5], [0.25]]), np.array([0.1, 0.2]))
    assert out.shape == (2, 2)


# ----------------------------------------------------------------- predicted orders
# (generic power, setting breakpoints), (aligned power, setting breakpoints)
ORDERS = {
    "cubic": ((3, (1.0, 2.0)), (3, (1.0,))),
    "quintic": ((5, (1.0, 2.0, 3.0)), (5, (1.0, 2.0))),
    "wendland_c2": ((4, (0.0, 2.0)), (4, (0.0, 2.0))),
    "wendland_c4": ((6, (0.0, 2.0)), (6, (0.0, 2.0))),
    "wendland_c6": ((8, (0.0, 2.0)), (8, (0.0, 2.0))),
    "poly5": ((5, (2.0,)), (6, (2.0,))),
    "poly3": ((3, (2.0,)), (4, (2.0,))),
    "poly2": ((2, (2.0,)), (2, (2.0,))),
    "poly1": ((1, (2.0,)), (2, (2.0,))),
}


@pytest.mark.parametrize("name", list(ORDERS))
def test_predicted_leading_orders(name):
    # the support edge alone gives β+1 generic; aligned, β+2 for even β (B̃_{β+1}(½) = 0)
    # and β+1 for odd β; an interior piece edge with a jump in f^(p) gives p off θ = 0, ½;
    # odd powers q^p of f at q = 0 give p+1
    for aligned, (power, setters) in zip((False, True), ORDERS[name], strict=True):
        lead = asy.leading_order_1d(name, aligned)
        assert lead.power == power
        assert lead.breakpoints == setters


def test_quintic_aligned_order_cycles_with_n():
    # given the quintic's interior breakpoints at q = 1, 2: θ = (2n+1)/6 and (2n+1)/3 mod 1
    lead = asy.leading_order_1d("quintic", aligned=True)
    # then every third aligned lattice (n ≡ 1 mod 3: θ = ½ and 0) has order 6, the rest 5
    assert dict(lead.along) == {n: 6 if n % 3 == 1 else 5 for n in range(1, 13)}
    # and the exact sums show it: slopes 5.03 (n = 11, 23) and 6.00 (n = 10, 22)
    kernel = get_kernel("quintic")
    for pair, power in (((11, 23), 5), ((10, 22), 6)):
        dx = [float(asy.aligned_dx_over_h(kernel, n)) for n in pair]
        slope = _rate(dx, [abs(_exact_discretisation(kernel, d)) for d in dx])
        assert slope == pytest.approx(power, abs=0.1)


def test_truncated_gaussian_order_is_its_floor_then_one_or_two():
    generic = asy.leading_order_1d("gaussian", aligned=False)
    aligned = asy.leading_order_1d("gaussian", aligned=True)
    assert generic.power == aligned.power == 0
    assert generic.per_breakpoint == {3.0: 1} and aligned.per_breakpoint == {3.0: 2}


@pytest.mark.parametrize("name", ["cubic", "wendland_c2", "wendland_c4", "poly5"])
def test_predicted_orders_are_the_exact_sums_slopes(name):
    # given theory's exact sums along the aligned and a generic sequence (θ fixed)
    kernel = get_kernel(name)
    for aligned in (False, True):
        dx = ([float(asy.aligned_dx_over_h(kernel, n)) for n in (23, 47)] if aligned
              else [_generic(kernel, m) for m in (4, 8)])  # fmt: skip
        slope = _rate(dx, [abs(_exact_discretisation(kernel, d)) for d in dx])
        # then their slope is the predicted power (measured within 0.05 of it)
        assert slope == pytest.approx(asy.leading_order_1d(kernel, aligned).power, abs=0.1)


def test_multi_d_discretisation_is_marked_as_not_derived():
    assert asy.DISCRETISATION_MULTI_D is None
    assert "no Euler–Maclaurin derivation" in asy.__doc__


# ----------------------------------------------------------------- disorder
def test_hessian_integral_of_the_cubic_by_hand():
    # w₁″ = −2 + 3q on [0, 1] and 2 − q on [1, 2]: 2(1 + 1/3) = 8/3
    assert asy.hessian_square_integral("cubic", 1) == (Fraction(8, 3), 0)
    rational, pi_power = asy.hessian_square_integral("cubic", 3)
    assert pi_power == 1 and rational > 0


@pytest.mark.parametrize("dim", [1, 3])
@pytest.mark.parametrize("name", ["cubic", "quintic", "wendland_c4", "gaussian"])
def test_lattice_hessian_sum_tends_to_its_integral(name, dim):
    # given the lattice sum of ‖∇∇w‖² at Δx/h = 0.1 and 0.05 (1D) or 0.4 and 0.2 (3D)
    ref = asy.disorder_coefficient(name, dim)
    dx = (0.1, 0.05) if dim == 1 else (0.4, 0.2)
    diffs = [abs(asy.disorder_coefficient(name, dim, dx_over_h=d) / ref - 1.0) for d in dx]
    # then it approaches the integral (measured ≤ 6.2e-3 at the coarser, ≤ 1.6e-3 finer)
    assert diffs[1] < 2e-3 and diffs[1] <= diffs[0]


def _measured(kernel, dim, dx_over_h, h_over_lambda, sigma, seeds):
    geom = size_box(dim, dx_over_h, h_over_lambda, kernel.kappa)
    wave = PlaneWave(geom.wave_vector)
    values = []
    for seed in range(seeds):
        result = evaluate_set(build_periodic_set(geom, sigma, seed), [kernel], wave,
                              gradients=("standard",))  # fmt: skip
        values.append(result["kernels"][kernel.label]["gradient"]["standard"]["l2"])
    return geom, np.array(values)


def _check_disorder(name, dim, dx_over_h, h_over_lambda, sigma, seeds):
    # given sphstudy's own standard-gradient error on jittered lattices over seeds
    kernel = get_kernel(name)
    geom, values = _measured(kernel, dim, dx_over_h, h_over_lambda, sigma, seeds)
    kh = float(np.linalg.norm(geom.wave_vector) * geom.h)
    # when the model (lattice coefficient at this Δx/h) is added in quadrature to the
    # exact deterministic error (uncorrelated with it at first order)
    random = float(asy.disorder_error(kernel, dim, sigma, dx_over_h, kh, lattice=True))
    deterministic = theory.predict(kernel, geom)["l2_standard"]
    assert random > 3 * deterministic  # the regime where the disorder term dominates
    model = math.hypot(random, deterministic)
    # then the seeds' mean agrees within its 99% Student interval
    half = stats.t.ppf(0.995, seeds - 1) * values.std(ddof=1) / math.sqrt(seeds)
    assert abs(values.mean() - model) <= half, (values.mean(), model, half)
    # and the interval is tight enough to mean something (measured 1.9-7.4% of the model)
    assert half < 0.08 * model


@pytest.mark.parametrize(("name", "dx_over_h"), [("cubic", 0.25), ("cubic", 0.5),
                                                 ("wendland_c4", 0.25), ("quintic", 0.3)])
def test_disorder_model_matches_jittered_1d_lattices(name, dx_over_h):
    # σ/Δx = 0.02, h/λ = 0.01 (kh = 0.063): measured mean/model − 1 = +1.6% (cubic, 0.25),
    # −2.8% (cubic, 0.5), −0.1% (wendland_c4), +2.8% (quintic); standard errors 1.7-2.5%,
    # so each within 1.4 of its own.  The continuum coefficient alone would be 3.8% (cubic
    # 0.25) and 13% (cubic 0.5) low: the lattice sum of ‖∇∇w‖² is what a finite Δx/h has
    _check_disorder(name, 1, dx_over_h, 0.01, 0.02, seeds=16)


def test_disorder_model_matches_a_jittered_3d_lattice():
    # 40³ particles, Δx/h = 0.5, h/λ = 0.05, σ/Δx = 0.1, ~0.7 s a seed: measured −0.55%,
    # standard error 0.47%; the deterministic part (0.0105) is 13% of the random (0.079)
    _check_disorder("cubic", 3, 0.5, 0.05, 0.1, seeds=6)


def test_disorder_error_is_linear_in_sigma_and_scales_as_the_report_says():
    c = asy.disorder_coefficient("cubic", 1)
    out = asy.disorder_error("cubic", 1, np.array([0.01, 0.02]), 0.5, 0.1)
    assert np.allclose(out, c * np.array([0.01, 0.02]) * 0.5**1.5 / 0.1, rtol=1e-15)
    with pytest.raises(ValueError, match="standard"):
        asy.disorder_error("cubic", 1, 0.01, 0.5, 0.1, estimator="corrected")
