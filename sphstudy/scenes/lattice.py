"""The periodic cubic lattice, optionally jittered, at one h (the first version's scene).

Positions, sizing and disorder are :mod:`sphstudy.core.lattice`'s; this module only
says how a case's parameters map onto them.  Its cases carry no ``scene``
parameter, so their ids — and every result file written before scenes existed —
stay as they were.
"""

from __future__ import annotations

from sphstudy.scenes import Scene, lattice_box

# build() imports the numba-compiled particle builder: the spec layer imports this module
# (see sphstudy.scenes)


class LatticeScene(Scene):
    """``scene = "lattice"``: n^d particles at (i + ½)Δx, Gaussian jitter σ, periodic box."""

    name = "lattice"
    keys = {}
    sampling = True

    def geometry(self, kappa, max_particles):
        return lattice_box(self.params, kappa, max_particles)

    def identity(self, geom):
        p = self.params
        return (geom.dim, geom.n, geom.box_length, geom.dx_over_h, p["sigma_over_dx"],
                p["seed"], tuple(p["direction"]))  # fmt: skip

    def build(self, geom, domain, dtype):
        from sphstudy.particles.case import build_periodic_set

        return build_periodic_set(geom, self.params["sigma_over_dx"], self.params["seed"], dtype,
                                  domain)  # fmt: skip

    def exact_lattice(self):
        return self.params["sigma_over_dx"] == 0.0

    def halo_fraction(self, geom, kappa):
        return ((geom.n + 2 * kappa / geom.dx_over_h) / geom.n) ** geom.dim
