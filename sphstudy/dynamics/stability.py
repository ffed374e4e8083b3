r"""Lattice stability of SPH: pairing and tensile criteria, their linear theory, a dynamic check.

A periodic 1D lattice (spacing Δx, mass m, summation density
:math:`\rho_a = m\sum_b W_{ab}`) moves under an SPH pressure force with the
equation of state :math:`P = P_0 + c^2(\rho - \rho_0)`, in one of two forms:

=============  ==============================================================================
``symmetric``  :math:`\ddot x_a = -m\sum_b (P_a/\rho_a^2 + P_b/\rho_b^2)\,W'(x_a - x_b)`
               (momentum-conserving; Monaghan 1992)
``standard``   :math:`\ddot x_a = -\rho_a^{-1}\sum_b (m/\rho_b)\,P_b\,W'(x_a - x_b)`
               (the seed's gradient of P, not conservative)
=============  ==============================================================================

Linearised about the lattice, a displacement mode :math:`\delta_a \propto e^{ikx_a}` obeys
:math:`\ddot\delta = -\omega^2\delta` with

.. math::

    \omega^2_{\rm sym} = m\,[2\Pi_0 S(k) + \Pi' m D(k)^2],\qquad
    \omega^2_{\rm std} = \frac{m}{\rho_0}\,[Q_0 S(k) + Q' m D(k)^2],

:math:`S(k) = \sum_{j\ne0} W''(j\Delta x)(1 - \cos kj\Delta x)`,
:math:`D(k) = \sum_{j\ne0} W'(j\Delta x)\sin kj\Delta x`,
:math:`\Pi = P/\rho^2`, :math:`Q = P/\rho` and primes :math:`d/d\rho` at
:math:`\rho_0`.  The sound term :math:`D^2` stabilises long waves but vanishes
for the zig-zag mode :math:`k = \pi/\Delta x`, whose stability is the sign of
:math:`P_0\,S(\pi/\Delta x) = 2P_0\sum_{j\,\rm odd}W''(j\Delta x)`: the
nearest-neighbour term gives Swegle's criterion (Swegle, Hicks & Attaway 1995,
J. Comput. Phys. 116, 123): a lattice in tension (:math:`P_0 < 0`) is unstable
where :math:`W''(\Delta x) > 0`, in compression where :math:`W''(\Delta x) < 0`.

The pairing criterion of Dehnen & Aly (2012, MNRAS 425, 1068) asks for a
non-negative Fourier transform :math:`\hat W`; :func:`pairing` reads it per Δx/h
as the minimum of :math:`\hat W` over the wavenumbers up to the lattice's first
reciprocal vector :math:`2\pi/\Delta x` (a simplification of their full
analysis, stated as such wherever it is shown).  Both criteria are compared with
the exact linear theory above and with :func:`tensile_run`, the dynamic check.

Units: Δx = m = c = 1, so ρ₀ ≈ 1 and times are in Δx/c.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from sphstudy.core.kernels import Kernel
from sphstudy.core.tables import kernel_f_df, stack_tables

__all__ = ["FORMS", "swegle", "pairing", "dispersion", "linear_growth_rate", "evolve",
           "TensileRun", "tensile_run", "GROWTH_THRESHOLD", "dispersion_3d", "dispersion_3d_matrix",
           "box_modes_3d", "linear_growth_rate_3d", "TensileRun3D", "tensile_run_3d",
           "relaxed_state_errors"]  # fmt: skip

FORMS = ("symmetric", "standard")
# a run is "unstable" when its rms displacement grows by this factor: far above
# the O(1) breathing of a stable lattice, far below the nonlinear saturation
GROWTH_THRESHOLD = 100.0


def swegle(kernel: Kernel, dx_over_h: float) -> float:
    """:math:`h^3 W''(\\Delta x)` in 1D: > 0 unstable in tension, < 0 in compression."""
    return float(kernel.d2w_dq2(np.array([dx_over_h]), 1)[0])


def pairing(kernel: Kernel, dim: int, dx_over_h: float, samples: int = 2000) -> float:
    """min of :math:`\\hat W_d(s)` over :math:`0 \\le s \\le 2\\pi h/\\Delta x`.

    Negative when the wavenumbers up to the lattice's first reciprocal vector
    reach a negative lobe of the kernel's Fourier transform: Dehnen & Aly's
    condition for pairing, read per Δx/h (more neighbours reach further in s).
    """
    s = np.linspace(0.0, 2.0 * math.pi / dx_over_h, samples)
    return float(kernel.fourier(s, dim).min())


def _lattice_sums(kernel, dx_over_h, k):
    """ρ₀ and S(k), D(k) on the unit lattice (Δx = m = 1, h = 1/(Δx/h))."""
    h = 1.0 / dx_over_h
    j = np.arange(1, int(math.ceil(kernel.kappa * h)) + 1, dtype=float)
    q = j / h
    w = kernel.w(q, 1) / h
    dw = kernel.dw_dq(q, 1) / h**2  # W'(+j); W' is odd
    d2w = kernel.d2w_dq2(q, 1) / h**3  # W'' is even
    rho0 = kernel.w(np.array([0.0]), 1)[0] / h + 2.0 * w.sum()
    k = np.atleast_1d(np.asarray(k, dtype=float))[:, None]
    s = 2.0 * np.sum(d2w * (1.0 - np.cos(k * j)), axis=1)
    d = 2.0 * np.sum(dw * np.sin(k * j), axis=1)
    return float(rho0), s, d


def dispersion(kernel, dx_over_h, pressure, form, k, sound_speed=1.0):
    """ω²(k) of the linearised lattice (see the module notes); negative ω² grows."""
    if form not in FORMS:
        raise ValueError(f"form must be one of {FORMS}, got {form!r}")
    rho0, s, d = _lattice_sums(kernel, dx_over_h, k)
    c2 = sound_speed**2
    if form == "symmetric":
        return 2.0 * pressure / rho0**2 * s + (c2 / rho0**2 - 2.0 * pressure / rho0**3) * d * d
    return (pressure / rho0 * s + (c2 / rho0 - pressure / rho0**2) * d * d) / rho0


def linear_growth_rate(kernel, dx_over_h, pressure, form, n, sound_speed=1.0) -> float:
    """Fastest growth rate sqrt(−ω²) over the modes k = 2πm/n of an n-particle box (0 if none)."""
    k = 2.0 * math.pi * np.arange(1, n // 2 + 1) / n
    omega2 = dispersion(kernel, dx_over_h, pressure, form, k, sound_speed)
    return float(math.sqrt(max(0.0, -omega2.min())))


@nb.njit(cache=True)
def _accelerations(x, length, h, pressure0, rho0, c2, symmetric,
                   kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
                   acc, rho):  # fmt: skip
    n = x.shape[0]
    support = kappas[0] * h
    wscale = norms[0] / h
    gscale = norms[0] / (h * h)
    for a in range(n):
        total = 0.0
        for b in range(n):
            r = x[a] - x[b]
            r -= length * math.floor(r / length + 0.5)
            q = abs(r) / h
            if abs(r) < support:
                f, df = kernel_f_df(q, 0, kinds, npieces, edges, centres, coef, dcoef)
                total += wscale * f
        rho[a] = total  # m = 1
    for a in range(n):
        pa = pressure0 + c2 * (rho[a] - rho0)
        total = 0.0
        for b in range(n):
            if b == a:
                continue
            r = x[a] - x[b]
            r -= length * math.floor(r / length + 0.5)
            if abs(r) >= support:
                continue
            f, df = kernel_f_df(abs(r) / h, 0, kinds, npieces, edges, centres, coef, dcoef)
            dw = gscale * df * (1.0 if r > 0 else -1.0)
            pb = pressure0 + c2 * (rho[b] - rho0)
            if symmetric:
                total -= (pa / rho[a] ** 2 + pb / rho[b] ** 2) * dw
            else:
                total -= pb / rho[b] * dw
        acc[a] = total if symmetric else total / rho[a]


@nb.njit(cache=True)
def _leapfrog(x, v, lattice, length, h, pressure0, rho0, c2, symmetric, dt, steps, every,
              kinds, kappas, npieces, edges, centres, coef, dcoef, norms, rms):  # fmt: skip
    """Kick-drift-kick; rms displacement from the lattice every ``every`` steps."""
    n = x.shape[0]
    acc = np.zeros(n)
    rho = np.zeros(n)
    _accelerations(x, length, h, pressure0, rho0, c2, symmetric,
                   kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
                   acc, rho)  # fmt: skip
    for step in range(steps + 1):
        if step % every == 0:
            mean = 0.0
            for a in range(n):
                mean += x[a] - lattice[a]
            mean /= n
            total = 0.0
            for a in range(n):
                d = x[a] - lattice[a] - mean  # a uniform drift is not disorder
                total += d * d
            rms[step // every] = math.sqrt(total / n)
        if step == steps:
            break
        for a in range(n):
            v[a] += 0.5 * dt * acc[a]
            x[a] += dt * v[a]
        _accelerations(x, length, h, pressure0, rho0, c2, symmetric,
                       kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
                       acc, rho)  # fmt: skip
        for a in range(n):
            v[a] += 0.5 * dt * acc[a]


def evolve(kernel, dx_over_h, pressure, form, n=64, duration=20.0, amplitude=1e-6, seed=0,
           sound_speed=1.0, samples=200):  # fmt: skip
    """Integrate a randomly perturbed n-particle periodic lattice; return (times, rms).

    The step is a tenth of the fastest linear period or growth time of the box
    (from :func:`dispersion`), so the integration resolves every mode it could excite.
    """
    if form not in FORMS:
        raise ValueError(f"form must be one of {FORMS}, got {form!r}")
    h = 1.0 / dx_over_h
    if kernel.kappa * h >= n / 2:
        raise ValueError(f"support κh = {kernel.kappa * h:g} Δx must be below half the box "
                         f"({n / 2:g} Δx); use more particles")  # fmt: skip
    k = 2.0 * math.pi * np.arange(1, n // 2 + 1) / n
    omega_max = math.sqrt(np.abs(dispersion(kernel, dx_over_h, pressure, form, k,
                                            sound_speed)).max())  # fmt: skip
    steps_wanted = int(math.ceil(duration * omega_max / 0.1))
    every = max(1, steps_wanted // samples)
    steps = every * int(math.ceil(steps_wanted / every))
    dt = duration / steps
    rng = np.random.default_rng(seed)
    lattice = np.arange(n, dtype=float)
    x = lattice + amplitude * rng.standard_normal(n)
    v = np.zeros(n)
    rho0, _, _ = _lattice_sums(kernel, dx_over_h, [0.0])
    rms = np.zeros(steps // every + 1)
    kinds, kappas, npieces, edges, centres, coef, dcoef, norms = stack_tables([kernel], 1,
                                                                              np.float64)
    _leapfrog(x, v, lattice, float(n), h, float(pressure), rho0, sound_speed**2,
              form == "symmetric", dt, steps, every,
              kinds, kappas, npieces, edges, centres, coef, dcoef, norms, rms)  # fmt: skip
    return np.arange(rms.size) * every * dt, rms


@dataclass
class TensileRun:
    """One dynamic check: growth of disorder and its linear prediction."""

    kernel: str
    dx_over_h: float
    pressure: float
    form: str
    growth: float  # max_t rms(t) / rms(0)
    rate_measured: float  # slope of ln rms while it grows from 10× to 1e4× its start
    rate_predicted: float  # linear_growth_rate
    swegle: float  # h³ W''(Δx)
    unstable: bool  # growth > GROWTH_THRESHOLD


def tensile_run(kernel, dx_over_h, pressure, form, n=64, duration=20.0, seed=0) -> TensileRun:
    """Run :func:`evolve` and classify it; the measured rate is for comparison with theory."""
    amplitude = 1e-6
    times, rms = evolve(kernel, dx_over_h, pressure, form, n, duration, amplitude, seed)
    ratio = rms / rms[0]
    # the first stretch of linear growth: past the transient of the random start,
    # before the displacement is large enough to be nonlinear
    inside = np.flatnonzero((ratio > 10.0) & (ratio < 1e4))
    breaks = np.flatnonzero(np.diff(inside) > 1)
    stretch = inside[: breaks[0] + 1] if breaks.size else inside
    rate = math.nan
    if stretch.size >= 3:
        rate = float(np.polyfit(times[stretch], np.log(rms[stretch]), 1)[0])
    growth = float(np.nanmax(ratio))
    return TensileRun(kernel.label, dx_over_h, pressure, form, growth, rate,
                      linear_growth_rate(kernel, dx_over_h, pressure, form, n),
                      swegle(kernel, dx_over_h), growth > GROWTH_THRESHOLD)  # fmt: skip



# ------------------------------------------------------------------ the 3D lattice, linearised
def _lattice_sites_3d(kernel, h):
    """Lattice vectors j ≠ 0 of the unit cubic lattice inside the support κh."""
    reach = int(math.ceil(kernel.kappa * h))
    axis = np.arange(-reach, reach + 1, dtype=float)
    sites = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    r = np.linalg.norm(sites, axis=1)
    keep = (r > 0) & (r < kernel.kappa * h)
    return sites[keep], r[keep]


def _radial_sums(sites, r, d1, d2, k):
    r"""S(k) = Σ_j H_j (1 − cos k·j) and D(k) = Σ_j φ'(r_j) r̂_j sin k·j of a radial φ.

    H_j = φ'' r̂r̂ᵀ + (φ'/r)(I − r̂r̂ᵀ) is φ's Hessian at j; ``d1``, ``d2`` are φ', φ''.
    """
    unit = sites / r[:, None]
    outer = unit[:, :, None] * unit[:, None, :]
    hessian = (d2 - d1 / r)[:, None, None] * outer + (d1 / r)[:, None, None] * np.eye(3)
    phase = k @ sites.T  # (modes, sites)
    s = np.einsum("ms,sij->mij", 1.0 - np.cos(phase), hessian)
    d = np.einsum("ms,si->mi", np.sin(phase), d1[:, None] * unit)
    return s, d


def dispersion_3d(kernel, dx_over_h, pressure, form, k, sound_speed=1.0, stress_epsilon=0.0,
                  stress_exponent=4.0):  # fmt: skip
    """Eigenvalues ω² (modes, 3) of :func:`dispersion_3d_matrix`; negative or complex ones grow."""
    return np.linalg.eigvals(dispersion_3d_matrix(kernel, dx_over_h, pressure, form, k,
                                                  sound_speed, stress_epsilon, stress_exponent))


def dispersion_3d_matrix(kernel, dx_over_h, pressure, form, k, sound_speed=1.0,
                         stress_epsilon=0.0, stress_exponent=4.0):  # fmt: skip
    r"""M(k), whose eigenvalues are ω² of the linearised 3D cubic lattice (Δx = m = 1).

    For each wave vector of ``k``.

    A displacement :math:`\boldsymbol\delta_a = \boldsymbol\varepsilon\,e^{i\mathbf k\cdot
    \mathbf x_a}` of the lattice under the forces of :mod:`sphstudy.dynamics.motion` obeys
    :math:`\ddot{\boldsymbol\varepsilon} = -M(\mathbf k)\boldsymbol\varepsilon` with, for
    the ``symmetric`` ("+") form,

    .. math::

        M = m\,[2\Pi_0 S(\mathbf k) + \Pi' m\,\mathbf D\mathbf D^{\mathsf T}]
            + m\,[2R_0 S_\Psi(\mathbf k) + R' m\,\mathbf D_\Psi\mathbf D^{\mathsf T}],

    and for the ``difference`` form :math:`M = (m c/\rho_0)^2\mathbf D\mathbf D^{\mathsf T}`
    plus the same stress term: :math:`S = \sum_{\mathbf j\ne0} \nabla\nabla W(\mathbf j)
    (1 - \cos\mathbf k\cdot\mathbf j)`, :math:`\mathbf D = \sum_{\mathbf j\ne 0}\nabla
    W(\mathbf j)\sin\mathbf k\cdot\mathbf j`, Π = P/ρ², Π' = c²/ρ₀² − 2P₀/ρ₀³, and the
    artificial stress :math:`f^n\nabla W = \nabla\Psi` with
    :math:`\Psi = W^{n+1}/((n+1)W(\Delta x)^n)`, :math:`R_0 = -\varepsilon\Pi_0`,
    :math:`R' = -\varepsilon\Pi'` where P₀ < 0 (zero otherwise).  The derivation
    (docs/dynamics.md) is the 1D one of :func:`dispersion` with W″ replaced by the
    Hessian; along a lattice axis with ε ∥ k it reduces to the 1D sums of the lattice's
    planes.  Negative (or complex) ω² grow at :math:`\mathrm{Re}\sqrt{-\omega^2}`.

    Returns
    -------
    (modes, 3, 3) ndarray
    """
    if form not in ("symmetric", "difference"):
        raise ValueError(f"form must be 'symmetric' or 'difference', got {form!r}")
    h = 1.0 / dx_over_h
    sites, r = _lattice_sites_3d(kernel, h)
    q = r / h
    w = kernel.w(q, 3) / h**3
    dw = kernel.dw_dq(q, 3) / h**4
    d2w = kernel.d2w_dq2(q, 3) / h**5
    rho0 = float(kernel.w(np.array([0.0]), 3)[0] / h**3 + w.sum())
    k = np.atleast_2d(np.asarray(k, dtype=float))
    s, d = _radial_sums(sites, r, dw, d2w, k)
    ddt = d[:, :, None] * d[:, None, :]
    c2 = sound_speed**2
    pi0 = pressure / rho0**2
    pi_prime = c2 / rho0**2 - 2.0 * pressure / rho0**3
    if form == "symmetric":
        matrix = 2.0 * pi0 * s + pi_prime * ddt
    else:
        matrix = c2 / rho0**2 * ddt
    if stress_epsilon > 0 and pressure < 0:
        w_dx = float(kernel.w(np.array([dx_over_h]), 3)[0] / h**3)
        ratio = w / w_dx
        psi1 = ratio**stress_exponent * dw
        psi2 = stress_exponent * ratio ** (stress_exponent - 1) * dw * dw / w_dx \
            + ratio**stress_exponent * d2w  # fmt: skip
        s_psi, d_psi = _radial_sums(sites, r, psi1, psi2, k)
        matrix = matrix + 2.0 * (-stress_epsilon * pi0) * s_psi \
            + (-stress_epsilon * pi_prime) * d_psi[:, :, None] * d[:, None, :]  # fmt: skip
    return matrix


def box_modes_3d(n: int) -> np.ndarray:
    """Wave vectors 2π m/n (m ∈ {0..n−1}³, m ≠ 0) of an n³ periodic unit lattice."""
    m = np.stack(np.meshgrid(*([np.arange(n)] * 3), indexing="ij"), -1).reshape(-1, 3)[1:]
    return 2.0 * math.pi * m / n


def linear_growth_rate_3d(kernel, dx_over_h, pressure, form, n, sound_speed=1.0,
                          stress_epsilon=0.0, stress_exponent=4.0) -> float:  # fmt: skip
    """Fastest growth rate Re√(−ω²) over the modes of an n³ box (0 if none grows)."""
    omega2 = dispersion_3d(kernel, dx_over_h, pressure, form, box_modes_3d(n), sound_speed,
                           stress_epsilon, stress_exponent)  # fmt: skip
    return float(_growth(omega2).max())


def _growth(omega2):
    """Re√(−ω²), zero where −ω² is round-off of a neutral mode (the sums' own scale)."""
    rates = np.sqrt(-omega2.astype(complex)).real
    noise = 1e-10 * float(np.abs(omega2).max(initial=0.0))
    return np.where(-omega2.real > noise, rates, 0.0)


@dataclass
class TensileRun3D:
    """The dynamic check in 3D: a seeded mode or noise on an n³ lattice, and its growth."""

    kernel: str
    dx_over_h: float
    pressure: float
    start: str  # "mode" (the fastest eigenmode of the linear theory) or "noise"
    stress_epsilon: float
    rate_measured: float  # slope of ln rms over its linear stretch (10× to 1e4×); nan if none
    rate_predicted: float  # linear_growth_rate_3d
    growth: float  # max_t rms(t) / rms(0)
    swegle: float  # h⁵ W''(Δx) in 3D (its sign, as in 1D)
    times: np.ndarray
    rms: np.ndarray

    @property
    def unstable(self) -> bool:
        return self.growth > GROWTH_THRESHOLD


def tensile_run_3d(kernel, dx_over_h, pressure, n=10, start="mode", duration=None,
                   stress_epsilon=0.0, stress_exponent=4.0, amplitude=1e-7, seed=0,
                   comm=None) -> TensileRun3D:  # fmt: skip
    """Integrate a perturbed n³ lattice (Δx = m = c = 1) under the "+" form and measure growth.

    ``start = "mode"`` seeds the fastest eigenmode of :func:`dispersion_3d` (its measured
    rate is the linear theory's test); ``"noise"`` a Gaussian displacement per particle
    (what a real lattice meets).  The step is a tenth of the fastest growth or
    oscillation time, fixed (leapfrog's error in a rate is then (γΔt)²/24 ≤ 4e-4); the
    run stops when the rms displacement has grown 1e5-fold (past the fit's window and the
    instability threshold) or reached 0.1 Δx, or after ``duration`` (default 14 e-folds
    of the predicted rate, or 20 Δx/c where no mode grows).
    """
    from mpi4py import MPI

    from sphstudy.dynamics.motion import Forces, integrate, lattice_density, start_state
    from sphstudy.parallel.domain import Domain

    comm = MPI.COMM_SELF if comm is None else comm
    h = 1.0 / dx_over_h
    if kernel.kappa * h >= n / 2:
        raise ValueError(f"support κh = {kernel.kappa * h:g} Δx must be below half the box "
                         f"({n / 2:g} Δx); use more particles")  # fmt: skip
    modes = box_modes_3d(n)
    omega2 = dispersion_3d(kernel, dx_over_h, pressure, "symmetric", modes, 1.0,
                           stress_epsilon, stress_exponent)  # fmt: skip
    rates = _growth(omega2)
    predicted = float(rates.max())
    fastest = math.sqrt(float(np.abs(omega2).max()))
    dt = 0.1 / fastest
    if duration is None:
        duration = 14.0 / predicted if predicted > 0 else 20.0
    domain = Domain(comm, 3, n, float(n))
    gids = domain.owned_gids()

    def sites(g):
        return np.stack([g % n, (g // n) % n, g // (n * n)], axis=1) + 0.5

    lattice = sites(gids)
    if start == "mode":
        m = np.unravel_index(int(np.argmax(rates)), rates.shape)[0]
        k = modes[m]
        # the eigenvector of that mode's matrix: recompute it (eigvals gives values only)
        matrix_modes = dispersion_3d_matrix(kernel, dx_over_h, pressure, "symmetric", k[None],
                                            1.0, stress_epsilon, stress_exponent)[0]  # fmt: skip
        values, vectors = np.linalg.eig(matrix_modes)
        # the eigenvector of that mode's fastest-growing eigenvalue (real where it grows
        # without oscillating, the case of every tension mode without stress)
        polarisation = vectors[:, int(np.argmax(_growth(values)))].real
        phase = lattice @ k
        displacement = np.outer(np.cos(phase) + np.sin(phase), polarisation)
    elif start == "noise":
        displacement = np.random.default_rng([seed, 0]).standard_normal((n**3, 3))[gids]
    else:
        raise ValueError(f"start must be 'mode' or 'noise', got {start!r}")
    forces = Forces(kernel, h, 1.0, lattice_density(kernel, 3, 1.0, h), pressure,
                    stress_epsilon=stress_epsilon, stress_exponent=stress_exponent)  # fmt: skip
    state = start_state(domain, lattice + amplitude * displacement, gids)
    times, rms = [], []

    def observe(s):
        d = s.positions - sites(s.gids)
        d -= n * np.round(d / n)
        sums = domain.reduce_sums({"x": float(d[:, 0].sum()), "y": float(d[:, 1].sum()),
                                   "z": float(d[:, 2].sum())}, ("x", "y", "z"), ())
        d -= np.array([sums["x"], sums["y"], sums["z"]]) / n**3  # a drift is not disorder
        total = domain.reduce_sums({"r2": float((d * d).sum())}, ("r2",), ())["r2"]
        times.append(s.time)
        rms.append(math.sqrt(total / n**3))
        return rms[-1] > min(0.1, 1e5 * rms[0]) or s.time >= duration

    integrate(state, forces, int(math.ceil(duration / dt)) + 1, dt=dt, observe=observe)
    domain.free()
    times, rms = np.array(times), np.array(rms)
    ratio = rms / rms[0]
    inside = np.flatnonzero((ratio > 10.0) & (ratio < 1e4))
    breaks = np.flatnonzero(np.diff(inside) > 1)
    stretch = inside[: breaks[0] + 1] if breaks.size else inside
    rate = float(np.polyfit(times[stretch], np.log(rms[stretch]), 1)[0]) \
        if stretch.size >= 3 else math.nan  # fmt: skip
    swegle_3d = float(kernel.d2w_dq2(np.array([dx_over_h]), 3)[0])
    return TensileRun3D(kernel.label, dx_over_h, pressure, start, stress_epsilon, rate,
                        predicted, float(ratio.max()), swegle_3d, times, rms)  # fmt: skip


def relaxed_state_errors(kernel, dx_over_h, pressure, n=10, duration=40.0, stress_epsilon=0.0,
                         stress_exponent=4.0, damping_time=2.0, amplitude=1e-3,
                         seed=0) -> dict:  # fmt: skip
    """Gradient errors on the set a damped lattice under ``pressure`` leaves after ``duration``.

    An n³ lattice (Δx = m = c = 1) with Gaussian noise of ``amplitude`` Δx moves under the
    "+" form with damping time ``damping_time`` h/c (and the artificial stress) for
    ``duration`` h/c, at the fixed step of :func:`tensile_run_3d`; then the ``standard``
    and ``corrected`` gradients of the plane wave with one wavelength across the box are
    measured on the particles (nominal volumes Δx³), beside those on the perfect lattice.

    Returns
    -------
    dict
        ``{"lattice": {est: L2}, "relaxed": {est: L2}, "rms_displacement": float}``
        (L2 in units of A₀|k|, the displacement from the lattice sites in Δx).
    """
    from mpi4py import MPI

    from sphstudy.core.boxes import BoxGeometry
    from sphstudy.core.fields import PlaneWave
    from sphstudy.dynamics.motion import (
        Forces,
        accelerations,
        integrate,
        lattice_density,
        start_state,
    )
    from sphstudy.parallel.domain import Domain
    from sphstudy.particles.case import ParticleSet, evaluate_set

    h = 1.0 / dx_over_h
    omega2 = dispersion_3d(kernel, dx_over_h, pressure, "symmetric", box_modes_3d(n), 1.0,
                           stress_epsilon, stress_exponent)  # fmt: skip
    dt = 0.1 / math.sqrt(float(np.abs(omega2).max()))
    domain = Domain(MPI.COMM_SELF, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    geom = BoxGeometry(3, n, float(n), 1.0, h, dx_over_h, h / n, h / n, 1, (1, 0, 0), kernel.kappa)
    wave = PlaneWave(geom.wave_vector)
    forces = Forces(kernel, h, 1.0, lattice_density(kernel, 3, 1.0, h), pressure,
                    stress_epsilon=stress_epsilon, stress_exponent=stress_exponent,
                    damping_time=damping_time * h)  # fmt: skip
    out = {}
    for which, start in (("lattice", sites), ("relaxed", sites + amplitude *
                         np.random.default_rng([seed, 1]).standard_normal(sites.shape))):
        state = start_state(domain, start, gids)
        if which == "relaxed":
            integrate(state, forces, int(math.ceil(duration * h / dt)), dt=dt)
        else:
            accelerations(state, forces)  # the halo of the set, nothing moves
        halo = state.last["halo"]
        pset = ParticleSet(halo.positions, halo.n_owned, halo.n_owned, halo.gids, halo.fill,
                           geom, domain, whole_box=True, h=h)  # fmt: skip
        result = evaluate_set(pset, [kernel], wave, ("standard", "corrected"))
        norms = result["kernels"][kernel.label]["gradient"]
        out[which] = {est: float(norms[est]["l2"]) for est in ("standard", "corrected")}
        d = state.positions - (np.stack([state.gids % n, (state.gids // n) % n,
                                         state.gids // (n * n)], axis=1) + 0.5)  # fmt: skip
        d -= n * np.round(d / n)
        d -= d.mean(axis=0)
        out[f"{which}_rms"] = float(np.sqrt((d * d).sum(axis=1).mean()))
    domain.free()
    return {"lattice": out["lattice"], "relaxed": out["relaxed"],
            "rms_displacement": out["relaxed_rms"]}
