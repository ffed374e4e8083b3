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

from .kernels import Kernel
from .operators import _kernel_f_df, _stack_tables

__all__ = ["FORMS", "swegle", "pairing", "dispersion", "linear_growth_rate", "evolve",
           "TensileRun", "tensile_run", "GROWTH_THRESHOLD"]  # fmt: skip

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
                f, df = _kernel_f_df(q, 0, kinds, npieces, edges, centres, coef, dcoef)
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
            f, df = _kernel_f_df(abs(r) / h, 0, kinds, npieces, edges, centres, coef, dcoef)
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
    kinds, kappas, npieces, edges, centres, coef, dcoef, norms = _stack_tables([kernel], 1,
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

