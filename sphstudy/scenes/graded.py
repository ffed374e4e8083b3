r"""A periodic lattice whose spacing varies smoothly along some axes (a graded resolution).

The box is sized exactly as the lattice scene sizes its own
(:func:`sphstudy.core.lattice.size_box`): n planes per axis, box length L, mean spacing
:math:`\bar{\Delta x} = L/n`, and the wave vector fitted to the box.  Along each
axis listed in ``graded_axes`` the lattice is then mapped through a smooth,
periodic, monotone coordinate transformation :math:`x = \varphi(\xi)` chosen so
that the local spacing is

.. math::

    \Delta x(x) = \Delta x_0\,\bigl(1 + a \sin(k x)\bigr), \qquad
    k = \frac{2\pi}{L}, \qquad s = \sqrt{1 - a^2}, \qquad \Delta x_0 = \frac{L}{n s},

with :math:`a` the ``grading`` axis, :math:`0 \le a \le 0.95`.  Then exactly n
particles lie in one period, :math:`\int_0^L dx/\Delta x(x) = L/(\Delta x_0 s) = n`,
and the spacing runs from :math:`\Delta x_0(1 - a)` to :math:`\Delta x_0(1 + a)`.

Map
---
The lattice coordinate ξ is the lattice scene's own: sites
:math:`(i + \tfrac12)\,L/n`, displaced by :math:`\sigma/\Delta x \cdot (L/n)\,g`
with g the counter-based Gaussian of (seed, gid)
(:func:`sphstudy.core.lattice.gaussian_displacements`), wrapped into [0, L).  On
:math:`\xi \in (-L/2, L/2]`

.. math::

    \varphi(\xi) = \frac{2}{k}\arctan\!\Bigl(s \tan\frac{k\xi}{2} - a\Bigr),

extended by :math:`\varphi(\xi + mL) = \varphi(\xi) + mL` and wrapped into
[0, L).  It solves

.. math::

    \frac{d\varphi}{d\xi} = \frac{1 + a \sin(k\varphi)}{s}
    \;\Bigl(= \frac{s}{1 - a \sin(k\xi - \beta)},\ \sin\beta = a\Bigr),

so neighbours at :math:`\Delta\xi = L/n` sit :math:`\Delta x_0(1 + a\sin kx)` apart
(in the continuum sense: spacing = Δξ · dφ/dξ).  Because the jitter is applied in
ξ, σ/Δx is relative to the *local* spacing.  At :math:`a = 0` no map is applied
at all (``atan(tan(·))`` is not the identity bit for bit), so the particle set is
the lattice scene's, bit for bit.

Smoothing length and volume
---------------------------
The scene's own rule is "h = η × local spacing", :math:`\eta = 1/(\Delta x/h)`:

.. math::

    V_a = \bar{\Delta x}^{\,d} \prod_{i \in \text{graded}} \varphi'(\xi_{a,i}),
    \qquad h_a = \eta\, V_a^{1/d},

:math:`V_a` being also the particle's nominal volume.  Summed over the lattice at
σ = 0 the volumes are a midpoint rule of the periodic, analytic Jacobian
:math:`s/(1 - a\cos\psi) = 1 + 2\sum_{m \ge 1} r^m \cos m\psi`,
:math:`r = (1 - s)/a`, :math:`\psi = k\xi - \beta - \pi/2`, which aliases only the
modes m = n, 2n, …: per graded axis

.. math::

    \sum_j \frac{L}{n}\,\varphi'(\xi_j) = L\,\Bigl(1 + 2\,\mathrm{Re}\frac{z}{1 - z}\Bigr),
    \qquad z = r^n e^{i n \psi_0},\ \psi_0 = \frac{\pi}{n} - \beta - \frac{\pi}{2},

so :math:`\sum_a V_a = L^d` to a relative :math:`2 g\, r^n/(1 - r^n)` at most
(per axis below 1e-12 for a = 0.5 from n = 22 planes).  The
geometry's ``h`` stays the mean-spacing :math:`h = \bar{\Delta x}/(\Delta x/h)`:
it is what ``h_over_lambda`` refers to; ``h_min`` and ``h_max`` are the extremes
of the rule,

.. math::

    h_{\max/\min} = \eta\,\bar{\Delta x}\,
    \Bigl(\frac{1 \pm a}{s}\Bigr)^{g/d},

with g graded axes of d.  A case is refused where :math:`\kappa h_{\max} \ge L/2`
(the halo would wrap).

Every particle is a target (a periodic box, ``whole_box``); no regions.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sphstudy.scenes import LATTICE_AXES, DerivedGeometry, Scene, lattice_box

# build() imports the numba-compiled lattice and particle modules: the spec layer imports
# this module (see sphstudy.scenes)

__all__ = ["GradedScene", "GradedGeometry", "graded_map", "graded_jacobian"]


def graded_map(xi, grading: float, box_length: float):
    r"""The map :math:`x = \varphi(\xi)` of the module docstring, unwrapped, for any real ξ.

    Parameters
    ----------
    xi : array_like
        Lattice coordinates (any real values).
    grading : float
        a, in [0, 1).
    box_length : float
        L.

    Returns
    -------
    ndarray
        :math:`\varphi(\xi) = \tfrac{2}{k}\arctan(s\tan(k(\xi - mL)/2) - a) + mL`,
        m the nearest integer to ξ/L; continuous and strictly increasing, with
        :math:`\varphi(\xi + L) = \varphi(\xi) + L`.  Wrap it into [0, L) for a position.

    Notes
    -----
    With :math:`u = k(\xi - mL)/2` it is evaluated as
    :math:`\arctan(s\tan u - a) = \operatorname{atan2}(s\sin u - a\cos u, \cos u)`, equal
    for :math:`|u| < \pi/2` and continuous through the joins :math:`u = \pm\pi/2` of the
    periods, where a rounded u just past π/2 would turn tan u to −∞ and jump by L.
    """
    xi = np.asarray(xi, dtype=float)
    s = math.sqrt(1.0 - grading * grading)
    periods = np.round(xi / box_length)
    half_angle = math.pi / box_length * (xi - periods * box_length)  # k ξ/2, in [−π/2, π/2]
    cos = np.cos(half_angle)
    # 2/k = L/π
    return (box_length / math.pi * np.arctan2(s * np.sin(half_angle) - grading * cos, cos)
            + periods * box_length)


def graded_jacobian(x, grading: float, box_length: float):
    r""":math:`d\varphi/d\xi = (1 + a\sin(kx))/s` at the mapped positions x (local spacing / Δx̄)."""
    s = math.sqrt(1.0 - grading * grading)
    return (1.0 + grading * np.sin(2.0 * math.pi / box_length * np.asarray(x, float))) / s


@dataclass(frozen=True)
class GradedGeometry(DerivedGeometry):
    """The lattice box of the case, graded along ``graded_axes`` with amplitude ``grading``.

    ``base`` is the periodic box (its n, L, Δx̄ = L/n, h = Δx̄/(Δx/h), wave vector);
    every attribute not defined here is the base's.
    """

    base: object
    grading: float
    graded_axes: tuple

    @property
    def dx0(self) -> float:
        """Δx₀ = L/(n s): the spacing where sin(kx) = 0."""
        return self.base.box_length / (self.base.n * math.sqrt(1.0 - self.grading**2))

    def _h_extreme(self, sign: int) -> float:
        # h = η V^(1/d): the extreme local spacing Δx₀(1 ± a) along each graded axis,
        # Δx̄ along the others, combined through the cell volume
        stretch = (1.0 + sign * self.grading) * self.dx0 / self.base.dx
        return self.base.h * stretch ** (len(self.graded_axes) / self.base.dim)

    @property
    def h_min(self) -> float:
        return self.base.h if self.grading == 0 else self._h_extreme(-1)

    @property
    def h_max(self) -> float:
        return self.base.h if self.grading == 0 else self._h_extreme(+1)

    @property
    def support_radius(self) -> float:
        """κ h_max: the widest support of the set."""
        return self.base.kappa * self.h_max

    def as_dict(self) -> dict:
        out = self.base.as_dict()
        out.update(grading=self.grading, graded_axes=list(self.graded_axes), dx0=self.dx0,
                   h_min=self.h_min, h_max=self.h_max)  # fmt: skip
        return out


def _distinct_axes(value) -> bool:
    return (bool(value) and len(set(value)) == len(value)
            and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value))


class GradedScene(Scene):
    """``scene = "graded"``: see the module docstring."""

    name = "graded"
    varies_h = True
    keys = {
        "graded_axes": (list, [0], (_distinct_axes, "a non-empty list of distinct axis indices "
                                                    "(integers in [0, dim))"),
                        "the axes along which the spacing varies as Δx₀(1 + a sin 2πx/L)"),
    }  # fmt: skip
    axes = LATTICE_AXES + ("grading",)

    def check(self):
        p = self.params
        bad = [i for i in p["graded_axes"] if i >= p["dim"]]
        if bad:
            raise ValueError(f"scene.graded.graded_axes = {p['graded_axes']} names axis "
                             f"{bad[0]}, beyond dim = {p['dim']}; allowed: distinct axis "
                             f"indices in [0, {p['dim']})")  # fmt: skip
        if not 0.0 <= p["grading"] < 1.0:  # s = √(1 − a²) and the spacing must stay positive
            raise ValueError(f"grading = {p['grading']} must be in [0, 1)")

    def geometry(self, kappa, max_particles):
        p = self.params
        base = lattice_box(p, kappa, max_particles)
        geom = GradedGeometry(base, float(p["grading"]), tuple(p["graded_axes"]))
        half = base.box_length / 2
        if not kappa * geom.h_max < half:
            # the largest a with κ h_max < L/2: ((1+a)/(1−a))^(g/2d) < L/(2κh) =: √R
            ratio = (half / (kappa * base.h)) ** (2 * base.dim / len(geom.graded_axes))
            limit = (ratio - 1) / (ratio + 1)
            raise ValueError(f"grading = {geom.grading:g} along axes {list(geom.graded_axes)} "
                             f"gives h_max = {geom.h_max:.4g}, and the support kappa h_max = "
                             f"{kappa * geom.h_max:.4g} reaches half the box L/2 = {half:.4g} "
                             f"(the halo would wrap); this box allows grading < {limit:.4f}, "
                             "or take a smaller h_over_lambda")  # fmt: skip
        return geom

    def identity(self, geom):
        p = self.params
        return (geom.dim, geom.n, geom.box_length, geom.dx_over_h, p["sigma_over_dx"],
                p["seed"], tuple(p["direction"]), geom.grading, geom.graded_axes)  # fmt: skip

    def build(self, geom, domain, dtype):
        from sphstudy.core.lattice import lattice_positions
        from sphstudy.particles.case import ParticleSet, build_periodic_set

        p = self.params
        sigma, seed = p["sigma_over_dx"], p["seed"]
        if geom.grading == 0:  # no map at all: the lattice scene's particles, bit for bit
            return build_periodic_set(geom, sigma, seed, dtype, domain)
        t0 = time.perf_counter()
        gids = domain.owned_gids()
        length = geom.box_length
        # ξ: the jittered, wrapped lattice; the map then moves particles across rank slabs
        positions = lattice_positions(geom, gids, sigma, seed, periodic=True)
        jacobian = np.ones(gids.size)
        for axis in geom.graded_axes:
            x = np.mod(graded_map(positions[:, axis], geom.grading, length), length)
            x[x >= length] = 0.0  # np.mod can return L itself for tiny negative inputs
            positions[:, axis] = x
            jacobian *= graded_jacobian(x, geom.grading, length)
        volume = geom.dx**geom.dim * jacobian
        h = geom.h * jacobian ** (1.0 / geom.dim)  # η V^(1/d), η Δx̄ = h of the mean spacing
        t1 = time.perf_counter()
        owned, gids, volume, h = domain.migrate(positions, gids, volume, h)
        t2 = time.perf_counter()
        halo = domain.exchange_halo(owned, gids, None, supports=geom.kappa * h)
        both = halo.fill(np.column_stack([h, volume]))  # one field exchange for the two
        t3 = time.perf_counter()
        return ParticleSet(
            halo.positions.astype(dtype, copy=False), halo.n_owned, halo.n_owned, halo.gids,
            halo.fill, geom, domain,
            {"lattice": t1 - t0, "migration": t2 - t1, "exchange": t3 - t2}, True,
            h=np.ascontiguousarray(both[:, 0]), nominal_volume=np.ascontiguousarray(both[:, 1]),
        )  # fmt: skip

    def exact_lattice(self):
        return self.params["grading"] == 0.0 and self.params["sigma_over_dx"] == 0.0

    def halo_fraction(self, geom, kappa):
        ghost = 2.0 * kappa * geom.h_max
        return ((geom.box_length + ghost) / geom.box_length) ** geom.dim
