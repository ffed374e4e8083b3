r"""Box sizing: how a case's Δx/h, h/λ and kernel support become a periodic lattice box.

Plain arithmetic (no numba, no MPI), so the spec layer can refuse an impossible
box before anything is compiled or run; positions and disorder are
:mod:`sphstudy.core.lattice`'s.

Units: the test wavelength is the unit of length, :math:`\lambda = 1`.  For a
plane wave along the integer direction :math:`\mathbf m` (default
:math:`(1,0,\dots)`) with :math:`N_\lambda` wavelengths across the box,
:math:`L = N_\lambda |\mathbf m|` and :math:`\mathbf k = 2\pi N_\lambda\mathbf m/L`,
so :math:`|\mathbf k| = 2\pi/\lambda` and the field is periodic on the box.

Sizing (DESIGN.md): Δx/h is honoured exactly; :math:`n = \mathrm{round}(L/(\Delta x/h
\cdot h/\lambda))` particles per side, so :math:`\Delta x = L/n` and the realised
:math:`h/\lambda = L/(n\,\Delta x/h)` is recorded beside the requested value;
:math:`N_\lambda` grows until the support fits, :math:`\kappa h < L/2`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["BoxGeometry", "size_box", "DEFAULT_MAX_PARTICLES"]

# A 24 GiB machine at a conservative ~600 bytes per particle (positions, ghosts,
# fields and outputs of every estimator) holds about 4e7 particles.
DEFAULT_MAX_PARTICLES = 40_000_000


@dataclass(frozen=True)
class BoxGeometry:
    """A periodic cubic lattice box, everything a case needs to build its particles.

    Attributes
    ----------
    dim : int
        Dimension d.
    n : int
        Particles per side; n**dim in all.
    box_length : float
        L = n Δx in units of the wavelength λ = 1.
    dx, h : float
        Lattice spacing and smoothing length.
    dx_over_h : float
        Exactly as requested.
    h_over_lambda, h_over_lambda_requested : float
        Realised and requested h/λ.
    wavelengths : int
        N_λ, wavelengths across the box along the wave direction.
    direction : tuple of int
        Integer wave direction m.
    kappa : float
        Largest support radius (units of h) the box was sized for.
    """

    dim: int
    n: int
    box_length: float
    dx: float
    h: float
    dx_over_h: float
    h_over_lambda: float
    h_over_lambda_requested: float
    wavelengths: int
    direction: tuple
    kappa: float

    @property
    def n_particles(self) -> int:
        return self.n**self.dim

    @property
    def support_radius(self) -> float:
        return self.kappa * self.h

    @property
    def box_lengths(self) -> tuple:
        return (self.box_length,) * self.dim

    @property
    def periodic(self) -> tuple:
        return (True,) * self.dim

    @property
    def planes(self) -> tuple:
        """Lattice planes per axis: the most ranks an axis of the box can take."""
        return (self.n,) * self.dim

    @property
    def wave_vector(self):
        """k = 2π N_λ m / L, with |k| = 2π (λ = 1), an ndarray."""
        m = np.array(self.direction, dtype=float)
        return 2.0 * math.pi * self.wavelengths * m / self.box_length

    def as_dict(self) -> dict:
        out = asdict(self)
        out["direction"] = list(self.direction)
        out["n_particles"] = self.n_particles
        return out


def check_argument(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition``: the box and lattice argument checks."""
    if not condition:
        raise ValueError(message)


def size_box(
    dim: int,
    dx_over_h: float,
    h_over_lambda: float,
    kappa: float,
    direction=None,
    min_wavelengths: int = 1,
    max_particles: int = DEFAULT_MAX_PARTICLES,
) -> BoxGeometry:
    """Size the periodic box for one case (see the module docstring for the rule).

    Parameters
    ----------
    dim : {1, 2, 3}
    dx_over_h : float
        Δx/h, in (0, 4].
    h_over_lambda : float
        Requested h/λ, in (0, 1].
    kappa : float
        Support radius of the widest kernel that will run on this box, units of h.
    direction : sequence of int, optional
        Integer wave direction, default (1, 0, ...).
    min_wavelengths : int
        Smallest N_λ to try.
    max_particles : int
        Memory budget in particles; larger boxes are refused.

    Raises
    ------
    ValueError
        Any parameter out of range, naming it and the allowed values.
    """
    check_argument(dim in (1, 2, 3), f"dim must be one of (1, 2, 3), got {dim!r}")
    check_argument(
        isinstance(dx_over_h, int | float) and 0 < dx_over_h <= 4,
        f"dx_over_h must be a number in (0, 4], got {dx_over_h!r}",
    )
    check_argument(
        isinstance(h_over_lambda, int | float) and 0 < h_over_lambda <= 1,
        f"h_over_lambda must be a number in (0, 1], got {h_over_lambda!r}",
    )
    check_argument(kappa > 0, f"kappa must be positive, got {kappa!r}")
    direction = tuple(int(c) for c in (direction or (1,) + (0,) * (dim - 1)))
    check_argument(
        len(direction) == dim and any(direction),
        f"direction must be {dim} integers, not all zero, got {direction!r}",
    )
    check_argument(
        isinstance(min_wavelengths, int) and min_wavelengths >= 1,
        f"min_wavelengths must be an integer >= 1, got {min_wavelengths!r}",
    )
    norm_m = math.sqrt(sum(c * c for c in direction))
    # Smallest N_lambda with kappa h < L/2 at the requested h/lambda; then the
    # rounding of n may push h up slightly, so re-check on the realised values.
    wavelengths = max(min_wavelengths, math.floor(2 * kappa * h_over_lambda / norm_m) + 1)
    while True:
        box_length = wavelengths * norm_m
        per_side = box_length / dx_over_h / h_over_lambda  # inf for tiny inputs
        check_argument(  # a loose bound first, so no huge n is ever formed; the exact one follows
            per_side <= max_particles ** (1.0 / dim) + 1.0,
            f"box of about {per_side:.3g}^{dim} particles exceeds the memory budget "
            f"max_particles = {max_particles:,} (dx_over_h={dx_over_h}, "
            f"h_over_lambda={h_over_lambda}, dim={dim})",
        )
        n = max(1, round(per_side))
        dx = box_length / n
        h = dx / dx_over_h
        if kappa * h < box_length / 2:
            break
        wavelengths += 1
    check_argument(
        n**dim <= max_particles,
        f"box of {n}^{dim} = {n**dim:,} particles exceeds the memory budget "
        f"max_particles = {max_particles:,} (dx_over_h={dx_over_h}, "
        f"h_over_lambda={h_over_lambda}, dim={dim})",
    )
    return BoxGeometry(
        dim=dim,
        n=n,
        box_length=box_length,
        dx=dx,
        h=h,
        dx_over_h=float(dx_over_h),
        h_over_lambda=h,  # lambda = 1
        h_over_lambda_requested=float(h_over_lambda),
        wavelengths=wavelengths,
        direction=direction,
        kappa=float(kappa),
    )


