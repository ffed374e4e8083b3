r"""Exact perfect-lattice predictions of the SPH gradient of a plane wave.

On a periodic cubic lattice of spacing Δx with nominal volumes Δx^d, the
``standard`` estimate of :math:`\nabla\sin(\mathbf k\cdot\mathbf x)` at every
particle is :math:`\cos(\mathbf k\cdot\mathbf x_a)\,\mathbf g` with, by Poisson
summation over the reciprocal lattice :math:`\mathbf G \in (2\pi/\Delta x)\mathbb Z^d`,

.. math::

    \mathbf g = \sum_{\mathbf G} (\mathbf k + \mathbf G)\,\hat W(|\mathbf k + \mathbf G|h)
             = -\sum_{\mathbf j \ne 0} \Delta x^d \sin(\mathbf k\cdot\mathbf r_j)
               \,\nabla W(\mathbf r_j),

the second form being the same sum in real space over the lattice vectors
:math:`\mathbf r_j = \Delta x\,\mathbf j` inside the support.  The ``difference``
form equals it (:math:`\sum_b V_b\nabla W_{ab} = 0` by symmetry) and the
``corrected`` form divides it by the scalar
:math:`M = -\sum_j \Delta x^d\,\partial_i W(\mathbf r_j)\,r_{j,i}
= \sum_{\mathbf G}[\hat W(|\mathbf G|h) + h\,G_i^2\hat W'(|\mathbf G|h)/|\mathbf G|]`
(cubic symmetry makes the correction matrix :math:`M I`).
The ``symmetric`` form equals it too, and ``shepard`` divides it by the lattice
density :math:`S = \Delta x^d\sum_c W(\mathbf x_a - \mathbf x_c)` (the gradient of
:math:`S` vanishes at lattice points by symmetry); with ``summation`` volumes
:math:`V = \Delta x^d/S` every form but ``corrected`` (which is volume-scale free)
is divided by :math:`S`.  ``rk1`` has no closed form here.

The Fourier sum converges fast in 1D, slowly for low-β kernels in 3D
(:math:`\hat W \sim s^{-(\beta+3)}`); the real-space sum is finite and exact.
``method="auto"`` takes the Fourier sum in 1D when its estimated truncation
error is below 1e-14 and the real-space sum otherwise;
``method="both"`` returns both so they can be compared.

The smoothing error is :math:`\hat W(kh) - 1` (relative to the exact gradient),
the discretisation error is the rest, :math:`\mathbf g - \hat W(kh)\mathbf k`.

References
----------
Quinlan, Basa & Lastiwka, IJNME 66 (2006) 2064, Eqs. for uniform spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphstudy.core.boxes import BoxGeometry
from sphstudy.core.estimators import GRADIENTS
from sphstudy.core.kernels import Kernel

__all__ = [
    "LatticeSums",
    "lattice_density",
    "real_space_sums",
    "fourier_sums",
    "lattice_sums",
    "predict",
    "predicted_l2",
    "LATTICE_EQUIVALENT",
]

_COMPLEX_STEP = 1e-30


@dataclass(frozen=True)
class LatticeSums:
    r"""Dimensionless lattice sums for one (kernel, d, Δx/h, kh).

    Attributes
    ----------
    gh : ndarray
        :math:`h\,\mathbf g`: the standard estimate's amplitude vector times h.
    matrix : float
        M, the diagonal of the correction matrix.
    method : str
        ``"real"`` or ``"fourier"``.
    truncation : float
        Estimated truncation error of the Fourier sums (0 for real space).
    """

    gh: np.ndarray
    matrix: float
    method: str
    truncation: float = 0.0


def lattice_vectors(dim: int, dx_over_h: float, kappa: float) -> np.ndarray:
    """ρ_j = (Δx/h) j, j ∈ ℤ^d, 0 < |ρ_j| < κ, in units of h."""
    reach = int(math.floor(kappa / dx_over_h))
    axis = np.arange(-reach, reach + 1)
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    rho = grid * dx_over_h
    q = np.sqrt(np.sum(rho * rho, axis=1))
    keep = (q > 0) & (q < kappa)
    return rho[keep]


def real_space_sums(kernel: Kernel, dim: int, dx_over_h: float, kh) -> LatticeSums:
    """Finite sums over one lattice point's neighbours (exact up to round-off)."""
    kh = np.asarray(kh, dtype=float)
    rho = lattice_vectors(dim, dx_over_h, kernel.kappa)
    q = np.sqrt(np.sum(rho * rho, axis=1))
    dw = kernel.dw_dq(q, dim)
    weight = dx_over_h**dim * dw / q
    gh = -np.einsum("j,j,ji->i", weight, np.sin(rho @ kh), rho)
    matrix = -float(np.sum(weight * q * q)) / dim
    return LatticeSums(gh, matrix, "real")


def fourier_sums(
    kernel: Kernel, dim: int, dx_over_h: float, kh, max_terms: int = 400_000
) -> LatticeSums:
    """Poisson sums over reciprocal lattice vectors, truncated where they converge.

    The shell radius (in units of 2π/Δx) is doubled until the change is below
    1e-15 or the term budget ``max_terms`` is spent; the last change is reported
    as the truncation estimate.  For the truncated Gaussian the sum stops once
    exp(−s²/4) is negligible and the jump exp(−κ²) is the reported floor.
    """
    kh = np.asarray(kh, dtype=float)
    spacing = 2.0 * np.pi / dx_over_h  # |G| h per reciprocal lattice step
    previous, change = None, np.inf
    radius = 4
    floor = 0.0
    if kernel.is_gaussian:
        # Beyond |G|h ~ 13 the smooth part exp(-s²/4) < 1e-18; what remains is the
        # transform of the jump at κ, of size exp(-κ²), whose sum does not converge
        # absolutely.  Stop there and report the jump as the truncation floor.
        max_radius = int(np.ceil(13.0 / spacing)) + 2
        radius = max(1, max_radius // 2)
        floor = kernel.truncation_jump
    while True:
        axis = np.arange(-radius, radius + 1)
        if dim == 1:
            grid = axis[:, None]
        else:
            grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
            grid = grid[np.sum(grid * grid, axis=1) <= radius * radius]
        gvec = grid * spacing
        shifted = gvec + kh
        mod = np.sqrt(np.sum(shifted * shifted, axis=1))
        gh = np.einsum("ji,j->i", shifted, kernel.fourier(mod, dim))
        gmod = np.sqrt(np.sum(gvec * gvec, axis=1))
        nonzero = gmod > 0
        deriv = (
            kernel.fourier(gmod[nonzero] + 1j * _COMPLEX_STEP, dim).imag / _COMPLEX_STEP
            if dim != 2
            else _derivative_by_differences(kernel, gmod[nonzero], dim)
        )
        axial = np.sum(gvec[nonzero] ** 2, axis=1) / dim  # average of G_i² over axes
        matrix = 1.0 + float(
            np.sum(kernel.fourier(gmod[nonzero], dim)) + np.sum(axial * deriv / gmod[nonzero])
        )
        current = np.concatenate([gh, [matrix]])
        if previous is not None:
            change = float(np.max(np.abs(current - previous)))
        previous = current
        if change < 1e-15 or 8 * grid.shape[0] > max_terms:
            break
        if kernel.is_gaussian and radius >= max_radius:
            break
        radius *= 2
    return LatticeSums(gh, matrix, "fourier", max(change, floor))


def _derivative_by_differences(kernel, s, dim):
    step = 1e-4
    f = kernel.fourier
    return (-f(s + 2 * step, dim) + 8 * f(s + step, dim) - 8 * f(s - step, dim)
            + f(s - 2 * step, dim)) / (12 * step)  # fmt: skip


def lattice_density(kernel: Kernel, dim: int, dx_over_h: float, method: str = "real") -> float:
    r"""Δx^d Σ_c W(x_a − x_c) on a perfect lattice (so V_a = Δx^d / this for summation volumes).

    ``real``: the finite sum :math:`(\Delta x/h)^d \sum_j w_d(|\rho_j|)` (self included);
    ``fourier``: Poisson's :math:`\sum_{\mathbf G}\hat W(|\mathbf G|h)`, truncated at 20000
    shells in 1D and 24 in 2D/3D (accurate to ~1e-12 only for smooth kernels in d > 1).
    """
    if method == "real":
        rho = lattice_vectors(dim, dx_over_h, kernel.kappa)
        q = np.sqrt(np.sum(rho * rho, axis=1))
        self_term = float(kernel.w(np.array([0.0]), dim)[0])
        return dx_over_h**dim * (self_term + float(np.sum(kernel.w(q, dim))))
    if method == "fourier":
        axis = np.arange(-20000, 20001) if dim == 1 else np.arange(-24, 25)
        grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
        mod = np.sqrt(np.sum(grid * grid, axis=1)) * 2.0 * np.pi / dx_over_h
        return float(np.sum(kernel.fourier(mod, dim)))
    raise ValueError(f"method must be real or fourier, got {method!r}")


def lattice_sums(kernel: Kernel, dim: int, dx_over_h: float, kh, method: str = "auto"):
    """Sums by ``method``: ``real``, ``fourier``, ``auto`` (one of them) or ``both`` (a pair)."""
    if method == "real":
        return real_space_sums(kernel, dim, dx_over_h, kh)
    if method == "fourier":
        return fourier_sums(kernel, dim, dx_over_h, kh)
    if method == "both":
        return real_space_sums(kernel, dim, dx_over_h, kh), fourier_sums(kernel, dim, dx_over_h, kh)
    if method == "auto":
        if dim == 1 and not kernel.is_gaussian:
            fourier = fourier_sums(kernel, dim, dx_over_h, kh)
            if fourier.truncation < 1e-14:
                return fourier
        return real_space_sums(kernel, dim, dx_over_h, kh)
    raise ValueError(f"method must be one of auto, real, fourier, both; got {method!r}")


def _mean_cos_squared(geom: BoxGeometry) -> float:
    """Mean of cos²(k·x_a) over the lattice points x_a = (i + ½)Δx (exactly ½ unless 2k aliases)."""
    k = geom.wave_vector
    phases = [np.exp(2j * k[a] * (np.arange(geom.n) + 0.5) * geom.dx) for a in range(geom.dim)]
    mean = 1.0 + 0j
    for p in phases:
        mean *= p.mean()
    return 0.5 + 0.5 * float(mean.real)


# Perfect-lattice equivalents: which closed form each estimator reduces to, by volume.
LATTICE_EQUIVALENT = {volume: {name: e.lattice_form[volume] for name, e in GRADIENTS.items()
                                if e.lattice_form}
                      for volume in ("nominal", "summation")}  # fmt: skip


def predicted_l2(prediction: dict, estimator: str, volume: str = "nominal", metric: str = "l2"):
    """Predicted ``metric`` (``l2`` or ``l2_discretisation``) of ``estimator`` from :func:`predict`.

    None where the estimator has no closed form on the lattice.
    """
    if metric not in ("l2", "l2_discretisation"):
        raise ValueError(f"metric must be l2 or l2_discretisation, got {metric!r}")
    form = LATTICE_EQUIVALENT.get(volume, {}).get(estimator)
    return None if form is None else prediction[f"{metric}_{form}"]


def predict(kernel: Kernel, geom: BoxGeometry, method: str = "auto") -> dict:
    """Exact perfect-lattice errors of the standard, Shepard and corrected gradients for a box.

    Returns a dict with the amplitude ratios ĝ·k̂/|k| of the estimators, the
    non-dimensional L2 errors (as :mod:`sphstudy.core.metrics` defines them), the
    smoothing and discretisation parts, the lattice density S and the method
    used.  :data:`LATTICE_EQUIVALENT` maps the other estimators and volumes onto
    these three forms; :func:`predicted_l2` looks one up.
    """
    kh = geom.wave_vector * geom.h
    sums = lattice_sums(kernel, geom.dim, geom.dx_over_h, kh, method)
    pair = sums if isinstance(sums, tuple) else (sums,)
    primary = pair[0]
    k_norm_h = float(np.linalg.norm(kh))
    rms = math.sqrt(_mean_cos_squared(geom))
    smoothing = float(kernel.fourier(np.array([k_norm_h]), geom.dim)[0])
    density = lattice_density(kernel, geom.dim, geom.dx_over_h)
    out = {
        "kernel": kernel.label,
        "dim": geom.dim,
        "dx_over_h": geom.dx_over_h,
        "h_over_lambda": geom.h_over_lambda,
        "h_over_lambda_requested": geom.h_over_lambda_requested,
        "n": geom.n,
        "method": primary.method,
        "fourier_truncation": primary.truncation,
        "W_hat": smoothing,
        "lattice_density": density,
        "l2_smoothing": abs(smoothing - 1.0) * rms,
    }
    # a support holding no lattice neighbour makes M = 0 (κ₁ = ∞): by the operators'
    # rule every particle then falls back to the difference form, the standard one here
    corrected = primary.gh / primary.matrix if primary.matrix != 0 else primary.gh
    forms = (("standard", primary.gh), ("shepard", primary.gh / density),
             ("corrected", corrected))  # fmt: skip
    for name, gh in forms:
        out[f"gh_{name}"] = [float(c) for c in gh]  # ĝ_a = A₀ cos(k·x_a + φ) gh / h
        out[f"ratio_{name}"] = float(gh @ kh) / k_norm_h**2
        out[f"l2_{name}"] = float(np.linalg.norm(gh - kh)) / k_norm_h * rms
        out[f"l2_discretisation_{name}"] = (
            float(np.linalg.norm(gh - smoothing * kh)) / k_norm_h * rms
        )
    out["correction_matrix"] = primary.matrix
    if len(pair) == 2:
        real, fourier = pair
        out["fourier_minus_real"] = float(
            np.max(np.abs(np.append(fourier.gh - real.gh, fourier.matrix - real.matrix)))
        )
        out["fourier_truncation"] = fourier.truncation
    return out
