r"""``scene = "cavity"``: the lid-driven cavity to its steady state, against Ghia, Ghia & Shin.

A dynamic scene like the vortex (:mod:`sphstudy.scenes.vortex`, whose keys and case loop it
shares): a case is one run of weakly compressible viscous SPH
(:mod:`sphstudy.dynamics.viscous`) in the unit square [0, 1]² with fixed walls of dummy
particles on its four sides (Adami, Hu & Adams 2012), the lid (the wall above y = 1)
moving at U = 1 along +x, from rest, at ``reynolds`` = UL/ν of 100 or 1000 — the two whose
centrelines :mod:`sphstudy.dynamics.ghia` ships.  The grid's axes say

* ``dx_over_h`` — Δx/h; ``h_over_lambda`` — the resolution h/L:
  :math:`n = 1/(\Delta x/h \cdot h/L)` fluid particles per side, whole and at least 8;
* ``estimator`` — ``symmetric`` only (the "+" pressure force); the viscous operator is the
  scene key ``operator`` (``morris``, ``monaghan`` or ``corrected``);
* ``kernel`` — the kernel of every sum; the walls are ⌈κh/Δx⌉ layers, a whole support.

**Sampling and the steady state.**  Every ``sample_every`` (L/U) the run records the fluid's
kinetic energy, normalised as :math:`E = \sum m v^2 / (\rho_0 U^2 L^2)` (the "normalised
kinetic energy" of Basa, Quinlan & Lastiwka 2008), and the velocity at Ghia's 17 points on
each centreline (the first-order moving-least-squares fit of the fluid particles,
:func:`sphstudy.dynamics.viscous.interpolate_velocity`, unbiased beside a wall).  With
W = ``average_over``, the run is **steady** at the first sample time t ≥ 2W where the mean
of E over (t − W, t] differs from its mean over (t − 2W, t − W] by less than
``steady_tolerance`` of the latter; it stops there, or at ``t_end`` unsteady.  The profiles
compared are the means of the samples over the last window (t − W, t]: a weakly
compressible run carries acoustic and particle noise that a single instant would show.

Measured (``u`` along x = 1/2 against Table I, ``v`` along y = 1/2 against Table II, the
15 interior points of each; units of U):

* ``ghia_u_max``, ``ghia_v_max``: the largest deviations;
* ``ghia_rms``: the RMS deviation over the 30 points;
* ``steady``: 1 where the rule held by ``t_end``, else 0 (the record's ``steady_time`` says
  when; NaN if never); ``kinetic_energy_final``: the mean E over the last window;
* the series ``times`` and ``kinetic_energy``, and ``u_centreline``, ``v_centreline``.

Refused before any work: d ≠ 2, a Reynolds number without a shipped table, a resolution
whose lid boundary layer :math:`L/\sqrt{Re}` spans fewer than 2 particle spacings (it says
the n needed), windows that do not fit in ``t_end``, σ/Δx ≠ 0 and the unread axes.
"""

from __future__ import annotations

import math

from sphstudy.scenes.runs import heartbeat
from sphstudy.scenes.vortex import VortexScene, WalledGeometry, wall_layers_for

__all__ = ["CavityScene", "CAVITY_METRICS"]

CAVITY_METRICS = ("ghia_u_max", "ghia_v_max", "ghia_rms", "steady", "kinetic_energy_final")
REYNOLDS = (100.0, 1000.0)
# the lid's boundary layer L/sqrt(Re) must span this many particle spacings
LAYER_SPACINGS = 2.0


class CavityScene(VortexScene):
    """The lid-driven cavity (module notes): each case one run of viscous SPH to steady."""

    name = "cavity"
    keys = {
        "operator": VortexScene.keys["operator"],
        "reynolds": (float, 100.0, (lambda v: v in REYNOLDS, "100 or 1000 (Ghia's tables)"),
                     "Reynolds number U L/nu (U = 1 the lid's speed, L = 1)"),
        "t_end": (float, 30.0, (lambda v: 0.0 < v <= 1000.0, "a number in (0, 1000]"),
                  "longest run, in L/U, if the steady state is not reached before"),
        "average_over": (float, 2.0, (lambda v: 0.0 < v <= 100.0, "a number in (0, 100]"),
                         "window W of the steady rule and of the averaged profiles, in L/U"),
        "steady_tolerance": (float, 0.01, (lambda v: 0.0 < v < 1.0, "a number in (0, 1)"),
                             "steady when the mean kinetic energy of two successive windows "
                             "differs by less than this fraction"),
        "sample_every": (float, 0.05, (lambda v: 0.0 < v <= 1.0, "a number in (0, 1]"),
                         "interval of the energy and profile samples, in L/U"),
        "sound_over_speed": VortexScene.keys["sound_over_speed"],
        "background": VortexScene.keys["background"],
        "cfl": VortexScene.keys["cfl"],
    }  # fmt: skip
    metrics = CAVITY_METRICS

    def check(self):
        p = self.params
        n = self.check_run((2,), lattice_start=True)
        if not 2 * p["average_over"] <= p["t_end"]:
            raise ValueError(f"scene.cavity.average_over = {p['average_over']:g}: two windows "
                             f"must fit in t_end = {p['t_end']:g}")
        if not p["sample_every"] <= p["average_over"] / 4:
            raise ValueError(f"scene.cavity.sample_every = {p['sample_every']:g} must be at "
                             f"most a quarter of average_over = {p['average_over']:g}")
        needed = math.ceil(LAYER_SPACINGS * math.sqrt(p["reynolds"]))
        if n < needed:
            raise ValueError(f"scene cavity: at Re = {p['reynolds']:g} the lid's boundary layer "
                             f"L/sqrt(Re) = {1 / math.sqrt(p['reynolds']):.3g} spans "
                             f"{n / math.sqrt(p['reynolds']):.2g} particle spacings at n = {n}; "
                             f"it needs at least {LAYER_SPACINGS:g}: n >= {needed}")

    def geometry(self, kappa, max_particles):
        p = self.params
        n = self.side()
        layers = wall_layers_for(kappa, p["dx_over_h"])
        side = n + 2 * layers
        if side * side > max_particles:
            raise ValueError(f"cavity of {side * side:,} particles (walls included) exceeds "
                             f"the memory budget max_particles = {max_particles:,}")
        dx = 1.0 / n
        h = dx / p["dx_over_h"]
        return WalledGeometry(2, n, side * side, h, dx, p["dx_over_h"], h, p["h_over_lambda"],
                              (side / n,) * 2, (False, False), (side, side), float(kappa),
                              (0.0, 0.0), layers)  # fmt: skip

    def halo_fraction(self, geom, kappa):
        return 1.0  # no periodic images: walls are particles of the set

    def steps_estimate(self) -> float:
        """The steps to t_end: Δt the smaller of C h/(c₀ + U) and 0.125 h²/ν."""
        p = self.params
        h = 1.0 / (self.side() * p["dx_over_h"])
        dt = min(p["cfl"] * h / (p["sound_over_speed"] + 1.0), 0.125 * h * h * p["reynolds"])
        return p["t_end"] / dt

    @classmethod
    def warm_up(cls, kernels) -> None:
        """Load (or compile) the fluid's and the walls' numba kernels on a tiny cavity."""
        from mpi4py import MPI

        from sphstudy.dynamics.viscous import (
            cavity_domain,
            fluid_step,
            fluid_time_step,
            lid_driven_cavity,
            wall_layers,
        )

        for kernel in kernels:
            domain = cavity_domain(MPI.COMM_SELF, 8, wall_layers(kernel, 1.0))
            state, law, _ = lid_driven_cavity(domain, 8, kernel, dx_over_h=1.0)
            for _ in range(2):
                fluid_step(state, law, fluid_time_step(state, law))
            domain.free()

    def run_group(self, geom, cases, comm, grid=None) -> list:
        from sphstudy.scenes.runs import run_cases
        from sphstudy.scenes.vortex import MAX_STEPS_FACTOR

        limit = max(1000, math.ceil(MAX_STEPS_FACTOR * self.steps_estimate()))
        return run_cases(geom, cases, comm, grid,
                         lambda case, domain: _run(self.params, geom, case.kernel, domain, limit),
                         CAVITY_METRICS)


def steady_at(times, energies, i, window, tolerance) -> bool:
    """Whether the rule (module notes) holds at sample ``i``: t_i ≥ 2W, and the mean energy
    over (t_i − W, t_i] within ``tolerance`` of its mean over (t_i − 2W, t_i − W]."""
    import numpy as np

    t = times[i]
    if t < 2 * window * (1 - 1e-12):
        return False
    upto_t, upto_e = np.asarray(times[: i + 1]), np.asarray(energies[: i + 1])
    last = upto_e[upto_t > t - window]
    before = upto_e[(upto_t > t - 2 * window) & (upto_t <= t - window)]
    return bool(len(last) and len(before) and before.mean() > 0
                and abs(last.mean() - before.mean()) < tolerance * before.mean())


def kept_samples(window, every) -> int:
    """How many of the last samples :func:`steady_at` needs at the last one: its windows
    reach 2W back, ⌈2W/every⌉ samples, and one more on each side for the rounding of the
    sample times."""
    return int(math.ceil(2 * window / every)) + 2


def steady_time(times, energies, window, tolerance) -> float:
    """The first sample time at which :func:`steady_at` holds; NaN if none."""
    for i, t in enumerate(times):
        if steady_at(times, energies, i, window, tolerance):
            return float(t)
    return math.nan


def _run(p, geom, kernel, domain, max_steps) -> dict:
    """One run to its steady state (or t_end) and its measurements (every rank the same)."""
    import numpy as np

    from sphstudy.dynamics.ghia import GHIA_U, GHIA_V, GHIA_X, GHIA_Y
    from sphstudy.dynamics.viscous import (
        fluid_step,
        fluid_time_step,
        interpolate_velocity,
        lid_driven_cavity,
    )

    state, law, layers = lid_driven_cavity(domain, geom.n, kernel, p["reynolds"],
                                           p["operator"], p["dx_over_h"],
                                           p["sound_over_speed"], p["background"], p["cfl"],
                                           geom.layers)  # fmt: skip
    offset = layers * geom.dx
    probes = np.vstack([np.column_stack([np.full(17, 0.5), GHIA_Y]),
                        np.column_stack([GHIA_X, np.full(17, 0.5)])]) + offset  # fmt: skip
    window, every = p["average_over"], p["sample_every"]
    beat = heartbeat(f"cavity n = {geom.n}, Re = {p['reynolds']:g}, {p['operator']}",
                     domain.comm)
    times, energies, profiles = [], [], []
    steady = math.nan
    next_sample = every
    while True:
        if state.steps >= max_steps:
            raise ArithmeticError(f"cavity: {state.steps} steps reached t = {state.time:.4g} "
                                  f"of {p['t_end']:g} (at most {max_steps} allowed): the time "
                                  f"step collapsed")  # fmt: skip
        # (the last sample is t_end itself where every does not divide it)
        target = min(next_sample, p["t_end"])
        fluid_step(state, law, min(fluid_time_step(state, law), target - state.time))
        beat(lambda: f"t = {state.time:.4g} L/U of at most {p['t_end']:g} (until steady), "
                     f"{state.steps:,} steps")
        if state.time < target * (1 - 1e-12):
            continue
        next_sample += every
        fluid = ~state.wall
        local = {"e": law.mass * float((state.velocities[fluid] ** 2).sum())}
        times.append(state.time)
        energies.append(domain.reduce_sums(local, ("e",), ())["e"] / law.rho0)
        v = interpolate_velocity(state, law, probes)
        profiles.append(np.concatenate([v[:17, 0], v[17:, 1]]))
        keep = kept_samples(window, every)
        if steady_at(times[-keep:], energies[-keep:], min(keep, len(times)) - 1, window,
                     p["steady_tolerance"]):  # fmt: skip
            steady = state.time
            break
        if state.time >= p["t_end"] * (1 - 1e-12):
            break
    last = np.asarray(times) > state.time - window
    mean = np.asarray(profiles)[last].mean(axis=0)
    reynolds = int(p["reynolds"])
    du = mean[1:16] - np.asarray(GHIA_U[reynolds][1:16])
    dv = mean[18:33] - np.asarray(GHIA_V[reynolds][1:16])
    return {"ghia_u_max": float(np.abs(du).max()), "ghia_v_max": float(np.abs(dv).max()),
            "ghia_rms": float(np.sqrt((np.concatenate([du, dv]) ** 2).mean())),
            "steady": float(math.isfinite(steady)), "steady_time": steady,
            "kinetic_energy_final": float(np.asarray(energies)[last].mean()),
            "steps": state.steps, "time": state.time, "times": times,
            "kinetic_energy": energies, "u_centreline": mean[:17].tolist(),
            "v_centreline": mean[17:].tolist()}  # fmt: skip
