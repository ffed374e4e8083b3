r"""A relaxed glass: the periodic box of the lattice scene, its particles settled by SPH dynamics.

The box is sized exactly as the lattice scene sizes it (n per side, Δx, h from Δx/h and
h/λ, whole wavelengths); the particles are the glass of (kernel, d, n, Δx/h, seed and
the rule keys below), relaxed by :mod:`sphstudy.dynamics.relaxation` with the case's own kernel
(each kernel has its own glass, so a geometry group holds one kernel), cached on disk
and scaled by Δx.  Nominal volumes are Δx^d.  Each case records how its glass was
made: ``relax_steps``, ``relax_time_hc``, ``relax_settled``, ``relax_cached``,
``relax_resumed_from_step``, ``relax_seconds`` (0 for a cached glass: the cost was paid
when it was built) and the statistics of the last check.
"""

from __future__ import annotations

import time

from sphstudy.core.kernels import kernel_of
from sphstudy.dynamics.relaxation import (
    RULE_DEFAULTS,
    GlassRule,
    cache_dir,
    glass_key,
    glass_path,
    load_or_relax,
)
from sphstudy.scenes import Scene, lattice_box

# build() imports the numba-compiled particle set: the spec layer imports this module
# (see sphstudy.scenes)

_POSITIVE = (lambda v: v > 0, "a positive number")


def _rule_keys():
    text = {
        "start": ((lambda v: v in ("random", "jittered"), "'random' or 'jittered'"),
                  "the start: uniform random positions, or the lattice with Gaussian jitter"),
        "start_sigma_over_dx": ((lambda v: 0 <= v <= 2, "a number in [0, 2]"),
                                "the jitter of a 'jittered' start, in units of Δx"),
        "form": ((lambda v: v in ("symmetric", "difference"), "'symmetric' or 'difference'"),
                 "the pressure force: the '+' form, or the difference form"),
        "damping_time": (_POSITIVE, "damping time τ, units of h/c"),
        "stress_epsilon": ((lambda v: 0 <= v <= 10, "a number in [0, 10]"),
                           "Monaghan's artificial stress ε (acts where P < 0: never, at P = c²ρ)"),
        "cfl": ((lambda v: 0 < v <= 1, "a number in (0, 1]"), "Courant number of the step"),
        "max_steps": ((lambda v: v >= 1, "a positive integer"), "steps at most"),
        "check_every": ((lambda v: v >= 1, "a positive integer"),
                        "steps between measurements of the disorder statistics"),
        "settle_tolerance": (_POSITIVE, "range of each statistic over the window, relative"),
        "settle_checks": ((lambda v: v >= 2, "an integer >= 2"), "checks in the window"),
        "checkpoint_every": ((lambda v: v >= 1, "a positive integer"),
                             "checks between checkpoints of a relaxation"),
    }  # fmt: skip
    keys = {name: (type(RULE_DEFAULTS[name]), RULE_DEFAULTS[name], *text[name]) for name in text}
    keys["cache"] = (str, "", (lambda v: True, "a directory"),
                     "glass cache directory (default $SPHSTUDY_GLASS_CACHE or "
                     "~/.cache/sphstudy/glass)")
    return keys


class GlassScene(Scene):
    """``scene = "glass"``: see the module docstring."""

    name = "glass"
    keys = _rule_keys()
    axes = ("dx_over_h", "h_over_lambda", "seed")

    def rule(self):
        return GlassRule(**{name: self.params[name] for name in RULE_DEFAULTS})

    def kernel(self):
        return kernel_of(self.params)

    def glass_file(self, geom):
        """Where the cache keeps this case's glass (``relaxation.glass_path``)."""
        key = glass_key(self.kernel().label, geom.dim, geom.n, geom.dx_over_h, self.params["seed"],
                        self.rule())  # fmt: skip
        return glass_path(cache_dir(self.params["cache"]), key)

    def check(self):
        p = self.params
        if p["max_steps"] < p["check_every"] * p["settle_checks"]:
            raise ValueError(f"scene.glass.max_steps = {p['max_steps']} is below check_every × "
                             f"settle_checks = {p['check_every'] * p['settle_checks']}: the "
                             "stopping rule could never be met")  # fmt: skip

    def geometry(self, kappa, max_particles):
        return lattice_box(self.params, kappa, max_particles)

    def identity(self, geom):
        p = self.params
        return (geom.dim, geom.n, geom.box_length, geom.dx_over_h, p["seed"],
                tuple(p["direction"]), self.kernel().label,
                tuple(sorted(vars(self.rule()).items())), p["cache"])  # fmt: skip

    def build(self, geom, domain, dtype):
        from sphstudy.particles.case import ParticleSet

        t0 = time.perf_counter()
        rows, gids, info = load_or_relax(domain.comm, geom.dim, self.kernel(), geom.n,
                                         geom.dx_over_h, self.params["seed"], self.rule(),
                                         cache_dir(self.params["cache"]))  # fmt: skip
        rows = rows * geom.dx
        rows[rows >= geom.box_length] = 0.0
        positions, gids = domain.migrate(rows, gids)
        t1 = time.perf_counter()
        halo = domain.exchange_halo(positions, gids, geom.support_radius)
        t2 = time.perf_counter()
        made = {f"relax_{name}": (float(value) if not isinstance(value, bool) else float(value))
                for name, value in info.items() if name != "ranks"}  # fmt: skip
        made["relax_ranks"] = float(info["ranks"])
        if info["cached"]:
            made["relax_seconds"] = 0.0
        return ParticleSet(
            halo.positions.astype(dtype, copy=False), halo.n_owned, halo.n_owned, halo.gids,
            halo.fill, geom, domain, {"lattice": t1 - t0, "migration": 0.0, "exchange": t2 - t1},
            True, provenance=made,
        )  # fmt: skip

    def halo_fraction(self, geom, kappa):
        return ((geom.n + 2 * kappa / geom.dx_over_h) / geom.n) ** geom.dim
