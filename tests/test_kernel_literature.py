"""Each kernel is the kernel of the literature: shapes and σ_d written here as literals.

Issue 20: the kernel tests checked self-consistency (∫W = 1, f′ against finite
differences), so a changed coefficient survived them — the normalisation is derived
from the shape.  Here every shape is written out again from its source, with its
constants as the source prints them, and W(q), dW/dq are compared at points on every
piece.  Sources:

* cubic (M4) spline — Monaghan & Lattanzio (1985), A&A 149, 135; Monaghan (2005),
  Rep. Prog. Phys. 68, 1703, eq. (2.6): σ = 2/3, 10/(7π), 1/π;
* quintic (M6) spline — Morris, Fox & Zhu (1997), J. Comput. Phys. 136, 214, eq. (19),
  the shape; its constants as Dehnen & Aly (2012), MNRAS 425, 1068, Table 1, print them
  for H = 3h: 243/40, 15309/(478π), 2187/(40π), i.e. σ_h = σ_H/3^(d+5) = 1/120,
  7/(478π), 1/(120π).  (The 3/(359π) of Morris et al. and of Liu & Liu's book is 0.28%
  off: the exact ∫ f d³q is 120π.);
* Wendland C2, C4, C6 — Wendland (1995), Adv. Comput. Math. 4, 389; constants of
  Dehnen & Aly (2012), MNRAS 425, 1068, Table 1, for the support radius H = 2h
  (W = σ_H H^-d ψ(r/H)): 3D 21/(2π), 495/(32π), 1365/(64π); 2D 7/π, 9/π, 78/(7π);
* poly5 — the seed's (4 − q²)⁵ on q < 2, normalised here by quadrature.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from sphstudy.core.kernels import get_kernel

PI = math.pi


def _cubic(q):
    return np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))


def _quintic(q):
    def p(c):
        return np.where(q < c, (c - q) ** 5, 0.0)

    return p(3) - 6 * p(2) + 15 * p(1)


def _wendland(coeffs, power):
    def f(q):
        r = q / 2  # Dehnen & Aly's r/H with H = 2h
        poly = sum(c * r**i for i, c in enumerate(coeffs))
        return np.where(r < 1, (1 - r) ** power * poly, 0.0)

    return f


WENDLAND = {
    "wendland_c2": ((1, 4), 4, {3: 21 / (2 * PI), 2: 7 / PI}),
    "wendland_c4": ((1, 6, 35 / 3), 6, {3: 495 / (32 * PI), 2: 9 / PI}),
    "wendland_c6": ((1, 8, 25, 32), 8, {3: 1365 / (64 * PI), 2: 78 / (7 * PI)}),
}
# (shape f(q), {d: σ_d}) with W(r, h) = σ_d h^-d f(r/h)
LITERATURE = {
    "cubic": (_cubic, {1: 2 / 3, 2: 10 / (7 * PI), 3: 1 / PI}),
    "quintic": (_quintic, {d: s / 3 ** (d + 5) for d, s in
                           {1: 243 / 40, 2: 15309 / (478 * PI), 3: 2187 / (40 * PI)}.items()}),
} | {name: (_wendland(c, p), {d: s / 2**d for d, s in sigma.items()})  # σ_H H^-d = σ_H 2^-d h^-d
     for name, (c, p, sigma) in WENDLAND.items()}  # fmt: skip
POINTS = np.array([0.0, 0.1, 0.45, 0.8, 0.99, 1.0, 1.3, 1.7, 1.99, 2.2, 2.6, 2.95])


@pytest.mark.parametrize("name", sorted(LITERATURE))
def test_each_kernel_is_the_published_kernel(name):
    kernel = get_kernel(name)
    shape, sigmas = LITERATURE[name]
    q = POINTS[POINTS < kernel.kappa]
    for dim, sigma in sigmas.items():
        # then W(q) h^d is σ_d f(q) of the source, on every piece, to round-off
        assert kernel.w(q, dim) == pytest.approx(sigma * shape(q), rel=1e-13, abs=1e-16)
        # and dW/dq is its derivative (central differences of the source's f, 1e-6 step)
        step = 1e-6
        inner = q[(q > step) & (q < kernel.kappa - step)]
        slope = sigma * (shape(inner + step) - shape(inner - step)) / (2 * step)
        assert kernel.dw_dq(inner, dim) == pytest.approx(slope, rel=1e-7, abs=1e-9)
    # and the support ends where the source's does
    assert kernel.kappa == {"quintic": 3.0}.get(name, 2.0)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_poly5_is_the_seed_polynomial_normalised_by_quadrature(dim):
    kernel = get_kernel("poly5")
    surface = {1: 2.0, 2: 2 * PI, 3: 4 * PI}[dim]
    mass, _ = quad(lambda q: surface * q ** (dim - 1) * (4 - q * q) ** 5, 0.0, 2.0,
                   epsabs=0, epsrel=1e-13)  # fmt: skip
    q = POINTS[POINTS < 2]
    assert kernel.w(q, dim) == pytest.approx((4 - q * q) ** 5 / mass, rel=1e-12)
