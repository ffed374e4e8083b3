"""Kernels: normalisation, derivatives, boundary smoothness and Fourier transforms."""

import math
import re
import warnings
from fractions import Fraction

import numpy as np
import pytest
from scipy import integrate, special

from sphstudy.core.kernels import available_kernels, get_kernel

from .conftest import ALL_KERNELS, kernel_by_name

SURFACE = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}


def _radial_integral(kernel, dim, integrand):
    """∫_0^κ integrand(q) dq split at the kernel's pieces, to full precision."""
    edges = [float(p.lo) for p in kernel.pieces] + [kernel.kappa] if kernel.pieces else [
        0.0, kernel.kappa]  # fmt: skip
    with warnings.catch_warnings():
        # quad warns when it reaches round-off before epsabs=1e-15; that is the point
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        return sum(
            integrate.quad(integrand, a, b, epsabs=1e-15, epsrel=1e-14, limit=400)[0]
            for a, b in zip(edges[:-1], edges[1:], strict=True)
        )


@pytest.mark.parametrize("name", ALL_KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_integrates_to_one(name, dim):
    # given a kernel normalised in d dimensions
    kernel = kernel_by_name(name)
    # when its d-dimensional integral is taken by quadrature
    total = _radial_integral(kernel, dim, lambda q: SURFACE[dim] * q ** (dim - 1)
                             * kernel.w(np.array(q), dim))  # fmt: skip
    # then it is one
    assert abs(total - 1.0) < 1e-12


def _parse_exact(text):
    """'10/(7π)' -> (10/7, 1); '2/3' -> (2/3, 0); '1/π' -> (1, 1)."""
    match = re.fullmatch(r"(\d+)/(?:\((\d+)π\)|(π)|(\d+))", text)
    num = int(match.group(1))
    if match.group(2):
        return Fraction(num, int(match.group(2))), 1
    if match.group(3):
        return Fraction(num), 1
    return Fraction(num, int(match.group(4))), 0


@pytest.mark.parametrize("name", [n for n in ALL_KERNELS if n != "gaussian"])
def test_exact_normalisation_string_matches_float(name):
    # given the exact rational-times-π form of each normalisation
    kernel = get_kernel(name)
    for dim in (1, 2, 3):
        rational, pi_power = _parse_exact(kernel.normalisation_exact(dim))
        # then the float used in computation is its correctly rounded value
        assert float(rational) / math.pi**pi_power == pytest.approx(
            kernel.normalisation(dim), rel=1e-15
        )
        assert pi_power == (0 if dim == 1 else 1)


def test_known_normalisations():
    # given the textbook constants of the cubic spline and Wendland C2
    assert get_kernel("cubic").normalisation_exact(1) == "2/3"
    assert get_kernel("cubic").normalisation_exact(2) == "10/(7π)"
    assert get_kernel("cubic").normalisation_exact(3) == "1/π"
    assert get_kernel("wendland_c2").normalisation_exact(3) == "21/(16π)"
    assert get_kernel("quintic").normalisation_exact(1) == "1/120"


@pytest.mark.parametrize("name", ALL_KERNELS)
def test_derivative_matches_high_order_finite_difference(name):
    # given points away from the piece joins (where f is smooth)
    kernel = kernel_by_name(name)
    q = np.linspace(0.05, kernel.kappa - 0.05, 157)
    q = q[np.min(np.abs(q[:, None] - np.arange(0, 4)[None, :]), axis=1) > 0.02]
    step = 2e-3
    f = kernel.shape
    # when f' is estimated by the sixth-order central difference
    fd = (f(q + 3 * step) - 9 * f(q + 2 * step) + 45 * f(q + step) - 45 * f(q - step)
          + 9 * f(q - 2 * step) - f(q - 3 * step)) / (60 * step)  # fmt: skip
    # then it agrees with the analytic derivative to the difference's truncation error
    assert np.max(np.abs(fd - kernel.dshape(q))) < 1e-11 * max(1.0, np.max(np.abs(f(q))))


def _measured_beta(kernel):
    """Boundary smoothness read off f(κ − t) ~ C t^(β+1) by a log-log slope.

    Polynomial pieces are evaluated exactly (Fractions), so even t^8 ~ 1e-24 is
    resolved; a kernel whose value does not go to zero at κ has β = −1.
    """
    t = (Fraction(1, 1000), Fraction(1, 2000))
    if kernel.is_gaussian:
        values = [abs(float(kernel.shape(np.array(kernel.kappa - float(x))))) for x in t]
    else:
        last = kernel.pieces[-1]
        values = [abs(float(sum(c * (last.hi - x) ** i for i, c in enumerate(last.coeffs))))
                  for x in t]  # fmt: skip
    slope = math.log(values[0] / values[1]) / math.log(2.0)
    return round(slope) - 1


@pytest.mark.parametrize("name", ALL_KERNELS + ["poly1", "poly8"])
def test_reported_beta_equals_measured_boundary_smoothness(name):
    kernel = kernel_by_name(name)
    assert _measured_beta(kernel) == kernel.beta


def test_poly_family_beta_and_seed_kernel():
    # the seed's "10th-order polynomial kernel, beta = 4" is poly5
    assert get_kernel("poly5").beta == 4
    assert [get_kernel(f"poly{n}").beta for n in (1, 2, 3)] == [0, 1, 2]


@pytest.mark.parametrize("name", ALL_KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_fourier_transform_is_one_at_zero(name, dim):
    assert abs(kernel_by_name(name).fourier(np.array([0.0]), dim)[0] - 1.0) < 1e-14


@pytest.mark.parametrize("name", ALL_KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_fourier_transform_matches_direct_integration(name, dim):
    # given the defining Hankel integrals, integrated adaptively by scipy
    kernel = kernel_by_name(name)
    sigma = kernel.normalisation(dim)
    for s in (0.3, 2.0, 7.5, 25.0):
        if dim == 1:
            def f(q, s=s):
                return 2 * sigma * kernel.shape(np.array(q)) * math.cos(s * q)
        elif dim == 2:
            def f(q, s=s):
                return 2 * math.pi * sigma * kernel.shape(np.array(q)) * q * special.j0(s * q)
        else:
            def f(q, s=s):
                return 4 * math.pi * sigma * kernel.shape(np.array(q)) * q * math.sin(s * q) / s
        direct = _radial_integral(kernel, dim, f)
        # then the kernel's transform agrees to 1e-13
        assert abs(kernel.fourier(np.array([s]), dim)[0] - direct) < 1e-13


@pytest.mark.parametrize("name", ["cubic", "quintic"])
def test_bspline_closed_form_matches_quadrature(name):
    # given the 1D B-spline closed form sinc^p(s/2) and the generic quadrature
    kernel = get_kernel(name)
    s = np.linspace(0.0, 60.0, 301)
    assert np.max(np.abs(kernel.fourier(s, 1) - kernel._fourier_quadrature(s, 1))) < 1e-13


@pytest.mark.parametrize("name", ["cubic", "wendland_c4", "poly5"])
@pytest.mark.parametrize("dim", [1, 3])
def test_integration_by_parts_matches_quadrature_at_large_s(name, dim):
    kernel = get_kernel(name)
    s = np.linspace(40.0, 400.0, 37)
    diff = kernel._fourier_by_parts(s, dim) - kernel._fourier_quadrature(s, dim)
    assert np.max(np.abs(diff)) < 1e-13


def test_wide_gaussian_transform_is_the_untruncated_one():
    # truncation at kappa = 8 changes the transform by ~exp(-64)
    kernel = get_kernel("gaussian", kappa=8.0)
    s = np.linspace(0, 8, 33)
    for dim in (1, 2, 3):
        assert np.max(np.abs(kernel.fourier(s, dim) - np.exp(-s * s / 4))) < 1e-14


def test_complex_step_derivative_of_transform():
    kernel = get_kernel("wendland_c2")
    for dim in (1, 3):
        s = np.array([0.7, 3.0, 60.0])
        deriv = kernel.fourier(s + 1e-30j, dim).imag / 1e-30
        step = 1e-4
        f = kernel.fourier
        fd = (-f(s + 2 * step, dim) + 8 * f(s + step, dim) - 8 * f(s - step, dim)
              + f(s - 2 * step, dim)) / (12 * step)  # fmt: skip
        assert np.max(np.abs(deriv - fd)) < 1e-9


@pytest.mark.parametrize("bad", ["cubic2", "poly0", "poly13", "poly99", "", "Gaussian", 3])
def test_unknown_kernel_names_the_allowed_values(bad):
    with pytest.raises(ValueError, match="allowed|must be a string"):
        get_kernel(bad)


def test_kappa_only_for_gaussian():
    with pytest.raises(ValueError, match="kappa applies only"):
        get_kernel("cubic", kappa=3.0)
    with pytest.raises(ValueError, match=r"kappa must be a number in \[1, 10\]"):
        get_kernel("gaussian", kappa=0.5)
    assert "cubic" in available_kernels()


def test_dim_four_is_refused():
    with pytest.raises(ValueError, match=r"dim must be one of \(1, 2, 3\)"):
        get_kernel("cubic").table(4)


@pytest.mark.parametrize("name", ALL_KERNELS)
def test_second_derivative_is_the_derivative_of_the_first(name):
    # given points inside each piece (off the piece edges) and past the support
    kernel = kernel_by_name(name)
    q = np.linspace(0.013, kernel.kappa - 0.013, 97)
    q = q[np.all(np.abs(q[:, None] - [float(p.lo) for p in kernel.pieces] + [0.0]) > 2e-3,
                 axis=1)] if kernel.pieces else q  # fmt: skip
    step = 1e-5
    # when f'' is compared with a central difference of f'
    central = (kernel.dshape(q + step) - kernel.dshape(q - step)) / (2 * step)
    # then they agree to the difference's truncation error
    np.testing.assert_allclose(kernel.d2shape(q), central, rtol=1e-6, atol=1e-7)
    # and f'' vanishes past κ, and σ_d f'' is d²w/dq²
    assert kernel.d2shape(np.array([kernel.kappa + 0.1]))[0] == 0.0
    np.testing.assert_allclose(kernel.d2w_dq2(q, 3), kernel.normalisation(3) * kernel.d2shape(q))


def test_the_gaussian_second_derivative_is_4q2_minus_2_times_the_kernel():
    # given the Gaussian exp(−q²) cut at κ = 3, by hand f'' = (4q² − 2) exp(−q²)
    kernel = get_kernel("gaussian", kappa=3.0)
    q = np.array([0.0, 0.5, 1.0, 2.9, 3.1])
    expected = np.where(q < 3.0, (4 * q**2 - 2) * np.exp(-(q**2)), 0.0)
    np.testing.assert_allclose(kernel.d2shape(q), expected, rtol=1e-15, atol=0)


@pytest.mark.parametrize(("dim", "h"), [(1, 0.37), (3, 2.5)])
def test_dimensional_kernel_integrates_to_one_at_any_h(dim, h):
    # given the cubic spline and a smoothing length other than 1
    kernel = get_kernel("cubic")
    # when W(r, h) = h^-d w(r/h) is integrated over its support in physical units
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        total = sum(integrate.quad(lambda r: SURFACE[dim] * r ** (dim - 1)
                                   * float(kernel.W(r, h, dim)), a * h, b * h, epsrel=1e-13)[0]
                    for a, b in ((0.0, 1.0), (1.0, 2.0)))  # fmt: skip
    # then it is 1, and W(0, h) is w(0) / h^d
    assert total == pytest.approx(1.0, rel=1e-11)
    assert float(kernel.W(0.0, h, dim)) == pytest.approx(float(kernel.w(0.0, dim)) / h**dim,
                                                         rel=1e-15)  # fmt: skip


def test_the_polynomial_family_describes_its_order_as_twice_n():
    # given (4 − q²)^n, a polynomial of degree 2n
    for n in (1, 5, 12):
        # then its description names that order
        assert f"order {2 * n}," in get_kernel(f"poly{n}").description


@pytest.mark.parametrize("kappa", [0.99, 10.5])
def test_gaussian_truncation_outside_one_to_ten_is_refused(kappa):
    # given a cut radius outside the documented range [1, 10] (its ends accepted)
    assert get_kernel("gaussian", kappa=1.0).kappa == 1.0
    assert get_kernel("gaussian", kappa=10.0).kappa == 10.0
    # then it is refused with the range named
    with pytest.raises(ValueError, match=r"\[1, 10\]"):
        get_kernel("gaussian", kappa=kappa)


def test_the_polynomial_family_ends_at_order_twelve():
    # given the family's stated range n = 1..12, then its last member is a kernel
    assert get_kernel("poly12").kappa == 2.0 and "n = 1..12" in available_kernels()[-1]


@pytest.mark.parametrize("name", ALL_KERNELS)
@pytest.mark.parametrize("dim", [1, 3])
def test_the_compiled_operators_table_is_the_kernel(name, dim):
    # given the plain arrays the numba passes evaluate a kernel from
    kernel = kernel_by_name(name)
    table = kernel.table(dim)
    q = np.linspace(0.0, kernel.kappa, 203, endpoint=False)
    if kernel.is_gaussian:
        # then the Gaussian is named by its kind and support alone (its shape is compiled in)
        assert table.kappa == kernel.kappa and list(table.edges) == [0.0, kernel.kappa]
        return
    # when each piece's Taylor coefficients about its centre are summed (Horner, numpy)
    piece = np.searchsorted(table.edges, q, side="right") - 1
    x = q - table.centres[piece]
    f, df = np.zeros_like(q), np.zeros_like(q)
    for j in reversed(range(table.coef.shape[1])):
        f = f * x + table.coef[piece, j]
        df = df * x + table.dcoef[piece, j]
    # then they are f and f' of the kernel's exact pieces, and the norm is σ_d
    assert np.max(np.abs(f - kernel.shape(q))) <= 1e-14 * float(kernel.shape(0.0))
    assert np.max(np.abs(df - kernel.dshape(q))) <= 1e-13 * float(np.max(np.abs(kernel.dshape(q))))
    assert table.norm == kernel.normalisation(dim) and table.edges[-1] == kernel.kappa


def test_the_truncated_gaussian_is_zero_beyond_its_support_and_jumps_by_exp_minus_kappa2():
    # given the Gaussian cut at κ = 3 (the default) and at κ = 2.5
    for kappa, jump in ((3.0, 1.2340980408667956e-04), (2.5, 1.9304541362277093e-03)):
        kernel = get_kernel("gaussian", kappa=kappa)
        beyond = np.array([kappa, kappa + 1e-9, 1.5 * kappa, 10.0])
        # then f, f' and f'' vanish at and beyond κ, and f(κ⁻)/f(0) is exp(−κ²)
        assert not np.any(kernel.shape(beyond)) and not np.any(kernel.dshape(beyond))
        assert not np.any(kernel.d2shape(beyond))
        assert kernel.truncation_jump == pytest.approx(jump, rel=1e-15)
        assert float(kernel.shape(np.nextafter(kappa, 0.0))) == pytest.approx(jump, rel=1e-14)

