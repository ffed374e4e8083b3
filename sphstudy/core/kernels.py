r"""Kernel registry: shapes, exact normalisations, boundary smoothness, Fourier transforms.

A kernel is written :math:`W(r, h) = h^{-d} w_d(q)`, :math:`q = r/h`, with
:math:`w_d(q) = \sigma_d f(q)`: a dimension-free *shape* :math:`f` on the support
:math:`0 \le q < \kappa` and a normalisation :math:`\sigma_d` such that
:math:`\int W \,\mathrm{d}^d r = 1`.  Every polynomial kernel is stored as exact
rational pieces, so :math:`\sigma_d` is an exact rational times a power of π
(computed with :class:`fractions.Fraction`, never typed in as a decimal).

The boundary smoothness β (Quinlan, Basa & Lastiwka 2006) is the highest
derivative order that vanishes at :math:`q=\kappa` together with all lower
orders; for a truncated Gaussian the kernel itself jumps at κ, so β = −1 and
the jump :math:`e^{-\kappa^2}` is recorded.

The Fourier transform, in the dimensionless wavenumber :math:`s = kh`, is

.. math::

    \hat W_1(s) = 2\sigma_1 \int_0^\kappa f(q)\cos(sq)\,dq,\quad
    \hat W_2(s) = 2\pi\sigma_2 \int_0^\kappa f(q) J_0(sq)\,q\,dq,\quad
    \hat W_3(s) = 4\pi\sigma_3 \int_0^\kappa f(q)\,\frac{\sin sq}{s}\,q\,dq .

It is evaluated by piecewise Gauss–Legendre quadrature whose node count grows
with :math:`s` (spectrally accurate: each piece is a polynomial or entire
function), and, for polynomial pieces at large :math:`s` in 1 and 3 dimensions,
by exact repeated integration by parts.  1D B-splines use their closed forms
:math:`\mathrm{sinc}^4(s/2)` and :math:`\mathrm{sinc}^6(s/2)`.

References
----------
Quinlan, Basa & Lastiwka, IJNME 66 (2006) 2064. Wendland, Adv. Comput. Math. 4
(1995) 389. Dehnen & Aly, MNRAS 425 (2012) 1068. Schoenberg B-splines (Monaghan
& Lattanzio 1985).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cached_property

import numpy as np

__all__ = [
    "Kernel",
    "KernelTable",
    "available_kernels",
    "get_kernel",
    "kernel_of",
    "KIND_PIECEWISE",
    "KIND_GAUSSIAN",
]

KIND_PIECEWISE = 0
KIND_GAUSSIAN = 1
SURFACE_FACTOR = {1: (2, 0), 2: (2, 1), 3: (4, 1)}  # S_d = a * pi**p
DIMS = (1, 2, 3)

# ---------------------------------------------------------------- exact polynomials
Poly = tuple  # coefficients, lowest order first, as Fractions


def poly_mul(a: Poly, b: Poly) -> Poly:
    """The product of two polynomials (exact coefficients, lowest degree first)."""
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] += ai * bj
    return tuple(out)


def _ppow(a: Poly, n: int) -> Poly:
    out: Poly = (Fraction(1),)
    for _ in range(n):
        out = poly_mul(out, a)
    return out


def _padd(*polys: Poly) -> Poly:
    out = [Fraction(0)] * max(len(p) for p in polys)
    for p in polys:
        for i, c in enumerate(p):
            out[i] += c
    return tuple(out)


def _pscale(a: Poly, c) -> Poly:
    return tuple(Fraction(c) * x for x in a)


def poly_deriv(a: Poly) -> Poly:
    """The derivative of a polynomial (exact coefficients, lowest degree first)."""
    return tuple(i * a[i] for i in range(1, len(a))) or (Fraction(0),)


def poly_integral(a: Poly, lo: Fraction, hi: Fraction) -> Fraction:
    """The exact integral of a polynomial from ``lo`` to ``hi``."""
    return sum(c * (hi ** (i + 1) - lo ** (i + 1)) / (i + 1) for i, c in enumerate(a))


def _pshift(a: Poly, c: Fraction) -> Poly:
    """Coefficients of p(c + u) in powers of u (exact Taylor shift)."""
    out: Poly = (Fraction(0),)
    for coef in reversed(a):  # Horner with polynomials
        out = _padd(poly_mul(out, (c, Fraction(1))), (coef,))
    return out[: len(a)]


def _lin(c0, c1) -> Poly:
    return (Fraction(c0), Fraction(c1))


def _to_float(a: Poly) -> np.ndarray:
    return np.array([float(c) for c in a])


# ---------------------------------------------------------------- the kernel object
@dataclass(frozen=True)
class Piece:
    """One polynomial piece f(q) on [lo, hi), exact rational coefficients."""

    lo: Fraction
    hi: Fraction
    coeffs: Poly


@dataclass(frozen=True)
class KernelTable:
    """Plain arrays that the numba operators evaluate a kernel from.

    Each piece is stored as Taylor coefficients about its midpoint, which keeps
    the cancellation error of Horner evaluation below ~1e-14 of f(0).
    """

    kind: int
    kappa: float
    edges: np.ndarray  # (n_pieces + 1,)
    centres: np.ndarray  # (n_pieces,)
    coef: np.ndarray  # (n_pieces, degree + 1), Taylor about centres
    dcoef: np.ndarray  # (n_pieces, degree + 1), derivative, zero padded
    norm: float  # sigma_d for the dimension the table was made for


@dataclass(frozen=True)
class Kernel:
    """An SPH kernel: shape f(q), support κ, smoothness β, exact σ_d, Fourier transform.

    Parameters
    ----------
    name : str
        Registry name, e.g. ``"cubic"``, ``"poly5"``, ``"gaussian"``.
    kappa : float
        Support radius in units of h.
    beta : int
        Boundary smoothness (−1 where the kernel jumps at κ).
    pieces : tuple of Piece, optional
        Exact polynomial pieces; empty for the Gaussian.
    """

    name: str
    kappa: float
    beta: int
    pieces: tuple = ()
    description: str = ""
    params: dict = field(default_factory=dict, compare=False, hash=False)

    # ------------------------------------------------------------ identity
    @property
    def is_gaussian(self) -> bool:
        return not self.pieces

    @property
    def label(self) -> str:
        """Name with parameters, e.g. ``gaussian(kappa=3)``."""
        if self.is_gaussian:
            return f"gaussian(kappa={self.kappa:g})"
        return self.name

    @property
    def truncation_jump(self) -> float:
        """f(κ⁻)/f(0): the relative jump where the kernel is cut (0 for compact kernels)."""
        return math.exp(-self.kappa**2) if self.is_gaussian else 0.0

    # ------------------------------------------------------------ shape
    def shape(self, q):
        """Unnormalised shape f(q); accepts real or complex q (piece chosen by Re q)."""
        q = np.asarray(q)
        qr = q.real
        if self.is_gaussian:
            return np.where(qr < self.kappa, np.exp(-q * q), 0.0)
        return self._piecewise_eval(q, derivative=False)

    def dshape(self, q):
        """df/dq."""
        q = np.asarray(q)
        qr = q.real
        if self.is_gaussian:
            return np.where(qr < self.kappa, -2.0 * q * np.exp(-q * q), 0.0)
        return self._piecewise_eval(q, derivative=True)

    def d2shape(self, q):
        """d²f/dq², from the exact pieces (the tables carry only f and f')."""
        q = np.asarray(q, dtype=float)
        if self.is_gaussian:
            return np.where(q < self.kappa, (4.0 * q * q - 2.0) * np.exp(-q * q), 0.0)
        out = np.zeros(q.shape)
        for p in self.pieces:
            mask = (q >= float(p.lo)) & (q < float(p.hi))
            if np.any(mask):
                c = float((p.lo + p.hi) / 2)
                second = _to_float(poly_deriv(poly_deriv(_pshift(p.coeffs, (p.lo + p.hi) / 2))))
                out[mask] = np.polynomial.polynomial.polyval(q[mask] - c, second)
        return out

    def d2w_dq2(self, q, dim: int):
        """d²w_d/dq² = σ_d f''(q): its sign at the neighbour distance is Swegle's criterion."""
        return self.normalisation(dim) * self.d2shape(q)

    @cached_property
    def _midpoint_coeffs(self):
        """Float Taylor coefficients about each piece's midpoint (f and f'), as in the tables."""
        out = []
        for p in self.pieces:
            c = (p.lo + p.hi) / 2
            shifted = _pshift(p.coeffs, c)
            out.append((float(p.lo), float(p.hi), float(c), _to_float(shifted),
                        _to_float(poly_deriv(shifted))))  # fmt: skip
        return out

    def _piecewise_eval(self, q, derivative):
        qr = q.real
        out = np.zeros(q.shape, dtype=np.result_type(q.dtype, float))
        for lo, hi, centre, coef, dcoef in self._midpoint_coeffs:
            mask = (qr >= lo) & (qr < hi)
            if np.any(mask):
                out[mask] = np.polynomial.polynomial.polyval(
                    q[mask] - centre, dcoef if derivative else coef
                )
        return out

    def w(self, q, dim: int):
        """Normalised dimensionless kernel w_d(q) = σ_d f(q)."""
        return self.normalisation(dim) * self.shape(q)

    def self_weight_dx_over_h(self, dim: int) -> float:
        r"""Δx/h at which a particle's own weight W(0) h^d equals (h/Δx)^d: W(0)^(-1/d).

        An adaptive h, :math:`h = \eta (m/\rho)^{1/d}` with ρ a kernel sum that holds the
        particle itself, has a root only below it (:mod:`sphstudy.core.smoothing`).
        """
        return float(self.w(0.0, dim)) ** (-1.0 / dim)

    def dw_dq(self, q, dim: int):
        """dw_d/dq = σ_d f'(q)."""
        return self.normalisation(dim) * self.dshape(q)

    def W(self, r, h: float, dim: int):
        """Dimensional kernel W(r, h) = h^-d w_d(r/h)."""
        return self.w(np.asarray(r) / h, dim) / h**dim

    # ------------------------------------------------------------ normalisation
    def _radial_moment(self, dim: int) -> Fraction:
        """Exact ∫_0^κ q^(d-1) f(q) dq for polynomial kernels."""
        qpow = (Fraction(0),) * (dim - 1) + (Fraction(1),)
        return sum(poly_integral(poly_mul(p.coeffs, qpow), p.lo, p.hi) for p in self.pieces)

    def normalisation_exact(self, dim: int) -> str:
        """σ_d as an exact expression, e.g. ``'1/π'`` or ``'10/(7π)'``."""
        _check_dim(dim)
        if self.is_gaussian:
            k = f"{self.kappa:g}"
            return {
                1: f"1/(√π erf({k}))",
                2: f"1/(π (1 − exp(−{k}²)))",
                3: f"1/(π^(3/2) erf({k}) − 2π·{k}·exp(−{k}²))",
            }[dim]
        a, p = SURFACE_FACTOR[dim]
        frac = 1 / (a * self._radial_moment(dim))
        if p == 0:
            return str(frac)
        num, den = frac.numerator, frac.denominator
        return f"{num}/π" if den == 1 else f"{num}/({den}π)"

    def normalisation(self, dim: int) -> float:
        """σ_d as a float, from the exact expression."""
        return self._norms[dim]

    @cached_property
    def _norms(self) -> dict:
        out = {}
        for dim in DIMS:
            if self.is_gaussian:
                k = self.kappa
                integral = {
                    1: math.sqrt(math.pi) * math.erf(k),
                    2: math.pi * -math.expm1(-k * k),
                    3: math.pi**1.5 * math.erf(k) - 2 * math.pi * k * math.exp(-k * k),
                }[dim]
                out[dim] = 1.0 / integral
            else:
                a, p = SURFACE_FACTOR[dim]
                out[dim] = float(1 / (a * self._radial_moment(dim))) / math.pi**p
        return out

    # ------------------------------------------------------------ numba table
    def table(self, dim: int, dtype=np.float64) -> KernelTable:
        """Arrays for the compiled operators (see :class:`KernelTable`)."""
        _check_dim(dim)
        if self.is_gaussian:
            z = np.zeros((1, 1), dtype=dtype)
            return KernelTable(
                KIND_GAUSSIAN,
                float(self.kappa),
                np.array([0.0, self.kappa], dtype=dtype),
                np.zeros(1, dtype=dtype),
                z,
                z.copy(),
                self.normalisation(dim),
            )
        deg = max(len(p.coeffs) for p in self.pieces)
        coef = np.zeros((len(self.pieces), deg), dtype=dtype)
        dcoef = np.zeros((len(self.pieces), deg), dtype=dtype)
        centres = np.zeros(len(self.pieces), dtype=dtype)
        for i, (_, _, centre, taylor, dtaylor) in enumerate(self._midpoint_coeffs):
            coef[i, : len(taylor)] = taylor
            dcoef[i, : len(dtaylor)] = dtaylor
            centres[i] = centre
        edges = np.array([float(p.lo) for p in self.pieces] + [self.kappa], dtype=dtype)
        return KernelTable(
            KIND_PIECEWISE, float(self.kappa), edges, centres, coef, dcoef, self.normalisation(dim)
        )

    # ------------------------------------------------------------ Fourier transform
    def fourier(self, s, dim: int) -> np.ndarray:
        r"""Fourier transform :math:`\hat W_d(s)`, :math:`s = kh \ge 0`; :math:`\hat W(0) = 1`.

        Accurate to ~1e-15 absolute (relative to Ŵ(0) = 1).  Analytic in s, so a
        complex ``s = s0 + iε`` gives the derivative by complex step,
        :math:`\hat W'(s_0) = \mathrm{Im}\,\hat W(s_0 + i\varepsilon)/\varepsilon`.
        """
        _check_dim(dim)
        s = np.asarray(s)
        if np.iscomplexobj(s) and dim == 2:
            raise ValueError("complex s (complex-step derivative) is for dim 1 and 3 only")
        if not np.iscomplexobj(s):
            s = np.abs(s.astype(float))
        flat = s.ravel()
        if dim == 1 and self.name in _BSPLINE_POWER:
            return (np.sinc(flat / (2 * np.pi)) ** _BSPLINE_POWER[self.name]).reshape(s.shape)
        out = np.empty_like(flat)
        large = np.zeros(flat.shape, dtype=bool)
        if not self.is_gaussian and dim in (1, 3):
            shortest = min(float(p.hi - p.lo) for p in self.pieces)
            degree = max(len(p.coeffs) for p in self.pieces) + 1
            large = np.abs(flat) * shortest > 4.0 * degree + 20.0
            if np.any(large):
                out[large] = self._fourier_by_parts(flat[large], dim)
        if np.any(~large):
            out[~large] = self._fourier_quadrature(flat[~large], dim)
        return out.reshape(s.shape)

    def _segments(self):
        """Integration segments: polynomial pieces, or unit pieces of the Gaussian."""
        if self.is_gaussian:
            edges = np.unique(np.append(np.arange(0.0, self.kappa, 1.0), self.kappa))
            return [(a, b, 40) for a, b in zip(edges[:-1], edges[1:], strict=False)]
        return [(float(p.lo), float(p.hi), len(p.coeffs) + 2) for p in self.pieces]

    def _fourier_quadrature(self, s: np.ndarray, dim: int) -> np.ndarray:
        """Piecewise Gauss–Legendre, node count grown with s·(piece length)."""
        from scipy import special  # here, so the spec layer can name kernels without scipy

        total = np.zeros_like(s)
        for lo, hi, base in self._segments():
            length = hi - lo
            need = base // 2 + 12 + np.ceil(0.75 * np.abs(s) * length).astype(int)
            buckets = 2 ** np.ceil(np.log2(np.maximum(need, 16))).astype(int)
            for n_nodes in np.unique(buckets):
                sel = buckets == n_nodes
                q, wts, f = self._segment_nodes(lo, hi, int(n_nodes))
                sq = np.outer(s[sel], q)
                if dim == 1:
                    integrand = 2.0 * f * np.cos(sq)
                elif dim == 2:
                    integrand = 2.0 * np.pi * f * q * special.j0(sq)
                else:
                    integrand = 4.0 * np.pi * f * q * q * np.sinc(sq / np.pi)
                total[sel] += integrand @ wts
        return total * self.normalisation(dim)

    def _segment_nodes(self, lo: float, hi: float, n_nodes: int):
        """Gauss–Legendre nodes q on [lo, hi], their weights and f(q), computed once: a
        lattice sum asks for Ŵ at thousands of |G|h, a campaign for it in every case."""
        key = (lo, hi, n_nodes)
        cached = self._node_cache.get(key)
        if cached is None:
            x, wts = np.polynomial.legendre.leggauss(n_nodes)
            length = hi - lo
            q = lo + (x + 1) * (length / 2)
            cached = self._node_cache[key] = (q, wts * (length / 2), self.shape(q))
        return cached

    @cached_property
    def _node_cache(self) -> dict:
        return {}

    @cached_property
    def _by_parts_terms(self) -> dict:
        """Per dimension, every term of :meth:`_fourier_by_parts` as (end, ±p⁽ᵐ⁾(end), m),
        the polynomial values exact (fractions) and rounded once."""
        out = {}
        for dim in (1, 3):
            terms = []
            for piece in self.pieces:
                poly = piece.coeffs if dim == 1 else poly_mul(piece.coeffs, _lin(0, 1))
                for end, sign in ((piece.hi, 1.0), (piece.lo, -1.0)):
                    derivative, m = poly, 0
                    while any(derivative):
                        value = float(sum(c * end**i for i, c in enumerate(derivative)))
                        terms.append((float(end), sign * (-1) ** m * value, m))
                        derivative, m = poly_deriv(derivative), m + 1
            out[dim] = terms
        return out

    def _fourier_by_parts(self, s: np.ndarray, dim: int) -> np.ndarray:
        r"""Exact repeated integration by parts for polynomial pieces:

        .. math::

            \int_a^b p(q)\,g(sq)\,dq = \Big[\sum_m (-1)^m p^{(m)}(q)\,
            \frac{g(sq - (m+1)\pi/2)}{s^{m+1}}\Big]_a^b,\qquad g = \cos, \sin,

        written with real trigonometric functions so that it stays analytic (and
        real for real s), which complex-step differentiation needs.
        """
        trig = np.cos if dim == 1 else np.sin
        total = np.zeros_like(s)
        powers, scaled = {}, {}  # s^(m+1) and s·end, each computed once
        for end, signed_value, m in self._by_parts_terms[dim]:
            if signed_value == 0.0:  # a vanishing derivative adds ±0 to a finite sum
                continue
            if m not in powers:
                powers[m] = s ** (m + 1)
            if end not in scaled:
                scaled[end] = s * end
            phase = scaled[end] - (m + 1) * np.pi / 2
            total = total + signed_value * trig(phase) / powers[m]
        if dim == 1:
            return 2.0 * self.normalisation(1) * total
        return 4.0 * np.pi * self.normalisation(3) * total / s


_BSPLINE_POWER = {"cubic": 4, "quintic": 6}


def _check_dim(dim) -> None:
    if dim not in DIMS:
        raise ValueError(f"dim must be one of {DIMS}, got {dim!r}")


# ---------------------------------------------------------------- registry
def _piecewise(name, pieces, kappa, beta, description) -> Kernel:
    built = tuple(Piece(Fraction(lo), Fraction(hi), tuple(coeffs)) for lo, hi, coeffs in pieces)
    return Kernel(name=name, kappa=float(kappa), beta=beta, pieces=built, description=description)


def _cubic() -> Kernel:
    two_minus_q = _lin(2, -1)
    one_minus_q = _lin(1, -1)
    outer = _pscale(_ppow(two_minus_q, 3), Fraction(1, 4))
    inner = _padd(outer, _pscale(_ppow(one_minus_q, 3), -1))
    return _piecewise(
        "cubic", [(0, 1, inner), (1, 2, outer)], 2, 2, "M4 cubic B-spline (Schoenberg), κ = 2"
    )


def _quintic() -> Kernel:
    t3, t2, t1 = (_ppow(_lin(c, -1), 5) for c in (3, 2, 1))
    outer = t3
    middle = _padd(t3, _pscale(t2, -6))
    inner = _padd(middle, _pscale(t1, 15))
    return _piecewise(
        "quintic",
        [(0, 1, inner), (1, 2, middle), (2, 3, outer)],
        3,
        4,
        "M6 quintic B-spline (Schoenberg), κ = 3",
    )


def _wendland(order: int) -> Kernel:
    # psi_{3,k}(r), r = q/2: the d = 3 Wendland functions (positive definite for d <= 3).
    power, poly = {
        2: (4, (1, 2)),
        4: (6, (1, 3, Fraction(35, 12))),
        6: (8, (1, 4, Fraction(25, 4), 4)),
    }[order]
    coeffs = poly_mul(_ppow(_lin(1, Fraction(-1, 2)), power), tuple(Fraction(c) for c in poly))
    return _piecewise(
        f"wendland_c{order}",
        [(0, 2, coeffs)],
        2,
        power - 1,
        f"Wendland C{order} (d = 3 form, used in d = 1, 2, 3), support 2h",
    )


def _poly(n: int) -> Kernel:
    coeffs = _ppow((Fraction(1), Fraction(0), Fraction(-1, 4)), n)  # (1 - q²/4)^n ∝ (4 - q²)^n
    return _piecewise(
        f"poly{n}", [(0, 2, coeffs)], 2, n - 1, f"polynomial (4 − q²)^{n}, order {2 * n}, κ = 2"
    )


def _gaussian(kappa: float) -> Kernel:
    return Kernel(
        name="gaussian",
        kappa=float(kappa),
        beta=-1,
        pieces=(),
        description=f"Gaussian exp(−q²) truncated at κ = {kappa:g} (jump exp(−κ²))",
        params={"kappa": float(kappa)},
    )


_FIXED = {
    "cubic": _cubic,
    "quintic": _quintic,
    "wendland_c2": lambda: _wendland(2),
    "wendland_c4": lambda: _wendland(4),
    "wendland_c6": lambda: _wendland(6),
}
POLY_ORDERS = range(1, 13)
GAUSSIAN_DEFAULT_KAPPA = 3.0
_CACHE: dict = {}


def available_kernels() -> list[str]:
    """Names accepted by :func:`get_kernel`."""
    return [*_FIXED, "gaussian", f"poly<n> (n = {POLY_ORDERS[0]}..{POLY_ORDERS[-1]})"]


def kernel_of(params) -> Kernel:
    """The kernel a case's parameters name: ``kernel``, and ``gaussian_kappa`` for the Gaussian.

    The one place a parameter mapping (a campaign case's, a scene's) becomes a
    :class:`Kernel`; see :func:`get_kernel`.
    """
    return get_kernel(params["kernel"], kappa=params.get("gaussian_kappa"))


def get_kernel(name: str, kappa: float | None = None) -> Kernel:
    """Look a kernel up by name.

    Parameters
    ----------
    name : str
        ``cubic``, ``quintic``, ``wendland_c2|c4|c6``, ``poly<n>`` or ``gaussian``.
    kappa : float, optional
        Truncation radius of the Gaussian (default 3); not accepted for the others.

    Raises
    ------
    ValueError
        Unknown name or invalid parameter, naming the allowed values.
    """
    if not isinstance(name, str):
        raise ValueError(f"kernel must be a string, one of {available_kernels()}; got {name!r}")
    key = (name, kappa)
    if key in _CACHE:
        return _CACHE[key]
    match = re.fullmatch(r"poly(\d+)", name)
    if name == "gaussian":
        kappa = GAUSSIAN_DEFAULT_KAPPA if kappa is None else kappa
        if not (isinstance(kappa, int | float) and 1.0 <= float(kappa) <= 10.0):
            raise ValueError(f"gaussian kappa must be a number in [1, 10], got {kappa!r}")
        kernel = _gaussian(float(kappa))
    elif kappa is not None:
        raise ValueError(f"kappa applies only to the gaussian kernel, not to {name!r}")
    elif name in _FIXED:
        kernel = _FIXED[name]()
    elif match and int(match.group(1)) in POLY_ORDERS:
        kernel = _poly(int(match.group(1)))
    else:
        raise ValueError(f"unknown kernel {name!r}; allowed: {', '.join(available_kernels())}")
    _CACHE[key] = kernel
    return kernel
