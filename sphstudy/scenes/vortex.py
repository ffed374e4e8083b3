r"""``scene = "taylor_green"``: the Taylor–Green vortex run to a final time against its exact decay.

Like the shock tube (:mod:`sphstudy.scenes.tube`), a run rather than a particle set: a case
is one run of weakly compressible viscous SPH (:mod:`sphstudy.dynamics.viscous`) on the
periodic box :math:`[0, 1)^d` (d = 2, or 3 with the 2D flow extruded along z), from the
exact velocity and pressure, and its record holds the measurements at the final time.  The
grid's axes say

* ``dx_over_h`` — Δx/h (Graham & Hughes 2007 compare h = Δx and h = 1.5Δx: 1 and 2/3);
* ``h_over_lambda`` — the resolution h/λ, λ = 1 the vortex's wavelength and the box:
  :math:`n = 1/(\Delta x/h \cdot h/\lambda)` particles per side, which must be whole;
* ``sigma_over_dx`` and ``seed`` — a jittered start (0: the perfect lattice);
* ``estimator`` — ``symmetric`` only: the pressure force is the "+" form; the viscous
  operator is the scene key ``operator`` (``morris``, ``monaghan`` or ``corrected``), one
  per campaign;
* ``kernel`` — the kernel of every sum.

The scene key ``transport`` (p_b/ρ₀c₀², 0 by default) turns on the transport velocity of
Adami, Hu & Adams (2013): the positions drift with ṽ = v + ½Δt â, â the acceleration of
a uniform background pressure p_b, the momentum equation gains the artificial stress of
ρ v ⊗ (ṽ − v), and the density is summed instead of evolved
(:func:`sphstudy.dynamics.viscous.fluid_step`).

Measured at the final time t (``t_end``), U = 1:

* ``velocity_l2``: :math:`\sqrt{\langle|\mathbf v - \mathbf v_{exact}|^2\rangle}` over the
  particles, divided by the exact RMS speed :math:`e^{-8\pi^2\nu t}/\sqrt 2`;
* ``velocity_linf``: the largest :math:`|\mathbf v - \mathbf v_{exact}|` over
  :math:`e^{-8\pi^2\nu t}`;
* ``decay_rate``: the least-squares slope of ln of the RMS speed against t over
  :math:`[t_{fit}, t]` (``fit_from``), and ``decay_rate_error`` its ratio to the exact
  :math:`8\pi^2\nu` minus 1;
* ``momentum_change``: :math:`|\sum m\mathbf v(t) - \sum m\mathbf v(0)|` over
  :math:`\sum m|\mathbf v|` at t (the start's total is zero on the lattice, not on a
  jittered start; the morris and monaghan operators conserve it pair by pair, the
  corrected one does not);
* ``kinetic_energy``: the series :math:`\tfrac12\sum m v^2` at every step beside ``times``.

Refused before any work: d = 1, n not whole or below 8, a jittered start without a seed's
meaning (σ/Δx < 0), a fitting window outside (0, t), and the axes a run does not read
(volume, precision, h rule and form) away from their defaults.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from sphstudy.scenes import LATTICE_AXES, Scene
from sphstudy.scenes.runs import check_unread_axes, heartbeat

__all__ = ["VortexScene", "VortexGeometry", "WalledGeometry", "VORTEX_METRICS", "decay_rate",
           "wall_layers_for"]

VORTEX_METRICS = ("velocity_l2", "velocity_linf", "decay_rate", "decay_rate_error",
                  "momentum_change")  # fmt: skip
OPERATORS = ("morris", "monaghan", "corrected")  # dynamics.viscous.OPERATORS (a test pins it)
# the cost model (one rank, 2-core EPYC beside a CI run, 2026-12-25: 24² quintic, h = 1.3Δx,
# to t = 0.1 in 81 steps and 0.21 s)
SECONDS_PER_PARTICLE_STEP = 5e-6
MAX_STEPS_FACTOR = 20.0


def wall_layers_for(kappa, dx_over_h) -> int:
    """Wall layers of spacing Δx that hold a whole support κh: ⌈κ/(Δx/h)⌉ (the scenes' copy
    of :func:`sphstudy.dynamics.viscous.wall_layers`, without importing numba; a test pins
    them together)."""
    return math.ceil(kappa / dx_over_h - 1e-9)


@dataclass(frozen=True)
class VortexGeometry:
    """The vortex box's sizes, in the attributes every layer of a campaign reads."""

    dim: int
    n: int
    n_particles: int
    h: float
    dx: float
    dx_over_h: float
    h_over_lambda: float
    h_over_lambda_requested: float
    box_lengths: tuple
    periodic: tuple
    planes: tuple
    kappa: float
    wave_vector: tuple

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class WalledGeometry(VortexGeometry):
    """A run between walls (the channel, the cavity): ``n`` fluid particles across,
    ``layers`` of wall on each walled side."""

    layers: int = 0


class VortexScene(Scene):
    """The Taylor–Green vortex (module notes): each case one run of viscous SPH."""

    name = "taylor_green"
    keys = {
        "operator": (str, "morris", (lambda v: v in OPERATORS, f"one of {list(OPERATORS)}"),
                     "viscous operator: morris (Brookshaw form), monaghan (Monaghan 2005) or "
                     "corrected (the corrected Laplacian, exact for quadratics)"),
        "reynolds": (float, 100.0, (lambda v: 0.0 < v <= 1e4, "a number in (0, 10000]"),
                     "Reynolds number U L/nu (U = 1, L = 1)"),
        "t_end": (float, 0.5, (lambda v: 0.0 < v <= 100.0, "a number in (0, 100]"),
                  "final time, where the errors are measured"),
        "fit_from": (float, 0.1, (lambda v: 0.0 <= v < 100.0, "a number in [0, 100)"),
                     "start of the decay-rate fit (t_fit < t_end)"),
        "sound_over_speed": (float, 10.0, (lambda v: 2.0 <= v <= 100.0, "a number in [2, 100]"),
                             "c0/U: the weak compressibility"),
        "background": (float, 1.0, (lambda v: 0.0 <= v <= 1e3, "a number in [0, 1000]"),
                       "background pressure P0 in units of rho0 U^2"),
        "cfl": (float, 0.25, (lambda v: 0.0 < v <= 1.0, "a number in (0, 1]"),
                "Courant number C of the time step"),
        "transport": (float, 0.0, (lambda v: 0.0 <= v <= 10.0, "a number in [0, 10]"),
                      "transport-velocity background pressure p_b in units of rho0 c0^2 "
                      "(Adami, Hu & Adams 2013 take 1; 0: off); with it the density is "
                      "summed"),
    }  # fmt: skip
    axes = LATTICE_AXES
    fields = ("sine",)  # no test function is evaluated; the campaign default is accepted
    dynamic = True
    metrics = VORTEX_METRICS

    def side(self) -> int:
        """n particles per side (refused unless whole and at least 8)."""
        p = self.params
        n = 1.0 / (p["dx_over_h"] * p["h_over_lambda"])
        if abs(n - round(n)) > 1e-9 * n or round(n) < 8:
            raise ValueError(f"scene {self.name}: 1/(dx_over_h h_over_lambda) = {n:.6g} "
                             f"particles per side must be a whole number of at least 8; take "
                             f"h_over_lambda = 1/(n dx_over_h), e.g. "
                             f"{1.0 / (max(8, round(n)) * p['dx_over_h']):.6g}")  # fmt: skip
        return round(n)

    def check_run(self, dims, lattice_start=False):
        """The refusals every viscous-flow scene shares: the "+" force, ``dims``, a lattice
        start where ``lattice_start``, the unread axes, a whole n."""
        p = self.params
        if p["estimator"] != "symmetric":
            raise ValueError(f"scene {self.name} runs the \"+\" pressure force (estimator = "
                             f"'symmetric'); the viscous operator is scene.{self.name}."
                             f"operator ({', '.join(OPERATORS)}); got estimator "
                             f"{p['estimator']!r}")  # fmt: skip
        if p["dim"] not in dims:
            raise ValueError(f"scene {self.name} is {' or '.join(f'{d}D' for d in dims)}; "
                             f"campaign.dim = {p['dim']}")
        if lattice_start and p["sigma_over_dx"] != 0.0:
            raise ValueError(f"scene {self.name} starts on its lattice: sigma_over_dx must be "
                             f"0, got {p['sigma_over_dx']!r}")
        check_unread_axes(self.name, p, "a run in float64 at one h")
        return self.side()

    def check(self):
        p = self.params
        self.check_run((2, 3))
        if not p["fit_from"] < p["t_end"]:
            raise ValueError(f"scene.taylor_green.fit_from = {p['fit_from']:g} must be below "
                             f"t_end = {p['t_end']:g}")

    def geometry(self, kappa, max_particles):
        p = self.params
        n, dim = self.side(), p["dim"]
        count = n**dim
        if count > max_particles:
            raise ValueError(f"vortex of {count:,} particles exceeds the memory budget "
                             f"max_particles = {max_particles:,}")
        dx = 1.0 / n
        h = dx / p["dx_over_h"]
        if not kappa * h < 0.5:
            raise ValueError(f"scene taylor_green: the support κh = {kappa * h:.4g} is not "
                             f"below half the box (1/2); take a smaller h_over_lambda")
        return VortexGeometry(dim, n, count, h, dx, p["dx_over_h"], h, p["h_over_lambda"],
                              (1.0,) * dim, (True,) * dim, (n,) * dim, float(kappa),
                              (0.0,) * dim)  # fmt: skip

    def identity(self, geom):
        return tuple(sorted((k, repr(v)) for k, v in self.params.items()))

    def halo_fraction(self, geom, kappa):
        return ((geom.n + 2 * kappa / geom.dx_over_h) / geom.n) ** geom.dim

    def steps_estimate(self) -> float:
        """The steps to t: :math:`t/\\Delta t`, Δt = C h/(c₀ + U), or the viscous limit
        0.125 h²/ν where smaller (:func:`sphstudy.dynamics.viscous.fluid_time_step`)."""
        p = self.params
        h = 1.0 / (self.side() * p["dx_over_h"])
        dt = p["cfl"] * h / (p["sound_over_speed"] + 1.0)
        dt = min(dt, 0.125 * h * h * p["reynolds"])
        return p["t_end"] / dt

    def cost_seconds(self, geom) -> float:
        return self.steps_estimate() * geom.n_particles * SECONDS_PER_PARTICLE_STEP

    @classmethod
    def warm_up(cls, kernels) -> None:
        """Load (or compile) the fluid's numba kernels on a tiny vortex, two steps."""
        from mpi4py import MPI

        from sphstudy.dynamics.viscous import fluid_step, fluid_time_step, taylor_green
        from sphstudy.parallel.domain import Domain

        for kernel in kernels:
            for transport in (0.0, 1.0):
                domain = Domain(MPI.COMM_SELF, 2, 8, 1.0)
                state, law = taylor_green(domain, 8, kernel, transport=transport)
                for _ in range(2):
                    fluid_step(state, law, fluid_time_step(state, law))
                domain.free()

    def run_group(self, geom, cases, comm, grid=None) -> list:
        """Run each case on ``comm``; one record per case (:func:`sphstudy.scenes.runs.run_cases`:
        a failing run is recorded as failed)."""
        from sphstudy.scenes.runs import run_cases

        limit = max(1000, math.ceil(MAX_STEPS_FACTOR * self.steps_estimate()))
        return run_cases(geom, cases, comm, grid,
                         lambda case, domain: _run(self.params, geom, case.kernel, domain, limit),
                         VORTEX_METRICS)


def _run(p, geom, kernel, domain, max_steps) -> dict:
    """One run to t_end and its measurements (every rank the same)."""
    import numpy as np

    from sphstudy.dynamics.viscous import (
        fluid_momentum,
        fluid_step,
        fluid_time_step,
        taylor_green,
        taylor_green_exact,
    )

    state, law = taylor_green(domain, geom.n, kernel, p["reynolds"], p["operator"],
                              p["dx_over_h"], p["sound_over_speed"], p["sigma_over_dx"],
                              p["seed"], p["background"], p["cfl"],
                              p["transport"])  # fmt: skip
    t_end = p["t_end"]
    beat = heartbeat(f"taylor_green n = {geom.n}, {p['operator']}", domain.comm)
    times, energies = [0.0], [_kinetic(state, law)]
    momentum_start, _ = fluid_momentum(state, law)
    while state.time < t_end * (1 - 1e-12):
        if state.steps >= max_steps:
            raise ArithmeticError(f"taylor_green: {state.steps} steps reached t = "
                                  f"{state.time:.4g} of {t_end:g} (at most {max_steps} "
                                  f"allowed): the time step collapsed")  # fmt: skip
        fluid_step(state, law, min(fluid_time_step(state, law), t_end - state.time))
        beat(lambda: f"t = {state.time:.4g} of {t_end:g}, {state.steps:,} steps")
        times.append(state.time)
        energies.append(_kinetic(state, law))
    exact_rate = 8.0 * math.pi**2 * law.nu
    rate = decay_rate(times, energies, law.mass * geom.n_particles, p["fit_from"])
    error = state.velocities - taylor_green_exact(state.positions, state.time, law.nu)
    local = {"sq": float((error**2).sum()), "count": float(len(error))}
    worst = float(np.sqrt((error**2).sum(axis=1)).max(initial=0.0))
    total = domain.reduce_sums(local | {"worst": worst}, ("sq", "count"), ("worst",))
    amplitude = math.exp(-exact_rate * state.time)
    momentum, scale = fluid_momentum(state, law)
    return {"velocity_l2": math.sqrt(total["sq"] / total["count"]) / (amplitude / math.sqrt(2)),
            "velocity_linf": total["worst"] / amplitude, "decay_rate": rate,
            "decay_rate_exact": exact_rate, "decay_rate_error": rate / exact_rate - 1.0,
            "momentum_change": float(np.sqrt(((momentum - momentum_start)**2).sum()))
            / max(scale, 1e-300),
            "steps": state.steps, "time": state.time, "times": times,
            "kinetic_energy": energies}  # fmt: skip


def decay_rate(times, energies, total_mass, t_from, t_to=math.inf) -> float:
    r"""The decay rate of the RMS speed :math:`\sqrt{2E/M}` over t ∈ [t_from, t_to]: minus
    the least-squares slope of its logarithm against t (the exact vortex's is 8π²ν); NaN
    with fewer than two samples there.  ``energies`` are the kinetic energies
    :math:`E = \tfrac12\sum m v^2` at ``times``, M the total mass."""
    import numpy as np

    fit = [(t, math.log(2.0 * e / total_mass) / 2.0)
           for t, e in zip(times, energies, strict=True) if t_from <= t <= t_to and e > 0]
    if len(fit) < 2:
        return math.nan
    return -float(np.polyfit([f[0] for f in fit], [f[1] for f in fit], 1)[0])


def _kinetic(state, law) -> float:
    """½ Σ m v² over every rank."""
    local = {"e": 0.5 * law.mass * float((state.velocities**2).sum())}
    return state.domain.reduce_sums(local, ("e",), ())["e"]
