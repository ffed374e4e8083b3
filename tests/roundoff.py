r"""Round-off models for comparing a fresh result with a stored or literal one.

A value computed on another CPU (another vector width, FMA contraction or not) or by
another summation order differs from the stored one by round-off, and by how much is
a property of the quantity, not of the machine that printed it.  The models here are
worst-case bounds in the sense of Higham, *Accuracy and Stability of Numerical
Algorithms* (2nd ed., SIAM 2002), §4.2: a sum of N terms added in any order, each term
a product of a few rounded factors, is within :math:`\gamma_{N+c}\sum|x_i|` of the
exact sum, :math:`\gamma_n = n u/(1 - n u)`, u the unit round-off.  Two evaluations in
two orders therefore differ by at most twice that.  The bound is for the worst order;
the orders met in practice differ by :math:`\sim\sqrt N u\sum|x_i|`, so a test built on
it passes on any IEEE machine and still fails by orders of magnitude for a wrong term.
"""

from __future__ import annotations

import math

import numpy as np

from sphstudy.core.kernels import get_kernel

UNIT_ROUNDOFF = {np.float64: 2.0**-53, np.float32: 2.0**-24}


def gamma(n: int, dtype=np.float64) -> float:
    """Higham's :math:`\\gamma_n = nu/(1 - nu)`: the relative bound of n roundings."""
    nu = n * UNIT_ROUNDOFF[dtype]
    return nu / (1.0 - nu)


def lattice_neighbours(kernel, dx_over_h: float, dim: int = 3, reach=None) -> np.ndarray:
    """Distances q = r/h ≠ 0 of a simple-cubic lattice's sites with q < ``reach`` (κ)."""
    reach = kernel.kappa if reach is None else reach
    span = int(math.ceil(reach / dx_over_h))
    axis = np.arange(-span, span + 1, dtype=float) * dx_over_h
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    q = np.sqrt(np.sum(grid * grid, axis=1))
    return q[(q < reach) & (q > 0)]


def gradient_floor(kernel_name: str, dx_over_h: float, h_over_lambda: float,
                   laplacian: bool = False, sigma_over_dx: float = 0.0) -> float:
    r"""Bound on the difference of two evaluations of one particle's SPH sum, in units of
    the derivative's scale (A₀|k| for a gradient, A₀|k|² for a Laplacian).

    The gradient's terms are :math:`V_b (A_b - A_a)\nabla W_{ab}` (or a sum and a
    product of such), each at most :math:`2A_0 V_b|\nabla W_{ab}|`; in units of A₀|k| the
    sum of their magnitudes is :math:`S = 2(\Delta x/h)^3\sigma_3\sum_b|f'(q_b)|/(kh)`,
    kh = 2π h/λ.  The Laplacian's terms carry one more 1/r, :math:`2/(q_b\,kh)`.  Two
    orders differ by at most :math:`2\gamma_{2N+4} S` (N the neighbours, 4 roundings per
    term, and a summation volume :math:`V_b = 1/\sum W` is itself a sum of N terms).
    A corrected estimator applies a matrix :math:`M^{-1}` (≈ I on a lattice) built from
    sums of the same size: a factor 4 covers :math:`\|M^{-1}\|` and the first-order
    term :math:`\|M^{-1}\|\,\|\delta M\|` on the lattices these tests use (their stored
    condition numbers are ≤ 8).  A jitter σ/Δx ≤ 0.2 moves a particle's neighbour count
    and its Σ|f'| from the lattice's by a few per cent on average and by well under a
    factor 2 at the worst particle of a few thousand (the count in a sphere of ~100 sites
    fluctuates by its shell, ~√N); ``sigma_over_dx > 0`` doubles both.
    """
    if sigma_over_dx > 0.2:
        raise ValueError("the jitter factor is argued for sigma_over_dx <= 0.2 only")
    kernel = get_kernel(kernel_name)
    q = lattice_neighbours(kernel, dx_over_h)
    kh = 2.0 * math.pi * h_over_lambda
    terms = np.abs(kernel.dshape(q))
    if laplacian:
        terms = terms * 2.0 / (q * kh)
    magnitude = 2.0 * dx_over_h**3 * kernel.normalisation(3) * float(np.sum(terms)) / kh
    growth = 2.0 if sigma_over_dx > 0 else 1.0
    return 4.0 * 2.0 * gamma(2 * int(growth * q.size) + 4) * growth * magnitude


def norm_tolerance(value: float, floor: float, n_particles: int) -> float:
    """Tolerance of an L2 or L∞ norm of an error vector whose entries move by ≤ ``floor``.

    A norm is 1-Lipschitz in the vector (the triangle inequality), so the entries'
    round-off moves it by at most ``floor``; its own sum of n squares, division and square
    root add :math:`\\gamma_{n+3}` relative (numpy sums pairwise, far less).
    """
    return floor + gamma(n_particles + 3) * abs(value)


def neighbour_count(kernel_name: str, dx_over_h: float, sigma_over_dx: float = 0.0) -> int:
    """N of :func:`gradient_floor`: the lattice's sites in the support (doubled if jittered)."""
    n = lattice_neighbours(get_kernel(kernel_name), dx_over_h).size
    return 2 * n if sigma_over_dx > 0 else n
