r"""``scene = "poiseuille"``: plane Poiseuille flow from rest, against Morris's exact series.

A dynamic scene like the vortex (:mod:`sphstudy.scenes.vortex`, whose keys and case loop it
shares): a case is one run of weakly compressible viscous SPH
(:mod:`sphstudy.dynamics.viscous`) in the channel y ∈ [0, L], L = 1, between fixed walls of
dummy particles with the boundary condition of Adami, Hu & Adams (2012), periodic along x
(length L) and, in 3D, z; a body force F = 8ν along x drives it from rest to the steady
parabola of peak U = 1 (Morris, Fox & Zhu 1997, §4.1, there at Re = UL/ν = 0.0125).  The
grid's axes say

* ``dx_over_h`` — Δx/h (Graham & Hughes 2007 compare h = Δx and h = 1.5Δx: 1 and 2/3);
* ``h_over_lambda`` — the resolution h/L: :math:`n = 1/(\Delta x/h \cdot h/L)` fluid
  particles across the channel (and along x), whole and at least 8;
* ``estimator`` — ``symmetric`` only (the "+" pressure force); the viscous operator is the
  scene key ``operator``;
* ``kernel`` — the kernel of every sum; the walls are ⌈κh/Δx⌉ layers, a whole support.

Measured at the final time :math:`t = \tau L^2/\nu` (``viscous_time`` τ, default 0.4: the
flow at 98 % of its steady peak), against :func:`sphstudy.dynamics.viscous.
poiseuille_exact` at each fluid particle's height:

* ``channel_l2``: :math:`\sqrt{\langle|\mathbf v - u_{exact}(y)\hat{\mathbf x}|^2\rangle}`
  over the fluid particles, in units of U;
* ``channel_linf``: the largest :math:`|\mathbf v - u_{exact}\hat{\mathbf x}|` over U;
* ``flow_rate_error``: the mean fluid u over the exact mean
  :math:`\bar u(t) = FL^2/12\nu - \sum_n 8FL^2/(\nu\pi^4(2n+1)^4)e^{-(2n+1)^2\pi^2\nu
  t/L^2}`, minus 1;
* the series ``times`` and ``flow_rate`` (the mean fluid u) at every step.

Refused before any work: d = 1, n not whole or below 8, ``estimator`` other than
``symmetric``, and the axes a run does not read (σ/Δx must be 0 — the channel starts on its
lattice — volume, precision, h rule and form) away from their defaults.
"""

from __future__ import annotations

import math

from sphstudy.scenes.runs import heartbeat
from sphstudy.scenes.vortex import VortexScene, WalledGeometry, wall_layers_for

__all__ = ["PoiseuilleScene", "POISEUILLE_METRICS"]

POISEUILLE_METRICS = ("channel_l2", "channel_linf", "flow_rate_error")


class PoiseuilleScene(VortexScene):
    """Plane Poiseuille flow (module notes): each case one run of viscous SPH between walls."""

    name = "poiseuille"
    keys = {
        "operator": VortexScene.keys["operator"],
        "reynolds": (float, 0.0125, (lambda v: 0.0 < v <= 1e3, "a number in (0, 1000]"),
                     "Reynolds number U L/nu of the steady flow (U = 1 its peak, L = 1)"),
        "viscous_time": (float, 0.4, (lambda v: 0.0 < v <= 10.0, "a number in (0, 10]"),
                         "final time in units of L^2/nu, where the errors are measured"),
        "sound_over_speed": VortexScene.keys["sound_over_speed"],
        "background": VortexScene.keys["background"],
        "cfl": VortexScene.keys["cfl"],
    }  # fmt: skip
    metrics = POISEUILLE_METRICS

    def check(self):
        self.check_run((2, 3), lattice_start=True)

    def geometry(self, kappa, max_particles):
        p = self.params
        n, dim = self.side(), p["dim"]
        layers = wall_layers_for(kappa, p["dx_over_h"])
        rows = n + 2 * layers
        count = n * rows * n ** (dim - 2)
        if count > max_particles:
            raise ValueError(f"channel of {count:,} particles (walls included) exceeds the "
                             f"memory budget max_particles = {max_particles:,}")
        dx = 1.0 / n
        h = dx / p["dx_over_h"]
        if not kappa * h < 0.5:
            raise ValueError(f"scene poiseuille: the support κh = {kappa * h:.4g} is not "
                             f"below half the periodic length (1/2); take a smaller "
                             f"h_over_lambda")  # fmt: skip
        planes = (n, rows) + (n,) * (dim - 2)
        lengths = (1.0, rows / n) + (1.0,) * (dim - 2)
        periodic = (True, False) + (True,) * (dim - 2)
        return WalledGeometry(dim, n, count, h, dx, p["dx_over_h"], h, p["h_over_lambda"],
                                  lengths, periodic, planes, float(kappa), (0.0,) * dim,
                                  layers)  # fmt: skip

    def halo_fraction(self, geom, kappa):
        return (geom.n + 2 * kappa / geom.dx_over_h) / geom.n

    def steps_estimate(self) -> float:
        """The steps to t: Δt the smaller of C h/(c₀ + U) and 0.125 h²/ν
        (:func:`sphstudy.dynamics.viscous.fluid_time_step`; the force limit does not bind)."""
        p = self.params
        h = 1.0 / (self.side() * p["dx_over_h"])
        dt = min(p["cfl"] * h / (p["sound_over_speed"] + 1.0), 0.125 * h * h * p["reynolds"])
        return p["viscous_time"] * p["reynolds"] / dt

    @classmethod
    def warm_up(cls, kernels) -> None:
        """Load (or compile) the fluid's and the walls' numba kernels on a tiny channel."""
        from mpi4py import MPI

        from sphstudy.dynamics.viscous import (
            fluid_step,
            fluid_time_step,
            poiseuille,
            poiseuille_domain,
            wall_layers,
        )

        for kernel in kernels:
            domain = poiseuille_domain(MPI.COMM_SELF, 2, 8, wall_layers(kernel, 1.0))
            state, law, _ = poiseuille(domain, 8, kernel, dx_over_h=1.0)
            for _ in range(2):
                fluid_step(state, law, fluid_time_step(state, law))
            domain.free()

    def run_group(self, geom, cases, comm, grid=None) -> list:
        from sphstudy.scenes.runs import run_cases
        from sphstudy.scenes.vortex import MAX_STEPS_FACTOR

        limit = max(1000, math.ceil(MAX_STEPS_FACTOR * self.steps_estimate()))
        return run_cases(geom, cases, comm, grid,
                         lambda case, domain: _run(self.params, geom, case.kernel, domain, limit),
                         POISEUILLE_METRICS)


def exact_flow_rate(t, nu, force, terms=200) -> float:
    r"""The exact mean velocity across the channel (L = 1; module notes)."""
    total = force / (12.0 * nu)
    for k in range(terms):
        m = 2 * k + 1
        total -= 8.0 * force / (nu * math.pi**4 * m**4) * math.exp(-(m * math.pi) ** 2 * nu * t)
    return total


def _run(p, geom, kernel, domain, max_steps) -> dict:
    """One run to τL²/ν and its measurements (every rank the same)."""
    import numpy as np

    from sphstudy.dynamics.viscous import fluid_step, fluid_time_step, poiseuille, poiseuille_exact

    state, law, layers = poiseuille(domain, geom.n, kernel, p["reynolds"], p["operator"],
                                    p["dx_over_h"], p["sound_over_speed"], p["background"],
                                    p["cfl"], geom.layers)  # fmt: skip
    t_end = p["viscous_time"] / law.nu
    beat = heartbeat(f"poiseuille n = {geom.n}, {p['operator']}", domain.comm)
    times, rates = [0.0], [_flow_rate(state)]
    while state.time < t_end * (1 - 1e-12):
        if state.steps >= max_steps:
            raise ArithmeticError(f"poiseuille: {state.steps} steps reached t = "
                                  f"{state.time:.4g} of {t_end:g} (at most {max_steps} "
                                  f"allowed): the time step collapsed")  # fmt: skip
        fluid_step(state, law, min(fluid_time_step(state, law), t_end - state.time))
        beat(lambda: f"t = {state.time:.4g} of {t_end:g}, {state.steps:,} steps")
        times.append(state.time)
        rates.append(_flow_rate(state))
    fluid = ~state.wall
    error = state.velocities[fluid].copy()
    error[:, 0] -= poiseuille_exact(state.positions[fluid, 1] - layers * geom.dx, state.time,
                                    law.nu, law.body_force[0])  # fmt: skip
    local = {"sq": float((error**2).sum()), "count": float(len(error))}
    worst = float(np.sqrt((error**2).sum(axis=1)).max(initial=0.0))
    total = domain.reduce_sums(local | {"worst": worst}, ("sq", "count"), ("worst",))
    exact_rate = exact_flow_rate(state.time, law.nu, law.body_force[0])
    return {"channel_l2": math.sqrt(total["sq"] / total["count"]),
            "channel_linf": total["worst"], "flow_rate_error": rates[-1] / exact_rate - 1.0,
            "steps": state.steps, "time": state.time, "times": times,
            "flow_rate": rates}  # fmt: skip


def _flow_rate(state) -> float:
    """The mean u of the fluid particles over every rank."""
    fluid = ~state.wall
    local = {"u": float(state.velocities[fluid, 0].sum()), "n": float(fluid.sum())}
    total = state.domain.reduce_sums(local, ("u", "n"), ())
    return total["u"] / total["n"]
