r"""A jittered lattice slab with vacuum beyond both faces of its last axis (a free surface).

Periodic along every axis but the last, open along the last (z in 3D): supports
near the two faces are truncated, as at the free surface of a liquid or the edge
of a star.  The periodic axes are sized exactly as the lattice scene sizes its box
(:func:`sphstudy.core.lattice.size_box`, whole wavelengths along the wave direction,
which must lie in the periodic axes); the slab holds
:math:`n_z = \max(1, \mathrm{round}(t\,h/\Delta x))` lattice planes at
:math:`(i + \tfrac12)\Delta x`, with :math:`t` = ``thickness_over_h``, so its faces
are at :math:`z = 0` and :math:`z = L_z = n_z\Delta x`, half a spacing beyond the
outermost planes.  Jitter is the lattice's (keyed by (seed, gid)); particles
are not wrapped along the open axis.

Every particle is a target.  Beside all targets the errors are measured on two
regions, by the distance :math:`d_a = \min(z_a, L_z - z_a)` from the nearer face:
``interior`` (:math:`d_a > \kappa h`, whole support inside the slab) and
``surface`` (:math:`d_a \le \kappa h`, truncated support), κ the case's kernel's,
and as a profile of the L2 error against :math:`d_a/h` in bins of ``profile_bin_h``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sphstudy.scenes import DerivedGeometry, Scene, lattice_box

# build() imports the numba-compiled lattice and particle modules: the spec layer imports
# this module (see sphstudy.scenes)


@dataclass(frozen=True)
class SlabGeometry(DerivedGeometry):
    """A lattice box periodic along all axes but the last, which holds ``n_open`` planes.

    ``base`` is the periodic box the other axes come from (its n, Δx, h, wave vector).
    """

    base: object
    n_open: int
    profile_bin_h: float

    @property
    def box_lengths(self) -> tuple:
        return (self.base.box_length,) * (self.dim - 1) + (self.n_open * self.dx,)

    @property
    def periodic(self) -> tuple:
        return (True,) * (self.dim - 1) + (False,)

    @property
    def planes(self) -> tuple:
        return (self.base.n,) * (self.dim - 1) + (self.n_open,)

    @property
    def n_particles(self) -> int:
        return self.base.n ** (self.dim - 1) * self.n_open

    @property
    def profile_edges(self) -> list:
        """Bin edges of d/h, 0 to the slab's mid-plane."""
        half = self.n_open * self.dx / 2 / self.h
        bins = max(1, math.ceil(half / self.profile_bin_h - 1e-9))
        return [i * self.profile_bin_h for i in range(bins)] + [half]

    def as_dict(self) -> dict:
        out = self.base.as_dict()
        out.update(n_particles=self.n_particles, n_open=self.n_open,
                   box_lengths=list(self.box_lengths),
                   thickness_over_h=self.n_open * self.dx / self.h,
                   profile_edges_over_h=self.profile_edges,
                   profile_bin_h=self.profile_bin_h)  # fmt: skip
        return out


class FreeSurfaceScene(Scene):
    """``scene = "free_surface"``: see the module docstring."""

    name = "free_surface"
    keys = {
        "thickness_over_h": (float, 12.0, (lambda v: 1.0 <= v <= 1000.0, "a number in [1, 1000]"),
                             "slab thickness in units of h (an integer number of planes)"),
        "profile_bin_h": (float, 0.5, (lambda v: 0.05 <= v <= 100.0, "a number in [0.05, 100]"),
                          "width of the error-profile bins, in units of h"),
    }  # fmt: skip
    fields = ("sine",)  # the wave must not depend on z; a product of sines would

    def check(self):
        p = self.params
        if p["dim"] < 2:
            raise ValueError("scene free_surface needs dim 2 or 3 (the last axis is open)")
        if p["direction"][-1] != 0:
            raise ValueError(f"scene free_surface: direction = {p['direction']} must have 0 in "
                             "its last entry (the wave lies in the periodic axes)")  # fmt: skip

    def geometry(self, kappa, max_particles):
        p = self.params
        # the budget is the slab's, not the cube's that sizes its periodic axes
        base = lattice_box(p, kappa, 10**18)
        n_open = max(1, round(p["thickness_over_h"] * base.h / base.dx))
        geom = SlabGeometry(base, n_open, p["profile_bin_h"])
        if geom.n_particles > max_particles:
            raise ValueError(f"slab of {geom.n_particles:,} particles exceeds the memory budget "
                             f"max_particles = {max_particles:,}")  # fmt: skip
        return geom

    def identity(self, geom):
        p = self.params
        return (geom.dim, geom.n, geom.n_open, geom.box_length, geom.dx_over_h,
                p["sigma_over_dx"], p["seed"], tuple(p["direction"]), p["profile_bin_h"])

    def build(self, geom, domain, dtype):
        from sphstudy.core.lattice import gaussian_displacements
        from sphstudy.particles.case import ParticleSet

        p = self.params
        t0 = time.perf_counter()
        gids = domain.owned_gids()
        index = np.empty((gids.size, geom.dim), dtype=np.int64)
        rest = gids.copy()
        for axis, planes in enumerate(geom.planes):
            index[:, axis] = rest % planes
            rest //= planes
        owned = (index + 0.5) * geom.dx
        if p["sigma_over_dx"] > 0:
            owned += p["sigma_over_dx"] * geom.dx * gaussian_displacements(gids, geom.dim,
                                                                           p["seed"])
        periodic = owned[:, :-1]
        periodic[:] = np.mod(periodic, geom.box_length)
        periodic[periodic >= geom.box_length] = 0.0
        t1 = time.perf_counter()
        owned, gids = domain.migrate(owned, gids)
        t2 = time.perf_counter()
        halo = domain.exchange_halo(owned, gids, geom.support_radius)
        t3 = time.perf_counter()
        z = owned[:, -1]
        depth = np.minimum(z, geom.box_lengths[-1] - z)

        def regions(kappa):  # each kernel's own layer: truncated supports, κh deep
            surface = depth <= kappa * geom.h
            return {"interior": ~surface, "surface": surface}

        return ParticleSet(
            halo.positions.astype(dtype, copy=False), halo.n_owned, halo.n_owned, halo.gids,
            halo.fill, geom, domain,
            {"lattice": t1 - t0, "migration": t2 - t1, "exchange": t3 - t2}, True,
            regions=regions,
            profile=(np.maximum(depth, 0.0) / geom.h, np.array(geom.profile_edges)),
        )  # fmt: skip
