r"""Weakly compressible viscous SPH, and the Taylor–Green vortex with its exact decay.

A weakly compressible liquid of equal masses m at one smoothing length h: the density
evolves by the continuity equation, :math:`\dot\rho_a = \sum_b m\,\mathbf v_{ab}\cdot
\nabla_a W_{ab}`, the pressure by the linear equation of state
:math:`P = P_0 + c_0^2(\rho - \rho_0)` (:math:`c_0 \approx 10 U_{max}`, so density varies by
~1 %; :math:`P_0` a background pressure), and the momentum equation is the "+" form plus a
viscous term (``operator``):

``morris`` (Morris, Fox & Zhu 1997, J. Comput. Phys. 136, 214, eq. 8; the Brookshaw form):

.. math::  \dot{\mathbf v}_a \mathrel{+}= \sum_b m\,\frac{(\mu_a + \mu_b)\,
           \mathbf x_{ab}\cdot\nabla_a W_{ab}}{\rho_a\rho_b\,(r_{ab}^2 + 0.01h^2)}\,
           \mathbf v_{ab},\qquad \mu = \rho\nu;

``monaghan`` (Monaghan 2005, Rep. Prog. Phys. 68, 1703, §6.2: the artificial viscosity as a
physical one, for every pair, approaching or not):

.. math::  \dot{\mathbf v}_a \mathrel{-}= \sum_b m\,\Pi_{ab}\nabla_a W_{ab},\quad
           \Pi_{ab} = -\frac{\alpha h c_0}{\bar\rho_{ab}}
           \frac{\mathbf v_{ab}\cdot\mathbf x_{ab}}{r_{ab}^2 + 0.01h^2},\quad
           \alpha = \frac{2(d + 2)\nu}{h c_0}

(the continuum limit of the pair sum is :math:`\nu\nabla^2\mathbf v` for that α: ν = αhc/8
in 2D, αhc/10 in 3D).  Both are antisymmetric pair by pair, so linear momentum is
conserved to round-off; neither is first-order consistent on disordered particles.

``corrected``: :math:`\dot{\mathbf v}_a \mathrel{+}= \nu\,(\nabla^2 v_i)_a` per
component with the corrected Laplacian of :mod:`sphstudy.core.estimators` (after Fatehi &
Manzari 2011; exact for quadratic fields on any particles, volumes :math:`m/\rho_b`; it
falls back to Brookshaw's sum where its matrices are ill-conditioned).  It is not
antisymmetric pair by pair: momentum is not conserved to round-off — the trade the seed's
slide on second derivatives names (Brookshaw's form relies on :math:`\nabla W_{ab}
\parallel \mathbf x_{ab}`, which a corrected kernel breaks).

Time integration is kick–drift–kick for (v, ρ) with the new rates at the v and ρ predicted
to the step's end (:func:`sphstudy.dynamics.gas.leapfrog`), and

.. math::  \Delta t = C\min\big(h/(c_0 + |\mathbf v|_{max}),\ \sqrt{h/|\dot{\mathbf v}|_{max}}
           \big),\quad \Delta t \le 0.125\,h^2/\nu

(Morris et al. 1997, eqs. 9–10; C = ``cfl``, 0.25).  Every step migrates the particles and
rebuilds the halo through the :class:`~sphstudy.parallel.domain.Domain`.

**Transport velocity** (``FluidLaw.transport_pressure`` = p_b > 0; periodic flows only):
after Adami, Hu & Adams (2013, J. Comput. Phys. 241, 292) the particles drift with
:math:`\tilde{\mathbf v} = \mathbf v + \tfrac12\Delta t\,\hat{\mathbf a}`, where
:math:`\hat{\mathbf a}_a = -p_b\sum_b m\,(1/\rho_a^2 + 1/\rho_b^2)\nabla_a W_{ab}` is the
"+" force of a uniform pressure p_b (zero on a perfect lattice, restoring on a disordered
one), the momentum equation gains :math:`\sum_b m\,(\mathbf A_a/\rho_a^2 +
\mathbf A_b/\rho_b^2)\cdot\nabla_a W_{ab}`, :math:`\mathbf A = \rho\,\mathbf v\otimes
(\tilde{\mathbf v} - \mathbf v)` (pair-antisymmetric: momentum still conserved), and the
density is summed, :math:`\rho_a = m\sum_b W_{ab}`, instead of evolved
(:func:`_transport_step`).

**Taylor–Green vortex** (:func:`taylor_green`): on the periodic box :math:`[0, 1)^d`,
:math:`u = -U\cos 2\pi x\,\sin 2\pi y`, :math:`v = U\sin 2\pi x\,\cos 2\pi y` (w = 0 in 3D,
the 2D flow extruded along z), with the pressure
:math:`p = \tfrac14\rho_0U^2(\cos 4\pi x + \cos 4\pi y)` set through the initial density,
decays exactly as :math:`e^{-8\pi^2\nu t}` (the velocity), for any Reynolds number
:math:`Re = UL/\nu`, L = 1.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from sphstudy.core.kernels import Kernel
from sphstudy.core.neighbours import build_cell_list, candidate_ranges
from sphstudy.core.tables import kernel_f_df, stack_tables
from sphstudy.dynamics.gas import leapfrog, wrap

__all__ = ["OPERATORS", "FluidLaw", "FluidState", "start_fluid", "fluid_rates",
           "fluid_time_step", "fluid_step", "fluid_momentum", "taylor_green",
           "taylor_green_exact", "poiseuille", "poiseuille_domain", "poiseuille_exact",
           "wall_layers", "lid_driven_cavity", "cavity_domain", "interpolate_velocity"]  # fmt: skip

OPERATORS = ("morris", "monaghan", "corrected")


@dataclass(frozen=True)
class FluidLaw:
    """The equations of a weakly compressible run (module notes for every symbol)."""

    kernel: Kernel
    mass: float
    h: float
    rho0: float
    sound_speed: float
    nu: float
    operator: str = "morris"
    background_pressure: float = 0.0
    cfl: float = 0.25
    body_force: tuple | None = None  # g, an acceleration on every fluid particle
    transport_pressure: float = 0.0  # p_b > 0: the transport velocity, density by summation

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise ValueError(f"operator must be one of {OPERATORS}, got {self.operator!r}")
        for name in ("mass", "h", "rho0", "sound_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not self.transport_pressure >= 0:
            raise ValueError(f"transport_pressure must be >= 0 (0: off), got "
                             f"{self.transport_pressure!r}")
        if not self.nu >= 0 or not 0 < self.cfl <= 1:
            raise ValueError(f"nu must be >= 0 and cfl in (0, 1], got {self.nu}, {self.cfl}")


@dataclass
class FluidState:
    """One rank's owned particles (sorted by gid) and their rates at the current state."""

    domain: object
    positions: np.ndarray
    velocities: np.ndarray
    rho: np.ndarray
    gids: np.ndarray
    acc: np.ndarray | None = None
    drho: np.ndarray | None = None
    wall: np.ndarray | None = None  # (n,) bool: a fixed wall particle (None: no walls)
    wall_velocity: np.ndarray | None = None  # (n, d) a wall particle's prescribed velocity
    shift: np.ndarray | None = None  # (n, d) ṽ − v, the transport velocity's (None: off)
    hat: np.ndarray | None = None  # (n, d) the background-pressure acceleration
    time: float = 0.0
    steps: int = 0
    seconds: dict = field(default_factory=dict)


def start_fluid(domain, positions, gids, velocities, rho, wall=None,
                wall_velocity=None) -> FluidState:  # fmt: skip
    """Owned particles (any rank may hold any) migrated to their owners; rates not yet made.

    ``wall`` flags fixed wall particles (their ``velocities`` must be 0: they never move) and
    ``wall_velocity`` gives each its prescribed velocity (a moving lid; 0 elsewhere).
    """
    positions = wrap(np.asarray(positions, dtype=np.float64), domain)
    velocities = np.asarray(velocities, dtype=np.float64)
    if wall is not None:
        wall = np.asarray(wall, dtype=bool)
        wall_velocity = (np.zeros_like(velocities) if wall_velocity is None
                         else np.asarray(wall_velocity, dtype=np.float64))  # fmt: skip
        if np.any(velocities[wall] != 0.0) or np.any(wall_velocity[~wall] != 0.0):
            raise ValueError("wall particles have zero velocities (their motion is "
                             "wall_velocity) and fluid particles no wall_velocity")
    pos, ids, vel, dens, flags, prescribed = domain.migrate(
        positions, np.asarray(gids, dtype=np.int64), velocities,
        np.asarray(rho, dtype=np.float64), wall, wall_velocity)  # fmt: skip
    return FluidState(domain, pos, vel, dens, ids, wall=flags, wall_velocity=prescribed)


def _fluid_pass_source(kernel: Kernel, dim: int, transport: bool = False) -> str:
    r"""The fluid pass for one kernel and dimension, written out with both fixed (as the
    core's passes are: :mod:`sphstudy.core.passes`): the coordinates and velocity
    differences of a pair are scalars and the kernel its literal polynomial, which the
    run-time tables of :func:`sphstudy.core.tables.kernel_f_df` and a loop over ``dim``
    kept in memory.  Every sum is the one the table-driven pass made, in the same order
    and with the same roundings (no fast-math), so the bits are the same.

    The generated ``fluid_pass`` takes the cell-sorted positions, velocities (``vel``, in
    the continuity equation) and viscous velocities (``visc_vel``: the same array without
    walls; a wall particle's extrapolated velocity with them), densities, pressures, the
    sorted ``targets``, the cell list, h, m, the pair viscosity ν (Morris; 0 otherwise),
    Monaghan's α (0 otherwise) and c₀ (the kernel's κ and σ_d are literals), and writes
    each target's acceleration and dρ/dt into ``out_acc`` and ``out_drho``.

    With ``transport`` it also takes each particle's ``shift`` (ṽ − v), the background
    pressure p_b and ``out_hat``, adds the artificial stress of Adami, Hu & Adams (2013) to
    the acceleration in the "+" form, :math:`\sum_b m\,(\mathbf A_a/\rho_a^2 +
    \mathbf A_b/\rho_b^2)\cdot\nabla_a W_{ab}` with :math:`\mathbf A = \rho\,\mathbf v
    \otimes(\tilde{\mathbf v} - \mathbf v)`, and writes the background-pressure
    acceleration :math:`-p_b\sum_b m\,(1/\rho_a^2 + 1/\rho_b^2)\nabla_a W_{ab}` to
    ``out_hat`` (the same pair sum as the pressure force, at a constant pressure).  Without
    it the source is the plain pass's, character for character.
    """
    from sphstudy.core.passes import kernel_module_head

    axes = range(dim)
    table = kernel.table(dim, np.float64)

    def each(template, join=None):
        parts = [template.format(d=d) for d in axes]
        return parts if join is None else join.join(parts)

    lines = [
        *kernel_module_head([table], np.float64,
                            f"sphstudy.dynamics.viscous: the fluid pass, d = {dim}, "
                            f"{kernel.name}"),
        "from sphstudy.core.neighbours import candidate_ranges",
        "",
        "",
        "@nb.njit(cache=True)",
        "def fluid_pass(pos, vel, visc_vel, rho, pressure, targets, origin, cell_size, shape,",
        "               start, reach, h, mass, nu, monaghan_alpha, sound, out_acc, out_drho"
        + ("," if transport else "):"),
        *(["               shift, transport_pressure, out_hat):"] if transport else []),
        f"    support2 = ({float(table.kappa)!r} * h) ** 2",
        f"    gscale = {float(table.norm)!r} / h ** {dim + 1}",
        "    eps2 = 0.01 * h * h",
        "    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)",
        "    for t in range(targets.shape[0]):",
        "        ia = targets[t]",
        "        ra = rho[ia]",
        "        side_a = pressure[ia] / (ra * ra)",
        *each("        pa{d} = pos[ia, {d}]"),
        *each("        va{d} = vel[ia, {d}]"),
        *each("        wa{d} = visc_vel[ia, {d}]"),
        *each("        acc{d} = 0.0"),
        *(each("        sa{d} = shift[ia, {d}]") + each("        hat{d} = 0.0")
          if transport else []),
        "        drho = 0.0",
        "        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach,",
        "                                  ranges)",
        "        for run in range(n_runs):",
        "            for jb in range(ranges[run, 0], ranges[run, 1]):",
        "                if jb == ia:",
        "                    continue",
        *each("                x{d} = pa{d} - pos[jb, {d}]"),
        *each("                dv{d} = wa{d} - visc_vel[jb, {d}]"),
        # the table-driven pass summed from 0.0 over d: (0 + t0) + t1 rounds as t0 + t1
        "                r2 = " + each("x{d} * x{d}", " + "),
        "                vx = " + each("(va{d} - vel[jb, {d}]) * x{d}", " + "),
        "                wx = " + each("dv{d} * x{d}", " + "),
        "                if r2 >= support2 or r2 == 0.0:",
        "                    continue",
        "                r = math.sqrt(r2)",
        "                df, _ = kernel0(r / h)",
        "                f = gscale * df / r  # ∇_a W_ab = f x_ab",
        "                rb = rho[jb]",
        "                drho += mass * f * vx",
        "                # of x_ab in −acc: the \"+\" pressure force; of v_ab in +acc: viscosity",
        "                along_x = mass * (side_a + pressure[jb] / (rb * rb)) * f",
        "                along_v = 0.0",
        "                if monaghan_alpha > 0.0:",
        "                    visc = -monaghan_alpha * h * sound * wx / (0.5 * (ra + rb) * "
        "(r2 + eps2))",
        "                    along_x += mass * visc * f",
        "                elif nu > 0.0:",
        "                    along_v = mass * nu * (ra + rb) / (ra * rb) * f * r2 / (r2 + eps2)",
        *each("                acc{d} += -along_x * x{d} + along_v * dv{d}"),
        *([
            # A·∇W = ρ v (s·x_ab) f, s = ṽ − v: of A_a/ρ_a² and A_b/ρ_b²
            "                sax = " + each("sa{d} * x{d}", " + "),
            "                sbx = " + each("shift[jb, {d}] * x{d}", " + "),
            "                stress_a = sax / ra",
            "                stress_b = sbx / rb",
            *each("                acc{d} += mass * f * (va{d} * stress_a"
                  " + vel[jb, {d}] * stress_b)"),
            "                along_hat = transport_pressure * mass * (1.0 / (ra * ra) + "
            "1.0 / (rb * rb)) * f",
            *each("                hat{d} -= along_hat * x{d}"),
        ] if transport else []),
        *each("        out_acc[ia, {d}] = acc{d}"),
        *(each("        out_hat[ia, {d}] = hat{d}") if transport else []),
        "        out_drho[ia] = drho",
        "",
    ]
    return "\n".join(lines)


@functools.cache
def _fluid_pass(kernel: Kernel, dim: int, transport: bool = False):
    """The compiled fluid pass of :func:`_fluid_pass_source` (generated once per kernel and
    dimension, kept in the pass cache; held here, since writing and hashing its source on
    every step took 0.1–0.2 ms, 3–6% of a 30² cavity's step)."""
    from sphstudy.core.passes import load_pass

    return load_pass(_fluid_pass_source(kernel, dim, transport), "fluid_pass")


@nb.njit(cache=True)
def _wall_pass(pos, vel, rho, pressure, wall, targets, origin, cell_size, shape, start, reach,
               h, kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
               out_sums):  # fmt: skip
    """For each (sorted) wall target, its sums over fluid neighbours: Σ W, Σ p W, Σ ρ x_wf W
    (d), Σ v W (d), in that order along ``out_sums``' second axis."""
    dim = pos.shape[1]
    support2 = (kappas[0] * h) ** 2
    wscale = norms[0] / h**dim
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    for t in range(targets.shape[0]):
        iw = targets[t]
        n_runs = candidate_ranges(pos, iw, origin, cell_size, shape, start, reach, ranges)
        for run in range(n_runs):
            for jf in range(ranges[run, 0], ranges[run, 1]):
                if wall[jf]:
                    continue
                r2 = 0.0
                for d in range(dim):
                    r2 += (pos[iw, d] - pos[jf, d]) ** 2
                if r2 >= support2:
                    continue
                w, _ = kernel_f_df(math.sqrt(r2) / h, 0, kinds, npieces, edges, centres, coef,
                                   dcoef)  # fmt: skip
                w *= wscale
                out_sums[iw, 0] += w
                out_sums[iw, 1] += pressure[jf] * w
                for d in range(dim):
                    out_sums[iw, 2 + d] += rho[jf] * (pos[iw, d] - pos[jf, d]) * w
                    out_sums[iw, 2 + dim + d] += vel[jf, d] * w


def _wall_values(sums, wall_velocity, law, dim):
    r"""Adami, Hu & Adams (2012, J. Comput. Phys. 231, 7057), eqs. 22 and 27: a fixed wall's
    pressure :math:`p_w = (\sum_f p_f W_{wf} + \mathbf g\cdot\sum_f \rho_f \mathbf x_{wf}
    W_{wf}) / \sum_f W_{wf}`, its density from the equation of state, and the velocity
    the viscous term sees, :math:`2\mathbf v_w - \sum_f \mathbf v_f W_{wf} / \sum_f
    W_{wf}` (no slip at the wall face).  A wall particle with no fluid neighbour keeps
    P₀, ρ₀ and its own velocity."""
    weight = sums[:, 0]
    seen = weight > 0
    safe = np.where(seen, weight, 1.0)
    g = np.zeros(dim) if law.body_force is None else np.asarray(law.body_force, dtype=float)
    pressure = np.where(seen, (sums[:, 1] + sums[:, 2:2 + dim] @ g) / safe,
                        law.background_pressure)  # fmt: skip
    rho = law.rho0 + (pressure - law.background_pressure) / law.sound_speed**2
    mean_v = sums[:, 2 + dim:2 + 2 * dim] / safe[:, None]
    visc = np.where(seen[:, None], 2.0 * wall_velocity - mean_v, wall_velocity)
    return pressure, rho, visc


def fluid_rates(state: FluidState, law: FluidLaw) -> None:
    """The acceleration and dρ/dt of every owned particle at the current state (in place);
    a wall particle's are zero (it neither moves nor changes: its values are made here)."""
    t0 = time.perf_counter()
    domain = state.domain
    n_owned, dim = state.positions.shape
    support = law.kernel.kappa * law.h
    halo = domain.exchange_halo(state.positions, state.gids, support)
    walls = state.wall is not None
    transport = law.transport_pressure > 0
    if transport and walls:
        raise ValueError("the transport velocity is built for periodic flows only (no walls)")
    cells = build_cell_list(halo.positions, support)
    if transport:
        # the density by summation (Adami, Hu & Adams 2013) over the halo, whose first n_owned
        # particles are the owned ones; the ghosts get theirs from their owners in the fill
        from sphstudy.core.operators import number_density

        state.rho = law.mass * number_density(halo.positions, n_owned, law.kernel,
                                              float(law.h), cells=cells)  # fmt: skip
    owned = [state.rho, state.velocities]
    if walls:
        owned += [state.wall.astype(np.float64), state.wall_velocity]
    if transport:
        owned.append(np.zeros((n_owned, dim)) if state.shift is None else state.shift)
    fields = halo.fill(np.column_stack(owned))
    order = cells.order
    f_s = np.ascontiguousarray(fields[order])
    pos_s = np.ascontiguousarray(halo.positions[order])
    rho_s = np.ascontiguousarray(f_s[:, 0])
    vel_s = np.ascontiguousarray(f_s[:, 1:1 + dim])
    pressure_s = law.background_pressure + law.sound_speed**2 * (rho_s - law.rho0)
    tables = stack_tables([law.kernel], dim, np.float64)
    grid = (cells.origin, float(cells.cell_size), cells.shape, cells.start, cells.reach)
    visc_s = vel_s
    targets = np.flatnonzero(order < n_owned)
    if transport:
        shift_s = np.ascontiguousarray(f_s[:, 1 + dim:1 + 2 * dim])
        hat_s = np.zeros((len(order), dim))
    if walls:
        wall_s = np.ascontiguousarray(f_s[:, 1 + dim] > 0.5)
        wall_targets = targets[wall_s[targets]]
        sums = np.zeros((len(order), 2 + 2 * dim))
        _wall_pass(pos_s, vel_s, rho_s, pressure_s, wall_s, wall_targets, *grid,
                   float(law.h), *tables, sums)  # fmt: skip
        # every owned wall particle's values, then the ghosts' from their owners
        by_owned = np.empty(n_owned, dtype=np.int64)
        by_owned[order[targets]] = targets
        own_wall = state.wall
        p_w, rho_w, visc_w = _wall_values(sums[by_owned[own_wall]],
                                          state.wall_velocity[own_wall], law, dim)  # fmt: skip
        values = np.column_stack([pressure_s[by_owned], rho_s[by_owned], vel_s[by_owned]])
        values[own_wall] = np.column_stack([p_w, rho_w, visc_w])
        filled = halo.fill(values)[order]
        pressure_s = np.ascontiguousarray(filled[:, 0])
        rho_s = np.ascontiguousarray(filled[:, 1])
        visc_s = np.ascontiguousarray(filled[:, 2:2 + dim])
        # the continuity equation sees a wall's prescribed velocity
        vel_s = np.ascontiguousarray(np.where(wall_s[:, None], f_s[:, 2 + dim:2 + 2 * dim],
                                              vel_s))  # fmt: skip
        targets = targets[~wall_s[targets]]
    acc_s = np.zeros((len(order), dim))
    drho_s = np.zeros(len(order))
    alpha = (2.0 * (dim + 2) * law.nu / (law.h * law.sound_speed)
             if law.operator == "monaghan" else 0.0)  # fmt: skip
    pair_nu = law.nu if law.operator == "morris" else 0.0
    extra = (shift_s, float(law.transport_pressure), hat_s) if transport else ()
    _fluid_pass(law.kernel, dim, transport)(
        pos_s, vel_s, visc_s, rho_s, pressure_s, targets, *grid, float(law.h),
        float(law.mass), float(pair_nu), float(alpha), float(law.sound_speed), acc_s, drho_s,
        *extra)  # fmt: skip
    where = order[targets]
    if transport:
        state.hat = np.zeros((n_owned, dim))
        state.hat[where] = hat_s[targets]
        drho_s[:] = 0.0  # ρ is summed, not evolved
    state.acc = np.zeros((n_owned, dim))
    state.acc[where] = acc_s[targets]
    if law.operator == "corrected" and law.nu > 0:
        state.acc[where] += law.nu * _corrected_laplacians(pos_s, rho_s, visc_s, targets,
                                                            law)  # fmt: skip
    if law.body_force is not None:
        state.acc[where] += np.asarray(law.body_force, dtype=float)
    state.drho = np.zeros(n_owned)
    state.drho[where] = drho_s[targets]
    state.seconds["rates"] = state.seconds.get("rates", 0.0) + time.perf_counter() - t0


def _corrected_laplacians(pos_s, rho_s, visc_s, targets, law) -> np.ndarray:
    """The corrected Laplacian of each velocity component at the (sorted) ``targets``, from
    every particle of the halo (walls with their extrapolated velocity), V_b = m/ρ_b."""
    from sphstudy.core.operators import evaluate

    rest = np.ones(len(pos_s), dtype=bool)
    rest[targets] = False
    order = np.concatenate([targets, np.flatnonzero(rest)])
    positions = np.ascontiguousarray(pos_s[order])
    volumes = law.mass / rho_s[order]
    cells = build_cell_list(positions, law.kernel.kappa * law.h)
    out = np.empty((len(targets), pos_s.shape[1]))
    for i in range(pos_s.shape[1]):
        est = evaluate(positions, len(targets), volumes, visc_s[order, i], [law.kernel],
                       float(law.h), gradients=(), laplacians=("corrected",), cells=cells)
        out[:, i] = est.laplacians[law.kernel.label]["corrected"]
    return out


def fluid_time_step(state: FluidState, law: FluidLaw) -> float:
    """The step of the module notes, the same on every rank (maxima reduced exactly)."""
    if state.acc is None:
        fluid_rates(state, law)
    speed = float(np.sqrt((state.velocities**2).sum(axis=1)).max(initial=0.0))
    accel = float(np.sqrt((state.acc**2).sum(axis=1)).max(initial=0.0))
    top = state.domain.reduce_sums({"v": speed, "a": accel}, (), ("v", "a"))
    limit = law.h / (law.sound_speed + top["v"])
    if top["a"] > 0:
        limit = min(limit, math.sqrt(law.h / top["a"]))
    dt = law.cfl * limit
    if law.nu > 0:
        dt = min(dt, 0.125 * law.h**2 / law.nu)
    return dt


def fluid_step(state: FluidState, law: FluidLaw, dt: float) -> None:
    """One kick–drift–kick step of ``dt`` for (v, ρ), the new rates at the predicted state
    (:func:`sphstudy.dynamics.gas.leapfrog`)."""
    if state.acc is None:
        fluid_rates(state, law)
    if law.transport_pressure > 0:
        _transport_step(state, law, dt)
        return
    leapfrog(state, dt, (("velocities", "acc"), ("rho", "drho")), ("wall", "wall_velocity"),
             lambda s: fluid_rates(s, law))  # fmt: skip


def _transport_step(state: FluidState, law: FluidLaw, dt: float) -> None:
    r"""One kick–drift–kick step with the transport velocity (Adami, Hu & Adams 2013, §3;
    the order of PySPH's ``TransportVelocityStep``): the half kick
    :math:`\mathbf v^{n+1/2} = \mathbf v^n + \tfrac12\Delta t\,\dot{\mathbf v}^n`, the
    transport velocity :math:`\tilde{\mathbf v} = \mathbf v^{n+1/2} + \tfrac12\Delta t\,
    \hat{\mathbf a}^n` (â the background-pressure acceleration) that drifts the positions,
    the rates at the new positions with v predicted to the step's end (as
    :func:`sphstudy.dynamics.gas.leapfrog` does) and :math:`\tilde{\mathbf v} - \mathbf v
    = \tfrac12\Delta t\,\hat{\mathbf a}^n` in the artificial stress, then the closing
    kick.  ρ is summed at the new positions, not evolved."""
    half = state.velocities + 0.5 * dt * state.acc
    shift = 0.5 * dt * state.hat
    moved = wrap(state.positions + dt * (half + shift), state.domain)
    out = state.domain.migrate(moved, state.gids, half, half + 0.5 * dt * state.acc, shift,
                               state.rho)  # fmt: skip
    state.positions, state.gids, half, state.velocities, state.shift, state.rho = out
    fluid_rates(state, law)
    state.velocities = half + 0.5 * dt * state.acc
    state.time += dt
    state.steps += 1


def fluid_momentum(state: FluidState, law: FluidLaw) -> tuple:
    """Total momentum Σ m v and Σ m|v| (its round-off's scale) over every rank."""
    dim = state.positions.shape[1]
    local = {f"p{d}": float(law.mass * state.velocities[:, d].sum()) for d in range(dim)}
    local["scale"] = float(law.mass * np.sqrt((state.velocities**2).sum(axis=1)).sum())
    total = state.domain.reduce_sums(local, tuple(local), ())
    return np.array([total[f"p{d}"] for d in range(dim)]), total["scale"]


# ------------------------------------------------------------------ the Taylor–Green vortex
def taylor_green_exact(positions, t, nu, speed=1.0):
    """The exact velocity at ``positions`` and time t (module notes)."""
    x, y = positions[:, 0], positions[:, 1]
    decay = speed * math.exp(-8.0 * math.pi**2 * nu * t)
    v = np.zeros_like(positions)
    v[:, 0] = -decay * np.cos(2 * math.pi * x) * np.sin(2 * math.pi * y)
    v[:, 1] = decay * np.sin(2 * math.pi * x) * np.cos(2 * math.pi * y)
    return v


def taylor_green(domain, n, kernel, reynolds=100.0, operator="morris", dx_over_h=1.0 / 1.3,
                 sound_over_speed=10.0, sigma_over_dx=0.0, seed=0, background=1.0,
                 cfl=0.25, transport=0.0):
    """The vortex on an n^d lattice of [0, 1)^d (jittered by σ/Δx), U = 1, ρ₀ = 1.

    Returns ``(state, law)`` with the rates made.  ``background`` is P₀ over ρ₀c₀²/100 (the
    scale of the flow's own pressure differences is ρ₀U² = ρ₀c₀²/100); ``transport`` is the
    transport velocity's background pressure p_b over ρ₀c₀² (0: off; Adami, Hu & Adams 2013
    use 1), and with it the density is summed, so the start's pressure is the lattice's.
    """
    from sphstudy.core.lattice import gaussian_displacements

    dim = domain.dim
    dx = 1.0 / n
    h = dx / dx_over_h
    c0 = sound_over_speed
    law = FluidLaw(kernel, dx**dim, h, 1.0, c0, 1.0 / reynolds, operator,
                   background * c0**2 / 100.0, cfl, transport_pressure=transport * c0**2)
    rank, size = domain.comm.Get_rank(), domain.comm.Get_size()
    gids = np.arange(rank * n**dim // size, (rank + 1) * n**dim // size, dtype=np.int64)
    index = np.stack([(gids // n**axis) % n for axis in range(dim)], axis=1)
    positions = (index + 0.5) * dx
    if sigma_over_dx > 0:
        positions = positions + sigma_over_dx * dx * gaussian_displacements(gids, dim, seed)
    velocities = taylor_green_exact(positions, 0.0, law.nu)
    pressure = 0.25 * (np.cos(4 * math.pi * positions[:, 0]) +
                       np.cos(4 * math.pi * positions[:, 1]))  # fmt: skip
    state = start_fluid(domain, positions, gids, velocities, 1.0 + pressure / c0**2)
    fluid_rates(state, law)
    return state, law


# ---------------------------------------------------------------- plane Poiseuille flow
def poiseuille_exact(y, t, nu, force, width=1.0, terms=200):
    r"""The exact transient velocity of body-force-driven flow between plates at y = 0 and
    y = L, from rest (Morris, Fox & Zhu 1997, eq. 21, its sign written for a force along +x):

    .. math::  u(y, t) = \frac{F}{2\nu} y (L - y) - \sum_{n \ge 0}
               \frac{4 F L^2}{\nu \pi^3 (2n+1)^3} \sin\frac{(2n+1)\pi y}{L}
               e^{-(2n+1)^2 \pi^2 \nu t / L^2}

    (the series is the sine series of the steady parabola, so u(y, 0) = 0).  ``terms``
    terms: the first omitted one is below 4FL²/(νπ³(2·terms)³) ~ 1e-8 of the steady peak.
    """
    y = np.asarray(y, dtype=float)
    u = force / (2.0 * nu) * y * (width - y)
    for k in range(terms):
        m = 2 * k + 1
        decay = math.exp(-(m * math.pi) ** 2 * nu * t / width**2)
        if decay == 0.0:
            break
        u = u - (4.0 * force * width**2 / (nu * math.pi**3 * m**3)) * np.sin(
            m * math.pi * y / width) * decay
    return u


def wall_layers(kernel, dx_over_h) -> int:
    """Wall layers of spacing Δx that hold a whole support κh: ⌈κ/(Δx/h)⌉."""
    return math.ceil(kernel.kappa / dx_over_h - 1e-9)


def _checked_layers(kernel, dx_over_h, layers, dx, h) -> int:
    """``layers`` (default :func:`wall_layers`), refused where thinner than the support."""
    layers = wall_layers(kernel, dx_over_h) if layers is None else layers
    if layers * dx < kernel.kappa * h * (1 - 1e-9):
        raise ValueError(f"a wall of {layers} layers ({layers * dx:.4g}) is thinner than the "
                         f"support κh = {kernel.kappa * h:.4g}: take at least "
                         f"{wall_layers(kernel, dx_over_h)} layers")  # fmt: skip
    return layers


def poiseuille(domain, n, kernel, reynolds=0.0125, operator="morris", dx_over_h=1.0 / 1.3,
               sound_over_speed=10.0, background=1.0, cfl=0.25, layers=None):
    """Plane Poiseuille flow from rest on n × n fluid particles between two walls.

    The channel is y ∈ [0, 1] (L = 1), periodic along x (length 1) and, in 3D, z; the walls
    are ``layers`` lattice layers (default :func:`wall_layers`, a whole support) below y = 0
    and above y = 1.  The body force F = 8ν along x gives the steady peak speed U = 1, so
    ν = 1/Re.  The domain must be ``poiseuille_domain``'s (its y axis is open and holds the
    walls: y_domain = y + layers Δx).  Returns ``(state, law, layers)`` with the rates made.
    """
    dim = domain.dim
    dx = 1.0 / n
    h = dx / dx_over_h
    layers = _checked_layers(kernel, dx_over_h, layers, dx, h)
    nu = 1.0 / reynolds
    c0 = sound_over_speed
    force = (8.0 * nu,) + (0.0,) * (dim - 1)
    law = FluidLaw(kernel, dx**dim, h, 1.0, c0, nu, operator, background * c0**2 / 100.0, cfl,
                   force)  # fmt: skip
    rows = n + 2 * layers
    total = n * rows * n ** (dim - 2)
    rank, size = domain.comm.Get_rank(), domain.comm.Get_size()
    gids = np.arange(rank * total // size, (rank + 1) * total // size, dtype=np.int64)
    shape = (n, rows) + (n,) * (dim - 2)
    index = np.stack(np.unravel_index(gids, shape, order="F"), axis=1)
    positions = (index + 0.5) * dx
    wall = (index[:, 1] < layers) | (index[:, 1] >= layers + n)
    velocities = np.zeros_like(positions)
    state = start_fluid(domain, positions, gids, velocities, np.ones(len(gids)), wall)
    fluid_rates(state, law)
    return state, law, layers


def poiseuille_domain(comm, dim, n, layers, grid=None):
    """The decomposition of :func:`poiseuille`'s box: periodic x (and z), y open and holding
    the walls."""
    from sphstudy.parallel.domain import Domain

    rows = n + 2 * layers
    planes = (n, rows) + (n,) * (dim - 2)
    lengths = (1.0, rows / n) + (1.0,) * (dim - 2)
    periodic = (True, False) + (True,) * (dim - 2)
    return Domain(comm, dim, planes, lengths, grid, periodic)


# ---------------------------------------------------------------- the lid-driven cavity
def lid_driven_cavity(domain, n, kernel, reynolds=100.0, operator="morris",
                      dx_over_h=1.0 / 1.3, sound_over_speed=10.0, background=1.0, cfl=0.25,
                      layers=None):  # fmt: skip
    """The 2D unit cavity at rest, n × n fluid particles, its lid (the wall above y = 1)
    moving at U = 1 along x; ν = 1/Re (Ghia, Ghia & Shin 1982's problem).

    Walls of ``layers`` lattice layers (default :func:`wall_layers`) on all four sides, the
    lid's with ``wall_velocity`` (1, 0) (Adami et al. 2012: no slip through the extrapolated
    velocity; its corner columns belong to the lid's layers).  The domain must be
    :func:`cavity_domain`'s: the fluid's (x, y) = domain coordinates − layers Δx.  Returns
    ``(state, law, layers)`` with the rates made.
    """
    if domain.dim != 2:
        raise ValueError(f"the lid-driven cavity is 2D; the domain is {domain.dim}D")
    dx = 1.0 / n
    h = dx / dx_over_h
    layers = _checked_layers(kernel, dx_over_h, layers, dx, h)
    c0 = sound_over_speed
    law = FluidLaw(kernel, dx**2, h, 1.0, c0, 1.0 / reynolds, operator,
                   background * c0**2 / 100.0, cfl)  # fmt: skip
    side = n + 2 * layers
    rank, size = domain.comm.Get_rank(), domain.comm.Get_size()
    gids = np.arange(rank * side**2 // size, (rank + 1) * side**2 // size, dtype=np.int64)
    index = np.stack(np.unravel_index(gids, (side, side), order="F"), axis=1)
    positions = (index + 0.5) * dx
    inside = (index >= layers) & (index < layers + n)
    wall = ~(inside[:, 0] & inside[:, 1])
    lid = index[:, 1] >= layers + n
    wall_velocity = np.zeros_like(positions)
    wall_velocity[lid, 0] = 1.0
    state = start_fluid(domain, positions, gids, np.zeros_like(positions), np.ones(len(gids)),
                        wall, wall_velocity)  # fmt: skip
    fluid_rates(state, law)
    return state, law, layers


def cavity_domain(comm, n, layers, grid=None):
    """The decomposition of :func:`lid_driven_cavity`'s box: both axes open, walls inside."""
    from sphstudy.parallel.domain import Domain

    side = n + 2 * layers
    return Domain(comm, 2, (side, side), (side / n, side / n), grid, (False, False))


def interpolate_velocity(state, law, points) -> np.ndarray:
    r"""The fluid velocity at ``points`` (domain coordinates, every rank the same): the
    value at each point of the linear fit :math:`\mathbf v \approx \mathbf a +
    B(\mathbf x - \mathbf p)` weighted by :math:`W(\mathbf x_f - \mathbf p, h)` over the
    fluid particles of every rank (moving least squares of first order: exact for a linear
    field, so a probe within κh of a wall, whose neighbours lie on one side, is not biased
    towards the interior as Shepard's :math:`\sum \mathbf v W/\sum W` is).  Brute force, for
    a few hundred probes; no periodic images (the cavity's box has none).
    """
    points = np.asarray(points, dtype=float)
    fluid = ~state.wall if state.wall is not None else np.ones(len(state.gids), dtype=bool)
    x, v = state.positions[fluid], state.velocities[fluid]
    dim = x.shape[1]
    size = 1 + dim
    # per probe: the moment matrix Σ w [1, d][1, d]ᵀ and the right-hand sides Σ w v_i [1, d]
    sums = np.zeros((len(points), size, size + dim))
    support = law.kernel.kappa * law.h
    for i, p in enumerate(points):
        d = x - p
        r = np.sqrt((d**2).sum(axis=1))
        near = r < support
        w = law.kernel.w(r[near] / law.h, dim)
        basis = np.column_stack([np.ones(int(near.sum())), d[near]])
        sums[i, :, :size] = (basis * w[:, None]).T @ basis
        sums[i, :, size:] = (basis * w[:, None]).T @ v[near]
    local = {f"s{k}": float(value) for k, value in enumerate(sums.ravel())}
    total = state.domain.reduce_sums(local, tuple(local), ())
    sums = np.array([total[f"s{k}"] for k in range(sums.size)]).reshape(sums.shape)
    out = np.full((len(points), dim), np.nan)
    for i in range(len(points)):
        matrix, rhs = sums[i, :, :size], sums[i, :, size:]
        if matrix[0, 0] > 0 and np.linalg.cond(matrix) < 1e12:
            out[i] = np.linalg.solve(matrix, rhs)[0]
    return out
