r"""Leading-order asymptotics of the SPH gradient error, beside :mod:`sphstudy.core.theory`'s sums.

:mod:`sphstudy.core.theory` gives the *exact* perfect-lattice error of the ``standard``
gradient of :math:`A = A_0\sin(\mathbf k\cdot\mathbf x)`; this module gives the
*asymptotic* analysis of Quinlan, Basa & Lastiwka (2006), so that a figure can show
where the expansions hold and where they break.  Every error is normalised as the
report's: :math:`\sqrt{\sum_a V_a|e_a|^2/\sum_a V_a}/(A_0|\mathbf k|)`, so a relative
amplitude error ε of the ``cos(k·x_a)`` pattern is reported as :math:`|\varepsilon|`
times the rms of :math:`\cos(\mathbf k\cdot\mathbf x_a)`, :math:`1/\sqrt2` (argument
``rms``; :func:`sphstudy.core.theory.predict` uses the box's exact mean, ½ unless 2k aliases).
Lengths are in units of h: ``kh`` = |k|h, ``dx_over_h`` = Δx/h.

**Smoothing** (:func:`smoothing_error`, any d): the Taylor series of
:math:`1-\hat W(kh)` in the even directional moments of w.

**Discretisation, 1D** (:func:`discretisation_error_1d`, :func:`leading_order_1d`):
the generalised Euler–Maclaurin formula for a piecewise-smooth, compactly supported
integrand, one series per breakpoint of the kernel (piece edges, q = 0, the
support edge ±κ), with periodic Bernoulli polynomials; at an edge midway between
particles only the even ones survive (the "second Euler–Maclaurin formula").
For polynomial kernels the series converges to the exact lattice sum for
kΔx < 2π (``terms=None``), which the tests check to round-off.

**Discretisation, 2D and 3D:** the paper gives no Euler–Maclaurin derivation for a
spherical support on a square or cubic lattice (the support edge cuts the lattice
along a curve, so the breakpoint series becomes a lattice-point problem in a ball),
and neither does this module: :data:`DISCRETISATION_MULTI_D` is ``None`` and says
so; :mod:`sphstudy.core.theory`'s exact sums are the only prediction there.

**Disorder** (:func:`disorder_error`, any d): the variance of the first-order
response of the ``standard`` gradient to independent Gaussian displacements,
:math:`C\,(\sigma/\Delta x)(\Delta x/h)^{d/2+1}/(kh)`.

References
----------
Quinlan, Basa & Lastiwka, "Truncation error in mesh-free particle methods",
IJNME 66 (2006) 2064.  Quinlan, Lastiwka & Basa, "Analysis of discretisation error
in SPH" (2005).  Ralston, *A First Course in Numerical Analysis* (1965), §4.4
(Euler–Maclaurin).  Abramowitz & Stegun 23.1 (Bernoulli polynomials, their
Fourier series 23.1.16–17).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cache, lru_cache

import numpy as np
from scipy import special

from sphstudy.core.kernels import Kernel, get_kernel, poly_deriv, poly_integral, poly_mul
from sphstudy.core.theory import lattice_vectors

__all__ = [
    "DISCRETISATION_MULTI_D",
    "LeadingOrder",
    "smoothing_moments",
    "smoothing_series",
    "smoothing_error",
    "derivative_third_moment",
    "discretisation_series_1d",
    "discretisation_error_1d",
    "leading_order_1d",
    "aligned_dx_over_h",
    "disorder_coefficient",
    "disorder_error",
    "hessian_square_integral",
]

RMS_COS = math.sqrt(0.5)

DISCRETISATION_MULTI_D = None
"""No asymptotic discretisation prediction in 2D/3D: the paper derives Euler–Maclaurin
for the uniform 1D lattice only, and none is given here (use :mod:`sphstudy.core.theory`)."""


def _kernel(kernel) -> Kernel:
    return kernel if isinstance(kernel, Kernel) else get_kernel(kernel)


def _kappa_exact(k: Kernel) -> Fraction:
    return k.pieces[-1].hi if k.pieces else Fraction(k.kappa)


# ================================================================ smoothing
def _angular_factor(dim: int, n: int) -> Fraction:
    """⟨(k̂·q̂)^{2n}⟩ over the unit sphere: 1 (d=1), C(2n,n)/4ⁿ (d=2), 1/(2n+1) (d=3)."""
    if dim == 1:
        return Fraction(1)
    if dim == 2:
        return Fraction(math.comb(2 * n, n), 4**n)
    return Fraction(1, 2 * n + 1)


def _radial_integral(k: Kernel, power: int):
    """∫_0^κ q^power f(q) dq: exact Fraction for polynomial pieces, float for the Gaussian."""
    if k.is_gaussian:
        a = (power + 1) / 2
        return 0.5 * math.gamma(a) * float(special.gammainc(a, k.kappa**2))
    qpow = (Fraction(0),) * power + (Fraction(1),)
    return sum(poly_integral(poly_mul(p.coeffs, qpow), p.lo, p.hi) for p in k.pieces)


def smoothing_moments(kernel, dim: int, n_max: int) -> list:
    r"""Even moments :math:`\mu_{2n}=\int(\hat{\mathbf k}\cdot\mathbf q)^{2n}w\,d^dq`, n ≤ n_max.

    For a radial kernel :math:`\mu_{2n} = c_{d,n}\int |\mathbf q|^{2n} w_d\,d^dq` with the
    angular factor :math:`c_{1,n}=1`, :math:`c_{2,n}=\binom{2n}{n}/4^n`,
    :math:`c_{3,n}=1/(2n+1)`, and since :math:`S_d\sigma_d = 1/\int_0^\kappa q^{d-1}f\,dq`,

    .. math::

        \mu_{2n} = c_{d,n}\,\frac{\int_0^\kappa q^{2n+d-1} f(q)\,dq}
                                {\int_0^\kappa q^{d-1} f(q)\,dq},

    an exact :class:`~fractions.Fraction` for polynomial kernels (no π survives);
    floats (regularised incomplete gamma functions) for the truncated Gaussian.
    In 1D :math:`\mu_2 = M_2 = \int q^2 w\,dq`.
    """
    k = _kernel(kernel)
    base = _radial_integral(k, dim - 1)
    return [_angular_factor(dim, n) * _radial_integral(k, 2 * n + dim - 1) / base
            if not k.is_gaussian else
            float(_angular_factor(dim, n)) * _radial_integral(k, 2 * n + dim - 1) / base
            for n in range(1, n_max + 1)]  # fmt: skip


def smoothing_series(kernel, dim: int, kh, terms: int = 1) -> np.ndarray:
    r"""Signed relative smoothing error :math:`1-\hat W(kh)` by its Taylor series.

    .. math::

        1 - \hat W(s) = \sum_{n\ge1} (-1)^{n+1}\,\frac{\mu_{2n}\,s^{2n}}{(2n)!}
                      = \frac{\mu_2}{2}s^2 - \frac{\mu_4}{24}s^4 + \dots,
        \qquad s = kh,

    from :math:`\hat W(s) = \int w\,e^{-is\hat{\mathbf k}\cdot\mathbf q}d^dq` (odd moments
    vanish by symmetry).  ``terms`` is the number of terms kept (1: the leading one).
    The series converges for every s (compact support); the truncation error after
    ``terms`` terms is the next term's order, :math:`s^{2\,\mathrm{terms}+2}`.
    """
    s = np.asarray(kh, dtype=float)
    mu = smoothing_moments(kernel, dim, terms)
    out = np.zeros(s.shape)
    for n, m in enumerate(mu, start=1):
        out = out + (-1) ** (n + 1) * float(m) * s ** (2 * n) / math.factorial(2 * n)
    return out


def smoothing_error(kernel, dim: int, kh, terms: int = 1, rms: float = RMS_COS) -> np.ndarray:
    r"""Normalised L2 smoothing part: :math:`|1-\hat W(kh)|\cdot\mathrm{rms}` by the Taylor series.

    Same normalisation as ``l2_smoothing`` of :func:`sphstudy.core.theory.predict`.  Leading
    term :math:`(kh)^2\mu_2/2` (1D: :math:`(kh)^2 M_2/2`), which is the paper's
    :math:`h^2 A'''/6\int s^3 W'(s)\,ds` (Quinlan et al. 2006) after integration by
    parts, :math:`\int s^3W'\,ds = -3\int s^2 W\,ds = -3h^2M_2` for a kernel continuous
    at κ (:func:`derivative_third_moment`), s in units of h; with :math:`A''' = -k^2A'`
    the two agree in magnitude (the paper's sign follows its orientation of W′; here
    :math:`\langle A'\rangle - A' = -\tfrac{A'''}{6}\int s^3W'(s)\,ds` for
    :math:`\langle A'\rangle = \int A(x-s)W'(s)\,ds`).

    Parameters
    ----------
    kernel : Kernel or str
    dim : {1, 2, 3}
    kh : array_like
        |k|h, dimensionless.
    terms : int
        Taylor terms kept.
    rms : float
        rms of cos(k·x_a) over the particles (1/√2).

    Returns
    -------
    ndarray, the shape of ``kh``: dimensionless normalised L2 error.
    """
    return np.abs(smoothing_series(kernel, dim, kh, terms)) * rms


def derivative_third_moment(kernel):
    r""":math:`\int_{-\kappa}^{\kappa} q^3\,w_1'(q)\,dq` (1D, classical w′ in the support).

    Integration by parts, :math:`\int q^3 w'\,dq = [q^3 w]_{-\kappa}^{\kappa} - 3\int q^2 w\,dq
    = 2\kappa^3 w(\kappa^-) - 3M_2`, so it equals :math:`-3M_2` for every kernel that is
    continuous at κ, and the paper's smoothing error
    :math:`\tfrac{h^2A'''}{6}\int q^3 W'` is :math:`-\tfrac{h^2A'''}{2}M_2`:
    for :math:`A=\sin kx`, relative :math:`(kh)^2M_2/2` in magnitude.  The truncated
    Gaussian keeps the boundary term (its distributional derivative has a δ at ±κ,
    which the continuum smoothing includes and the classical integral does not).
    Exact Fraction (polynomial kernels) or float (Gaussian, Gauss–Legendre).
    """
    k = _kernel(kernel)
    if k.is_gaussian:
        x, wts = np.polynomial.legendre.leggauss(80)
        q = (x + 1) * k.kappa / 2
        return float(2 * np.sum(wts * k.kappa / 2 * q**3 * k.dw_dq(q, 1)))
    sigma = 1 / (2 * _radial_integral(k, 0))  # σ₁, exact
    cube = (Fraction(0),) * 3 + (Fraction(1),)
    return 2 * sigma * sum(poly_integral(poly_mul(poly_deriv(p.coeffs), cube), p.lo, p.hi)
                           for p in k.pieces)


# ================================================================ Bernoulli
@cache
def _bernoulli_numbers(n: int) -> tuple:
    """B_0..B_n (B_1 = −1/2), exact."""
    b = [Fraction(1)]
    for m in range(1, n + 1):
        b.append(-sum(math.comb(m + 1, j) * b[j] for j in range(m)) / (m + 1))
    return tuple(b)


@cache
def _bernoulli_poly(p: int) -> tuple:
    """Coefficients of B_p(x), lowest power first, exact."""
    b = _bernoulli_numbers(p)
    return tuple(math.comb(p, j) * b[p - j] for j in range(p + 1))


def _bernoulli_exact(p: int, theta: Fraction) -> Fraction:
    """Periodic B̃_p(θ) exactly (B̃_1 = 0 at integers: the mean of its jump)."""
    t = theta - math.floor(theta)
    if p == 1 and t == 0:
        return Fraction(0)
    return sum(c * t**j for j, c in enumerate(_bernoulli_poly(p)))


def _bernoulli_over_factorial(p: int, theta: np.ndarray) -> np.ndarray:
    r""":math:`\tilde B_p(\theta)/p!` in floats.

    p ≤ 8: the polynomial on [0, 1); p > 8: its Fourier series
    :math:`-2\sum_{n\ge1}\cos(2\pi n\theta - p\pi/2)/(2\pi n)^p` (A&S 23.1.16–17),
    60 terms (tail below 60^{-8} of the first).
    """
    t = np.asarray(theta, dtype=float) % 1.0
    if p <= 8:
        coef = [float(c) / math.factorial(p) for c in _bernoulli_poly(p)]
        out = np.polynomial.polynomial.polyval(t, coef)
        if p == 1:
            out = np.where(t == 0.0, 0.0, out)
        return out
    n = np.arange(1, 61)[:, None]
    return -2.0 * np.sum(np.cos(2 * np.pi * n * t.ravel() - p * np.pi / 2)
                         / (2 * np.pi * n) ** p, axis=0).reshape(t.shape)  # fmt: skip


# ================================================================ 1D breakpoints
@dataclass(frozen=True)
class _Breaks:
    """Breakpoints c of w₁(u) = σ₁ f(|u|) on the signed line and the jumps of its derivatives."""

    points: tuple  # c, Fraction (polynomial) or float (Gaussian)
    jumps: dict  # c -> function p -> jump of w^(p) at c (Fraction or float)
    exact: bool


def _signed_pieces(k: Kernel):
    """w₁ on the signed line as exact polynomial pieces (a, b, coeffs in u)."""
    sigma = 1 / (2 * _radial_integral(k, 0))
    out = []
    for p in k.pieces:
        coeffs = tuple(sigma * c for c in p.coeffs)
        out.append((p.lo, p.hi, coeffs))
        mirrored = tuple(c * (-1) ** i for i, c in enumerate(coeffs))  # f(−u)
        out.append((-p.hi, -p.lo, mirrored))
    return out


def _peval_deriv(coeffs, order: int, x) -> Fraction:
    c = coeffs
    for _ in range(order):
        c = poly_deriv(c)
    return sum(a * x**i for i, a in enumerate(c))


@cache
def _breaks(k: Kernel) -> _Breaks:
    if k.is_gaussian:
        kap = float(k.kappa)
        sigma = k.normalisation(1)

        def inside(p, u):  # w^(p)(u) = σ (−1)^p H_p(u) e^{−u²}
            coef = np.zeros(p + 1)
            coef[p] = 1.0
            return sigma * (-1) ** p * np.polynomial.hermite.hermval(u, coef) * math.exp(-u * u)

        jumps = {kap: lambda p: -inside(p, kap), -kap: lambda p: inside(p, -kap)}
        return _Breaks((-kap, kap), jumps, False)
    pieces = _signed_pieces(k)
    points = sorted({a for a, _, _ in pieces} | {b for _, b, _ in pieces})
    jumps = {}
    for c in points:
        right = [co for a, _, co in pieces if a == c]
        left = [co for _, b, co in pieces if b == c]

        def jump(p, c=c, right=right, left=left):
            r = _peval_deriv(right[0], p, c) if right else Fraction(0)
            lft = _peval_deriv(left[0], p, c) if left else Fraction(0)
            return r - lft

        jumps[c] = lru_cache(maxsize=None)(jump)
    return _Breaks(tuple(points), jumps, True)


def _max_derivative(k: Kernel) -> int | None:
    """Highest p with a possible jump of w^(p) (polynomial degree), None for the Gaussian."""
    return None if k.is_gaussian else max(len(p.coeffs) for p in k.pieces) - 1


# ================================================================ 1D Euler–Maclaurin
def _level_present(k: Kernel, m: int, c, theta) -> np.ndarray | bool:
    """Whether level m (power Δ^{m+1}) of breakpoint c can be nonzero: structure and B̃."""
    br = _breaks(k)
    # J_m(G)(c) = Σ_l C(m,l) φ_l(c) J[w^(m−l+1)](c), φ_l(0) = 0 for even l
    structural = any(br.jumps[c](m - l + 1) != 0 for l in range(m + 1) if c != 0 or l % 2 == 1)
    if not structural:
        return False
    scale = 2.0 / (2 * np.pi) ** (m + 1)
    return np.abs(_bernoulli_over_factorial(m + 1, theta)) > 1e-9 * scale


def discretisation_series_1d(kernel, dx_over_h, kh, terms: int | None = 1) -> np.ndarray:
    r"""Signed relative discretisation error of the 1D ``standard`` gradient by Euler–Maclaurin.

    On the perfect 1D lattice :math:`x_b = x_a + j\Delta x` the ``standard`` estimate of
    :math:`A_0\sin kx` is :math:`A_0\cos(kx_a)\,g`, with (units of h, :math:`\Delta=\Delta x/h`,
    :math:`s=kh`, :math:`w' = dw_1(|u|)/du`)

    .. math:: gh = \Delta\sum_{j} G(j\Delta),\qquad G(u) = -\sin(su)\,w'(u),
              \qquad \int G\,du = s\hat W(s).

    Poisson summation and repeated integration by parts on each smooth piece give the
    generalised Euler–Maclaurin formula for a compactly supported, piecewise-smooth G
    with breakpoints c and jumps :math:`J_m(c) = G^{(m)}(c^+) - G^{(m)}(c^-)`:

    .. math::

        \Delta\sum_j G(j\Delta) - \int G\,du
        = \sum_c \sum_{m\ge0} (-1)^m J_m(c)\,\Delta^{m+1}
          \frac{\tilde B_{m+1}(c/\Delta)}{(m+1)!},

    :math:`\tilde B_p` the periodic Bernoulli polynomial (from
    :math:`\sum_{n\ne0} e^{-2\pi i n\theta}(2\pi i n)^{-p} = (-1)^{p+1}\tilde B_p(\theta)/p!`).
    With G smooth at both ends of [a, b] and a, b on the lattice it is the classical
    formula, :math:`\sum_k B_{2k}\Delta^{2k}/(2k)!\,[G^{(2k-1)}]_a^b` (Ralston 1965);
    with an edge midway between particles, θ = ½, :math:`\tilde B_{2k+1}(\tfrac12)=0`
    and :math:`\tilde B_{2k}(\tfrac12) = -(1-2^{1-2k})B_{2k}`: the paper's second
    Euler–Maclaurin formula.  The jumps are :math:`J_m = \sum_l \binom ml
    \phi_l(c)\,[w^{(m-l+1)}](c)`, :math:`\phi_l = d^l(-\sin su)/du^l`, with the jumps of
    w's derivatives exact rationals from the pieces (breakpoints: every piece edge at
    ±q, q = 0 where f has odd powers of q, and ±κ).  G is even, so ±c contribute equally.

    The truncated Gaussian (β = −1) fits too: w jumps at ±κ (:math:`J_0 \ne 0`, order Δ¹,
    Δ² at θ = ½), and since the sum uses the classical w′ while :math:`\hat W` is the
    transform of the truncated kernel, the discretisation part also holds the
    Δ-independent floor :math:`-2\sin(s\kappa)\,w(\kappa^-)` (the δ at ±κ the sum never
    sees).  Omitted for it: the aliasing of the untruncated Gaussian,
    :math:`\sim e^{-\pi^2/\Delta^2}`, beyond all orders (below 1e-17 for Δ ≤ 0.5).

    Parameters
    ----------
    kernel : Kernel or str
    dx_over_h, kh : array_like, broadcast together
        Δx/h and |k|h.
    terms : int or None
        How many nonzero orders of Δx/h to keep, from the lowest present at that
        Δx/h (a level whose Bernoulli factors vanish there, as at θ = ½, is skipped;
        the Gaussian's floor counts as one).  None: every order until the series has
        converged (for polynomial kernels it converges to the exact lattice sum for
        kΔx < 2π; the Gaussian's is asymptotic and is cut at order 12).

    Returns
    -------
    ndarray: :math:`(gh - \hat W(s)s)/s`, the signed relative amplitude error (kh > 0).

    Notes
    -----
    Where a breakpoint with a jump of w itself (the Gaussian's ±κ) falls exactly on
    a particle, the formula takes the mean of the two sides, while the lattice sum
    takes whichever side round-off picks (:mod:`sphstudy.core.theory` counts only
    q < κ): the two then differ by :math:`\Delta\,|[G](\kappa)|`.
    """
    k = _kernel(kernel)
    delta, s = np.broadcast_arrays(np.asarray(dx_over_h, dtype=float), np.asarray(kh, dtype=float))
    if np.any(s <= 0) or np.any(delta <= 0):
        raise ValueError("kh and dx_over_h must be positive (the error is relative to kh)")
    if terms is None and np.any(s * delta >= 2 * np.pi):
        raise ValueError("terms=None sums a series that converges only for kΔx < 2π")
    br = _breaks(k)
    total = np.zeros(delta.shape)
    kept = np.zeros(delta.shape, dtype=int)
    if k.is_gaussian:  # the Δ⁰ floor from the δ at ±κ
        edge = float(k.normalisation(1)) * k.truncation_jump  # w(κ⁻)
        total = total - 2.0 * np.sin(s * k.kappa) * edge
        kept = kept + 1
    cap = 12 if k.is_gaussian else 400
    quiet = 0
    for m in range(cap):
        level = np.zeros(delta.shape)
        present = np.zeros(delta.shape, dtype=bool)
        for c in br.points:
            cf = float(c)
            theta = cf / delta
            on = _level_present(k, m, c, theta)
            if on is False:
                continue
            present |= on
            jm = np.zeros(delta.shape)
            for ll in range(m + 1):
                jw = br.jumps[c](m - ll + 1)
                if jw == 0 or (c == 0 and ll % 2 == 0):
                    continue
                phi = -(s**ll) * np.sin(s * cf + ll * np.pi / 2)
                jm = jm + math.comb(m, ll) * phi * float(jw)
            bern = _bernoulli_over_factorial(m + 1, theta)
            level = level + (-1) ** m * jm * delta ** (m + 1) * bern
        take = present & ((kept < terms) if terms is not None else True)
        total = total + np.where(take, level, 0.0)
        kept = kept + take
        if terms is not None and np.all(kept >= terms):
            break
        small = np.all(np.abs(level) <= 1e-17 * np.maximum(np.abs(total), 1e-300))
        quiet = quiet + 1 if small else 0
        if terms is None and not k.is_gaussian and m > (_max_derivative(k) or 0) + 2 and quiet > 2:
            break
    return total / s


def discretisation_error_1d(kernel, dx_over_h, kh, terms: int | None = 1,
                            rms: float = RMS_COS) -> np.ndarray:  # fmt: skip
    r"""Normalised L2 discretisation part of the 1D ``standard`` gradient, by Euler–Maclaurin.

    :math:`|\,\text{discretisation\_series\_1d}\,|\cdot\mathrm{rms}`, the normalisation of
    ``l2_discretisation_standard`` in :func:`sphstudy.core.theory.predict` (particles on the
    lattice, evaluation point on a particle).  See :func:`discretisation_series_1d`
    for the formula and ``terms``.  Returns a dimensionless array, broadcast shape of
    ``dx_over_h`` and ``kh``.
    """
    return np.abs(discretisation_series_1d(kernel, dx_over_h, kh, terms)) * rms


def aligned_dx_over_h(kernel, n) -> np.ndarray:
    """Δx/h = 2κ/(2n+1): the support edge midway between particles (θ = ½ at ±κ)."""
    return 2.0 * _kernel(kernel).kappa / (2 * np.asarray(n) + 1)


@dataclass(frozen=True)
class LeadingOrder:
    """Predicted power p of Δx/h in the 1D discretisation error as kh → 0.

    Attributes
    ----------
    power : int
        Lowest power of Δx/h with a nonzero coefficient (0 for the truncated Gaussian's
        floor).
    breakpoints : tuple of float
        The breakpoints |c| (units of h) that set it.
    per_breakpoint : dict
        |c| → its own lowest power (the Euler–Maclaurin part only).
    along : tuple
        Aligned only: (n, power) for Δx/h = 2κ/(2n+1), n = 1..12 (the interior
        breakpoints' θ cycle with n, so the power can change along the sequence).
    note : str
    """

    power: int
    breakpoints: tuple
    per_breakpoint: dict = field(default_factory=dict)
    along: tuple = ()
    note: str = ""


def _lead_at(k: Kernel, c, theta, generic: bool, m_cap: int = 40):
    """Lowest m+1 with a nonzero kh → 0 coefficient of breakpoint c ≥ 0, or None."""
    br = _breaks(k)
    for m in range(m_cap):
        # (G/s) → −u w'(u): J_m(u w')(c) = c [w^(m+1)](c) + m [w^(m)](c)
        j = c * br.jumps[c](m + 1) + m * br.jumps[c](m)
        if j == 0 or (not br.exact and abs(j) < 1e-300):
            continue
        if c == 0:
            bern = _bernoulli_exact(m + 1, Fraction(0))
        elif generic:
            bern = 1
        else:
            bern = _bernoulli_exact(m + 1, theta)
        if bern != 0:
            return m + 1
    return None


def leading_order_1d(kernel, aligned: bool) -> LeadingOrder:
    r"""The predicted power of Δx/h of the 1D discretisation error, and which breakpoint sets it.

    As kh → 0, :math:`G/s \to -u\,w'(u)`, whose jumps :math:`c[w^{(m+1)}](c) + m[w^{(m)}](c)`
    are exact; level m (power :math:`\Delta^{m+1}`) of a breakpoint c survives where that
    jump and :math:`\tilde B_{m+1}(c/\Delta)` are nonzero.  ``aligned=False`` (generic
    Δx/h): θ irrational at every c ≠ 0; at c = 0, θ = 0 and
    :math:`\tilde B_{m+1}(0) = B_{m+1}` vanishes for odd m+1 ≥ 3.  ``aligned=True``:
    Δx/h = 2κ/(2n+1), θ = ½ at ±κ and :math:`c(2n+1)/(2\kappa)` mod 1 at interior
    edges, evaluated exactly for n = 1..12; the power reported is the lowest along the
    sequence (``along`` lists each n).  Edge alone: β+1 generic; aligned β+2 for even
    β, β+1 for odd β (:math:`\tilde B_{\beta+1}(\tfrac12)\ne0`).  The truncated
    Gaussian's floor (power 0) comes first; its Euler–Maclaurin powers are in
    ``per_breakpoint``.
    """
    k = _kernel(kernel)
    br = _breaks(k)
    kappa = _kappa_exact(k) if br.exact else k.kappa
    cs = [c for c in br.points if c >= 0]
    note = ""
    if not aligned:
        per = {float(c): _lead_at(k, c, None, True) for c in cs}
        along = ()
    else:
        along_list, per = [], {}
        for n in range(1, 13):
            powers = {}
            for c in cs:
                theta = (Fraction(c) / Fraction(kappa)) * Fraction(2 * n + 1, 2) if br.exact \
                    else Fraction(2 * n + 1, 2)
                powers[float(c)] = _lead_at(k, c, theta, False)
            along_list.append((n, min(p for p in powers.values() if p is not None)))
            for c, p in powers.items():
                if p is not None:
                    per[c] = min(per.get(c, p), p)
        along = tuple(along_list)
        if len({p for _, p in along}) > 1:
            note = ("the power changes along the aligned sequence: "
                    "interior breakpoints' θ cycle with n")
    per = {c: p for c, p in per.items() if p is not None}
    low = min(per.values())
    setters = tuple(c for c, p in per.items() if p == low)
    if k.is_gaussian:
        return LeadingOrder(0, (float(k.kappa),), per, along,
                            "truncation floor −2 sin(kκh) w(κ) does not vanish as Δx/h → 0; "
                            + note)  # fmt: skip
    return LeadingOrder(low, setters, per, along, note)


# ================================================================ disorder
def hessian_square_integral(kernel, dim: int):
    r""":math:`I_d = \int \|\nabla\nabla w_d\|_F^2\,d^dq` (units of h).

    For a radial kernel the Hessian is :math:`f''\hat q\hat q^T + (f'/q)(I-\hat q\hat q^T)`
    times :math:`\sigma_d`, so :math:`\|\cdot\|_F^2 = \sigma_d^2[f''^2 + (d-1)(f'/q)^2]` and

    .. math:: I_d = \sigma_d^2 S_d \int_0^\kappa \big[f''^2 + (d-1)(f'/q)^2\big]\,q^{d-1}dq,
              \qquad \sigma_d^2S_d = \frac{1}{S_d(\int_0^\kappa q^{d-1}f)^2}.

    Returns ``(rational, pi_power)`` with :math:`I_d = \text{rational}\cdot\pi^{-\text{pi\_power}}`
    for polynomial kernels (exact; f′(0) = 0 makes f′/q a polynomial), a float for the
    Gaussian (classical derivatives inside κ, Gauss–Legendre) and for piecewise kernels
    in 2D (∫f′²/q over a piece off 0 holds a logarithm; Gauss–Legendre per piece).
    """
    k = _kernel(kernel)
    if k.is_gaussian:
        x, wts = np.polynomial.legendre.leggauss(120)
        q = (x + 1) * k.kappa / 2
        e = np.exp(-q * q)
        f2 = (4 * q * q - 2) * e
        f1q = -2 * e
        surface = {1: 2.0, 2: 2 * np.pi, 3: 4 * np.pi}[dim]
        integrand = (f2**2 + (dim - 1) * f1q**2) * q ** (dim - 1)
        return float(k.normalisation(dim) ** 2 * surface * np.sum(wts * k.kappa / 2 * integrand))
    a, p = {1: (2, 0), 2: (2, 1), 3: (4, 1)}[dim]
    total = Fraction(0)
    qpow = (Fraction(0),) * (dim - 1) + (Fraction(1),)
    for piece in k.pieces:
        d1 = poly_deriv(piece.coeffs)
        d2 = poly_deriv(d1)
        if piece.lo == 0 and d1[0] != 0:
            raise ValueError(f"{k.name}: f'(0) ≠ 0, the Hessian is singular at q = 0")
        f1q = d1[1:] or (Fraction(0),)  # f'/q, exact where f'(0) = 0 ...
        if piece.lo != 0:  # ... only the first piece starts at 0; elsewhere divide by q
            f1q = None
        integrand = poly_mul(poly_mul(d2, d2), qpow)
        total += poly_integral(integrand, piece.lo, piece.hi)
        if dim > 1:
            if f1q is not None:
                poly = poly_mul(poly_mul(f1q, f1q), qpow)
                total += (dim - 1) * poly_integral(poly, piece.lo, piece.hi)
            else:  # ∫ f'² q^{d−3} on [lo, hi], lo > 0: d = 3 polynomial, d = 2 has a log
                if dim == 3:
                    total += 2 * poly_integral(poly_mul(d1, d1), piece.lo, piece.hi)
                else:
                    return _hessian_square_numeric(k, dim)
    rational = total / (a * _radial_integral(k, dim - 1) ** 2)
    return rational, p


def _hessian_square_numeric(k: Kernel, dim: int) -> float:
    """∫‖∇∇w‖² by Gauss–Legendre on each piece (2D: f'²/q has a log over pieces off 0)."""
    total = 0.0
    x, wts = np.polynomial.legendre.leggauss(60)
    for piece in k.pieces:
        lo, hi = float(piece.lo), float(piece.hi)
        q = lo + (x + 1) * (hi - lo) / 2
        f1 = np.polynomial.polynomial.polyval(q, [float(c) for c in poly_deriv(piece.coeffs)])
        second = poly_deriv(poly_deriv(piece.coeffs))
        f2 = np.polynomial.polynomial.polyval(q, [float(c) for c in second])
        total += np.sum(wts * (hi - lo) / 2 * (f2**2 + (dim - 1) * (f1 / q) ** 2) * q ** (dim - 1))
    surface = {1: 2.0, 2: 2 * np.pi, 3: 4 * np.pi}[dim]
    return float(k.normalisation(dim) ** 2 * surface * total)


def _hessian_value(kernel, dim: int) -> float:
    out = hessian_square_integral(kernel, dim)
    if isinstance(out, tuple):
        rational, p = out
        return float(rational) / math.pi**p
    return float(out)


def _hessian_lattice(k: Kernel, dim: int, dx_over_h: float) -> float:
    r""":math:`(\Delta x/h)^d\sum_{\mathbf j}\|\nabla\nabla w_d(\rho_j)\|_F^2` (j = 0 too)."""
    rho = lattice_vectors(dim, dx_over_h, k.kappa)
    q = np.sqrt(np.sum(rho * rho, axis=1))
    frob = k.d2w_dq2(q, dim) ** 2 + (dim - 1) * (k.dw_dq(q, dim) / q) ** 2
    self_term = dim * float(k.d2w_dq2(np.array([0.0]), dim)[0]) ** 2  # Hessian f''(0) I at 0
    return dx_over_h**dim * (float(np.sum(frob)) + self_term)


def disorder_coefficient(kernel, dim: int, estimator: str = "standard", rms: float = RMS_COS,
                         dx_over_h: float | None = None) -> float:  # fmt: skip
    r"""C of the disorder error :math:`C(\sigma/\Delta x)(\Delta x/h)^{d/2+1}/(kh)`: rms·√I.

    Model (:mod:`sphstudy.core.lattice`): every coordinate of every particle is displaced by
    an independent :math:`N(0,\sigma^2)`; volumes stay nominal, :math:`V=\Delta x^d`.  The
    ``standard`` estimate :math:`\hat g_a = \sum_{b\ne a} V A_b\nabla W(\mathbf x_a-\mathbf x_b)`,
    to first order in the displacements δ:

    .. math::

        \delta\hat g_a = \sum_{b\ne a} V\big[A_b\,\nabla\nabla W_{ab}\,(\delta_a-\delta_b)
                          + (\nabla A_b\cdot\delta_b)\nabla W_{ab}\big].

    Kept: :math:`-A_a\sum_{b} V\,\nabla\nabla W_{ab}\,\delta_b` over *all* b, the self
    term b = a being the δ_a term: its factor :math:`\sum_{b\ne a}V A_b\nabla\nabla W_{ab}
    = -V A_a\nabla\nabla W(0) + O(k^2)` since :math:`\int\nabla\nabla W = 0`.  Dropped:
    the terms with :math:`A_b - A_a` or :math:`\nabla A` (a factor kh smaller, and
    uncorrelated with the kept one: odd against even in :math:`\mathbf r_{ab}`, so
    their effect on the variance is :math:`O((kh)^2)`) and every term of second order in δ.
    Its variance, with :math:`\mathrm E|M\delta|^2 = \sigma^2\|M\|_F^2` and independent
    b, averaged over a (:math:`\overline{A_a^2} = A_0^2\,\mathrm{rms}^2`), divided by
    :math:`(A_0k)^2`:

    .. math:: e_\sigma = \mathrm{rms}\,\sqrt{I}\;\frac{\sigma}{\Delta x}
              \Big(\frac{\Delta x}{h}\Big)^{d/2+1}\frac{1}{kh},\qquad
              I = (\Delta x/h)^d\sum_{\mathbf j}\|\nabla\nabla w_d(\rho_j)\|_F^2
              \;\to\; I_d = \int\|\nabla\nabla w_d\|_F^2\,d^dq .

    Parameters
    ----------
    dx_over_h : float, optional
        None: the continuum :math:`I_d` (:func:`hessian_square_integral`), the
        coefficient of the (σ/Δx)(Δx/h)^(d/2+1)/(kh) law.  A value: the lattice sum
        at that Δx/h (self term included), what a finite Δx/h really has; they
        differ by the Euler–Maclaurin error of :math:`\|\nabla\nabla w\|^2`
        (cubic, 1D, Δx/h = 0.25: +3.8% in C; smooth kernels far less).

    Only ``standard`` (and the forms equal to it to this order) is modelled; other
    estimators raise ValueError.
    """
    if estimator != "standard":
        raise ValueError(f"the disorder model covers the standard gradient only, not {estimator!r}")
    k = _kernel(kernel)
    value = _hessian_value(k, dim) if dx_over_h is None else _hessian_lattice(k, dim, dx_over_h)
    return rms * math.sqrt(value)


def disorder_error(kernel, dim: int, sigma_over_dx, dx_over_h, kh, estimator: str = "standard",
                   rms: float = RMS_COS, lattice: bool = False) -> np.ndarray:  # fmt: skip
    r"""Leading random error of the ``standard`` gradient on a jittered lattice (normalised L2).

    :math:`C\,(\sigma/\Delta x)(\Delta x/h)^{d/2+1}/(kh)`, C from :func:`disorder_coefficient`
    (which states the derivation).  Arrays broadcast; dimensionless.

    Validity: σ/Δx ≪ 1 and σ ≪ h (first order in δ; the next order adds a relative
    O(σ/h)); kh ≪ 1 (dropped terms are O(kh) relative); Δx/h small enough that the
    lattice sum of :math:`\|\nabla\nabla W\|^2` is its integral; the kernel's w′
    continuous at κ (β ≥ 1: otherwise particles crossing the edge add a
    :math:`\sqrt{\sigma}` term — the truncated Gaussian's, of size :math:`e^{-\kappa^2}`, is
    ignored); and this term dominating the deterministic ones, i.e. well above
    :func:`smoothing_error` and :func:`sphstudy.core.theory.predict`'s discretisation part,
    with which it adds in quadrature (they are uncorrelated at first order).
    ``lattice=True`` takes C's lattice sum at each Δx/h instead of its integral
    (see :func:`disorder_coefficient`).
    """
    sig, delta, s = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                          for v in (sigma_over_dx, dx_over_h, kh)))  # fmt: skip
    if lattice:
        cache = {}
        c = np.vectorize(lambda d: cache.setdefault(d, disorder_coefficient(
            kernel, dim, estimator, rms, float(d))))(delta) if delta.size else delta
    else:
        c = disorder_coefficient(kernel, dim, estimator, rms)
    return c * sig * delta ** (dim / 2 + 1) / s
