r"""Adaptive smoothing lengths from the density, with the grad-h factor Ω and ∇h.

The ``adaptive`` rule (``h_rule = "adaptive"``) of Springel & Hernquist (2002) and
Price (2012, §3.1; eqs. 10, 29): every particle's smoothing length and density are
solved together from

.. math::

    \rho_a = \sum_b m_b W(r_{ab}, h_a), \qquad h_a = \eta\,(m_a/\rho_a)^{1/d},

the sum over every particle b, a itself included.  With
:math:`\rho_h(h) = m_a (\eta/h)^d` the root of :math:`f(h) = \rho_a(h) - \rho_h(h)` is
found by Newton–Raphson, :math:`h \leftarrow h - f/f'` with
:math:`f' = \sum_b m_b\,\partial W_{ab}/\partial h + d\,\rho_h/h`, falling back to
bisection whenever a step leaves the bracket.  :math:`h^d f/m_a = \sum_b (m_b/m_a)
\sigma_d w(r_{ab}/h) - \eta^d` increases with h (a kernel shape decreases in q), so
the root is unique and bracketed by :math:`(0, h_\mathrm{cap}]` when
:math:`\sigma_d w(0) < \eta^d` (otherwise a particle alone outweighs the target
density and there is no root: too few neighbours).  It stops when a step changes h
by less than ``tolerance`` relatively; the residual :math:`|\rho_a - \rho_h|/\rho_h`
at the final h is recorded per particle.

At the solution (Price 2012, eq. 29; :math:`\partial h/\partial\rho = -h/(d\rho)`)

.. math::

    \Omega_a = 1 + \frac{h_a}{d\rho_a}\sum_b m_b \frac{\partial W_{ab}(h_a)}{\partial h_a},
    \qquad
    \nabla h_a = -\frac{h_a}{d\rho_a}\nabla\rho_a
               = -\frac{h_a}{d\rho_a\Omega_a}\sum_b m_b \nabla_a W_{ab}(h_a),

the second from differentiating the density sum along h(x) (Price 2012, eq. 30).
:math:`\nabla h_a` feeds the ``standard_gradh`` gradient.

Masses are a snapshot's own, else equal, Δx̄^d with Δx̄ the mean spacing (unit mean
density: on a graded lattice the density then carries the grading, as in a code with
equal-mass particles); η is the scene's h/Δx̄, and the scene's own h is the first guess.  The
solve runs in float64 whatever the campaign's precision.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numba as nb
import numpy as np

from sphstudy.core.estimators import ADAPTIVE_FIRST_CAP
from sphstudy.core.neighbours import build_cell_list, candidate_ranges
from sphstudy.core.tables import kernel_f_df, stack_tables

__all__ = ["solve_adaptive", "adaptive_h", "AdaptiveH", "DEFAULT_TOLERANCE", "MAX_ITERATIONS"]

DEFAULT_TOLERANCE = 1e-12
MAX_ITERATIONS = 200
# each particle's first cap on h, as a multiple of its scene h; all grown by CAP_GROWTH
# until every particle's root is bracketed
FIRST_CAP = ADAPTIVE_FIRST_CAP
CAP_GROWTH = 1.5
MAX_CAP_ROUNDS = 8
# a final relative residual above this is no root: the cap is then tested
NOT_A_ROOT = 1e-8


@nb.njit(cache=True)
def _density_terms(r, mass, n_nb, h, dim, kappa, norm, kinds, npieces, edges, centres, coef,
                   dcoef):  # fmt: skip
    """ρ(h) = Σ m W and Σ m ∂W/∂h over one particle's candidate list (self included)."""
    rho = 0.0
    drho = 0.0
    inv_h = 1.0 / h
    wnorm = norm * inv_h**dim
    for j in range(n_nb):
        q = r[j] * inv_h
        if q >= kappa:
            continue
        f, df = kernel_f_df(q, 0, kinds, npieces, edges, centres, coef, dcoef)
        rho += mass[j] * wnorm * f
        # ∂/∂h [σ h^-d w(r/h)] = -σ h^-(d+1) (d w + q w')
        drho -= mass[j] * wnorm * inv_h * (dim * f + q * df)
    return rho, drho


@nb.njit(cache=True)
def _adaptive_pass(pos, mass, targets, origin, cell_size, shape, start, reach, h_guess, h_cap,
                   eta, tolerance, max_iterations, kinds, kappas, npieces, edges, centres, coef,
                   dcoef, norms, out_h, out_rho, out_omega, out_grad_rho, out_iterations,
                   out_residual, out_count, out_bracketed):  # fmt: skip
    """Solve h_a for the cell-sorted particles ``targets``; outputs indexed by target."""
    n, dim = pos.shape
    kappa = kappas[0]
    norm = norms[0]
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    buf_r = np.empty(64)
    buf_m = np.empty(64)
    buf_x = np.empty((64, 3))
    eta_d = eta**dim
    for t in range(targets.shape[0]):
        ia = targets[t]
        cap = h_cap[t]
        cap_r2 = (kappa * cap) ** 2
        # every candidate within the largest support the cap allows, once
        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, ranges)
        n_nb = 0
        for run in range(n_runs):
            for jb in range(ranges[run, 0], ranges[run, 1]):
                r2 = 0.0
                for i in range(dim):
                    d = pos[ia, i] - pos[jb, i]
                    r2 += d * d
                if r2 >= cap_r2:
                    continue
                if n_nb == buf_r.shape[0]:  # grow the buffers
                    # (element by element: a slice assignment has numba compile its
                    # shape-mismatch message too, 7.5 s to compile this function against 4.6)
                    grown = 2 * n_nb
                    new_r = np.empty(grown)
                    new_m = np.empty(grown)
                    new_x = np.empty((grown, 3))
                    for j in range(n_nb):
                        new_r[j] = buf_r[j]
                        new_m[j] = buf_m[j]
                        for i in range(3):
                            new_x[j, i] = buf_x[j, i]
                    buf_r, buf_m, buf_x = new_r, new_m, new_x
                buf_r[n_nb] = math.sqrt(r2)
                buf_m[n_nb] = mass[jb]
                for i in range(dim):
                    buf_x[n_nb, i] = pos[ia, i] - pos[jb, i]
                n_nb += 1
        ma = mass[ia]
        lo = 0.0
        hi = cap  # (0, cap] brackets the root when f(cap) >= 0, checked below where in doubt
        h = min(max(h_guess[t], 0.0), cap)
        if not h > 0.0:
            h = 0.5 * cap
        iterations = 0
        while iterations < max_iterations:
            iterations += 1
            rho, drho = _density_terms(buf_r, buf_m, n_nb, h, dim, kappa, norm, kinds, npieces,
                                       edges, centres, coef, dcoef)  # fmt: skip
            rho_h = ma * eta_d / h**dim
            f = rho - rho_h
            if f == 0.0:
                break
            if f < 0.0:
                lo = h
            else:
                hi = h
            fprime = drho + dim * rho_h / h
            step = f / fprime if fprime != 0.0 else math.nan
            h_new = h - step
            # (a root in round-off may land on the bracket's end: that is not leaving it)
            if not (lo <= h_new <= hi) or h_new == 0.0:  # Newton left the bracket: bisect
                h_new = 0.5 * (lo + hi)
            done = abs(h_new - h) <= tolerance * h
            h = h_new
            if done:
                break
        out_iterations[t] = iterations
        # at the final h, in one walk: ρ, Σ m ∂W/∂h, Σ m_b ∇_a W_ab(h_a), the neighbours
        inv_h = 1.0 / h
        wnorm = norm * inv_h**dim
        rho = 0.0
        drho = 0.0
        count = 0
        for i in range(dim):
            out_grad_rho[t, i] = 0.0
        for j in range(n_nb):
            q = buf_r[j] * inv_h
            if q >= kappa:
                continue
            count += 1
            f, df = kernel_f_df(q, 0, kinds, npieces, edges, centres, coef, dcoef)
            rho += buf_m[j] * wnorm * f
            drho -= buf_m[j] * wnorm * inv_h * (dim * f + q * df)
            if buf_r[j] > 0.0:
                scale = buf_m[j] * wnorm * inv_h * df / buf_r[j]
                for i in range(dim):
                    out_grad_rho[t, i] += scale * buf_x[j, i]
        rho_h = ma * eta_d / h**dim
        out_h[t] = h
        out_rho[t] = rho
        out_residual[t] = abs(rho - rho_h) / rho_h
        out_omega[t] = 1.0 + h / (dim * rho) * drho
        out_count[t] = count
        # no root below the cap: f(cap) < 0 (the iterations then crowd the cap unconverged)
        bracketed = True
        if not out_residual[t] <= NOT_A_ROOT:
            rho_cap, _ = _density_terms(buf_r, buf_m, n_nb, cap, dim, kappa, norm, kinds,
                                        npieces, edges, centres, coef, dcoef)  # fmt: skip
            bracketed = rho_cap - ma * eta_d / cap**dim >= 0.0
        out_bracketed[t] = bracketed


@dataclasses.dataclass
class AdaptiveH:
    """Per-particle results of an adaptive solve, in the input order.

    Attributes
    ----------
    h, rho, omega : (n_solve,) arrays
        Smoothing length, density Σ m W(h) and grad-h factor Ω.
    grad_h : (n_solve, d) array
        ∇h (module notes).
    iterations : (n_solve,) int
        Newton and bisection steps taken.
    residual : (n_solve,) array
        |ρ − ρ_h|/ρ_h at the final h.
    neighbours : (n_solve,) int
        Particles within κh_a, self included.
    bracketed : (n_solve,) bool
        Whether the root lay below the cap (False: the cap must grow).
    """

    h: np.ndarray
    rho: np.ndarray
    omega: np.ndarray
    grad_h: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    neighbours: np.ndarray
    bracketed: np.ndarray


def adaptive_h(positions, n_solve, masses, kernel, eta, h_guess, h_cap,
               tolerance=DEFAULT_TOLERANCE, max_iterations=MAX_ITERATIONS) -> AdaptiveH:
    """Solve the adaptive h of the first ``n_solve`` particles (module notes).

    Parameters
    ----------
    positions : (n, d) array
        The particles to solve first, then every other particle that may be a
        neighbour (ghosts included): all those within κ·``h_cap`` of each.
    masses : (n,) array
    kernel : :class:`~sphstudy.core.kernels.Kernel`
    eta : float
        η = h/Δx of the rule h = η (m/ρ)^(1/d).
    h_guess : (n_solve,) array
        First iterate (the scene's h).
    h_cap : float or (n_solve,) array
        Largest h allowed, per particle or for all: the neighbours of each particle
        must be complete within κ·h_cap.  A particle whose root lies beyond it has
        ``bracketed`` False.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    n, dim = positions.shape
    if not 0 <= n_solve <= n:
        raise ValueError(f"n_solve must be in [0, {n}], got {n_solve}")
    masses = np.broadcast_to(np.asarray(masses, dtype=np.float64), (n,))
    h_cap = np.ascontiguousarray(np.broadcast_to(np.asarray(h_cap, dtype=np.float64),
                                                 (n_solve,)))  # fmt: skip
    cells = build_cell_list(positions, kernel.kappa * float(h_cap.max(initial=0.0)) or 1.0)
    order = cells.order
    rank = np.empty_like(order)
    rank[order] = np.arange(n)
    out = AdaptiveH(*(np.zeros(n_solve) for _ in range(3)), np.zeros((n_solve, dim)),
                    np.zeros(n_solve, dtype=np.int64), np.zeros(n_solve),
                    np.zeros(n_solve, dtype=np.int64), np.zeros(n_solve, dtype=np.bool_))
    _adaptive_pass(
        np.ascontiguousarray(positions[order]), np.ascontiguousarray(masses[order]),
        np.ascontiguousarray(rank[:n_solve]),
        cells.origin, float(cells.cell_size), cells.shape, cells.start, cells.reach,
        np.ascontiguousarray(np.broadcast_to(np.asarray(h_guess, dtype=np.float64), (n_solve,))),
        h_cap, float(eta), float(tolerance), int(max_iterations),
        *stack_tables([kernel], dim, np.float64),
        out.h, out.rho, out.omega, out.grad_h, out.iterations, out.residual, out.neighbours,
        out.bracketed,
    )  # fmt: skip
    # the pass leaves Σ m ∇W in grad_h: ∇h = −h ∇ρ / (d ρ Ω)
    out.grad_h *= -(out.h / (dim * out.rho * out.omega))[:, None]
    return out


def solve_adaptive(pset, kernel, tolerance=DEFAULT_TOLERANCE):
    """The particle set with adaptive h, its ∇h and a halo wide enough for it.

    The owned particles keep their order (the targets stay first); their ghosts are
    exchanged again, as wide as κ times the largest cap on h.  Each particle's cap
    starts at ``FIRST_CAP`` times its scene h and all grow by ``CAP_GROWTH`` until every
    root lies below its cap (a particle's neighbourhood is complete within the halo
    width, which is at least κ times its cap).  Every support of the solved set lies
    within that halo, so the scatter and symmetrised forms find all their pairs.
    Returns a new
    :class:`~sphstudy.particles.case.ParticleSet` with ``h`` per entry, ``grad_h`` per target,
    and ``smoothing``: the solve's statistics over all ranks (iterations, worst
    residual, range of h/h₀ and Ω, rounds of the cap).
    """
    t0 = time.perf_counter()
    domain = pset.domain
    if domain is None:
        raise ValueError("adaptive h needs the particle set's Domain (its halo is rebuilt)")
    geom = pset.geom
    n_owned = pset.n_owned
    owned = np.asarray(pset.positions[:n_owned], dtype=np.float64)
    gids = pset.gids[:n_owned]
    n_all = pset.positions.shape[0]
    # equal masses unless the set has its own: the density then carries a graded spacing
    masses = geom.dx**geom.dim if pset.masses is None else pset.masses
    mass = np.broadcast_to(np.asarray(masses, dtype=np.float64), (n_all,))[:n_owned]
    guess = np.broadcast_to(np.asarray(pset.h, dtype=np.float64), (n_all,))[:n_owned]
    eta = geom.h / geom.dx
    limit = kernel.self_weight_dx_over_h(geom.dim)
    if 1.0 / eta >= limit:  # the self term alone exceeds m (η/h)^d at every h
        raise ValueError(f"there is no adaptive h at Δx/h = {1 / eta:.4g}: {kernel.label} in "
                         f"{geom.dim}D needs Δx/h < {limit:.4g}")  # fmt: skip
    # each particle's cap is FIRST_CAP times its own first guess (its scene h), so a graded
    # set's small-h particles do not walk the neighbourhoods of its largest h
    factor = FIRST_CAP
    rounds = 0
    while True:
        rounds += 1
        caps = factor * guess
        cap = domain.reduce_sums({"h": float(caps.max(initial=0.0))}, (), ("h",))["h"]
        try:
            halo = domain.exchange_halo(owned, gids, kernel.kappa * cap)
        except ValueError as exc:
            raise ValueError(f"adaptive h with kernel {kernel.label}: the smoothing lengths "
                             f"need a halo of κ·h_cap = {kernel.kappa * cap:.4g} ({exc}); "
                             "the box is too small for them: take a smaller h/λ"
                             ) from None  # fmt: skip
        result = adaptive_h(halo.positions, n_owned, halo.fill(mass), kernel, eta, guess, caps,
                            tolerance)  # fmt: skip
        missing = domain.reduce_sums({"n": float(np.count_nonzero(~result.bracketed))},
                                     ("n",), ())["n"]  # fmt: skip
        if missing == 0:
            break
        if rounds == MAX_CAP_ROUNDS:
            raise ValueError(f"adaptive h with kernel {kernel.label}: {int(missing)} particles "
                             f"found no root below {factor:.3g} times the scene's h after "
                             f"{MAX_CAP_ROUNDS} rounds")  # fmt: skip
        factor *= CAP_GROWTH
    if not np.array_equal(halo.gids[:n_owned], gids):
        raise RuntimeError("the halo exchange reordered the owned particles")
    n_iter = result.iterations
    stats = domain.reduce_sums(
        {"iterations_total": float(n_iter.sum()), "count": float(n_owned),
         "iterations_max": float(n_iter.max(initial=0)),
         "residual_max": float(result.residual.max(initial=0.0)),
         "h_max": float(result.h.max(initial=-np.inf)) / geom.h,
         "h_neg_min": -float(result.h.min(initial=np.inf)) / geom.h,
         "omega_max": float(result.omega.max(initial=-np.inf)),
         "omega_neg_min": -float(result.omega.min(initial=np.inf))},
        ("iterations_total", "count"),
        ("iterations_max", "residual_max", "h_max", "h_neg_min", "omega_max", "omega_neg_min"),
    )  # fmt: skip
    smoothing = {
        "adaptive_iterations_max": int(stats["iterations_max"]),
        "adaptive_iterations_mean": stats["iterations_total"] / max(stats["count"], 1.0),
        "adaptive_residual_max": stats["residual_max"],
        "adaptive_h_min_over_h0": -stats["h_neg_min"], "adaptive_h_max_over_h0": stats["h_max"],
        "adaptive_omega_min": -stats["omega_neg_min"], "adaptive_omega_max": stats["omega_max"],
        "adaptive_cap_rounds": rounds,  # (η is the geometry's h/Δx, the tolerance a setting)
    }  # fmt: skip
    timings = dict(pset.timings)
    timings["smoothing"] = time.perf_counter() - t0
    return dataclasses.replace(
        pset, positions=halo.positions.astype(pset.positions.dtype, copy=False), gids=halo.gids,
        fill=halo.fill, h=halo.fill(result.h),
        nominal_volume=_refill(pset.nominal_volume, n_owned, halo),
        masses=None if pset.masses is None else halo.fill(mass),
        grad_h=result.grad_h[: pset.n_targets], provenance=smoothing, cache={}, timings=timings,
    )  # fmt: skip


def _refill(values, n_owned, halo):
    """A per-entry field of the old set on the new halo (a scalar stays one)."""
    if np.ndim(values) == 0:
        return values
    return halo.fill(np.asarray(values)[:n_owned])
