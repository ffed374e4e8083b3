"""The dynamics (sphstudy.dynamics.motion) on one rank against formulas of the module notes: the
damping factor at Δt ≠ τ ≠ 1, the momentum at m ≠ 1, the grad-h difference form by a
dense sum, what an observer sees first, the settings refused, the time kept per part."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.motion import (
    Forces,
    accelerations,
    integrate,
    lattice_density,
    momentum,
    start_state,
    step,
)
from sphstudy.parallel.domain import Domain

CUBIC = get_kernel("cubic")


def _lattice(n, jitter=0.0, seed=7):
    """A periodic box of side n (Δx = 1) on one rank: its domain, sites and gids."""
    domain = Domain(MPI.COMM_SELF, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    sites = sites + jitter * np.random.default_rng([seed, 0]).standard_normal(sites.shape)
    return domain, sites, gids


@pytest.mark.parametrize("name", ["h", "mass", "sound_speed"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_a_force_law_with_a_non_positive_h_mass_or_sound_speed_is_refused(name, value):
    settings = {"h": 1.25, "mass": 1.0, "sound_speed": 1.0} | {name: value}
    with pytest.raises(ValueError, match="h, mass and sound_speed must be positive"):
        Forces(CUBIC, settings["h"], settings["mass"], 1.0, 1.0, settings["sound_speed"])


def test_damping_scales_the_velocities_by_exp_of_minus_the_step_over_tau():
    # given a perfect lattice at positive pressure moving as a whole (no force on any
    # particle, by symmetry), a step Δt = 0.3 and a damping time τ = 0.7
    domain, sites, gids = _lattice(6)
    h, dt, tau = 1.25, 0.3, 0.7
    forces = Forces(CUBIC, h, 1.0, lattice_density(CUBIC, 3, 1.0, h), 0.5, damping_time=tau)
    v0 = np.array([0.1, -0.05, 0.02])
    state = start_state(domain, sites, gids, np.tile(v0, (len(gids), 1)))
    # when one step is taken
    step(state, forces, dt)
    # then every velocity is v₀ e^(−Δt/τ), and every particle moved by Δt v₀
    np.testing.assert_allclose(state.velocities, np.tile(v0 * math.exp(-dt / tau),
                                                         (len(gids), 1)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.positions, np.mod(sites + dt * v0, 6.0), rtol=0, atol=1e-12)
    assert state.time == dt and state.steps == 1


def test_momentum_is_the_mass_times_the_summed_velocities_and_its_scale_the_speeds():
    # given particles of mass 0.37 with random velocities
    domain, sites, gids = _lattice(4)
    velocities = np.random.default_rng(2).standard_normal(sites.shape)
    state = start_state(domain, sites, gids, velocities)
    forces = Forces(CUBIC, 1.25, 0.37, 1.0, 1.0)
    # then the momentum is m Σ v per axis, and its scale m Σ |v|
    total, scale = momentum(state, forces)
    np.testing.assert_allclose(total, 0.37 * velocities.sum(axis=0), rtol=1e-12, atol=1e-13)
    assert scale == pytest.approx(0.37 * np.linalg.norm(velocities, axis=1).sum(), rel=1e-12)


def test_the_observer_first_sees_the_forces_of_the_starting_positions():
    # given a jittered lattice whose forces have not been evaluated
    domain, sites, gids = _lattice(6, jitter=0.1)
    forces = Forces(CUBIC, 1.25, 1.0, lattice_density(CUBIC, 3, 1.0, 1.25), 1.0)
    seen = []
    state = start_state(domain, sites, gids)
    # when it is integrated for no step at all, observed
    integrate(state, forces, 0, dt=0.1, observe=lambda s: seen.append(
        None if s.acc is None else s.acc.copy()))
    # then the observer saw the accelerations at the start, as a fresh evaluation gives them
    fresh = start_state(domain, sites, gids)
    accelerations(fresh, forces)
    assert len(seen) == 1 and seen[0] is not None
    np.testing.assert_array_equal(seen[0], fresh.acc)


def test_the_seconds_of_each_part_add_up_over_evaluations(monkeypatch):
    # given a state whose passes are compiled, and a clock that advances 1 s per reading
    import sphstudy.dynamics.motion

    domain, sites, gids = _lattice(6, jitter=0.1)
    forces = Forces(CUBIC, 1.25, 1.0, lattice_density(CUBIC, 3, 1.0, 1.25), 1.0)
    accelerations(start_state(domain, sites, gids), forces)
    readings = iter(range(1, 10**6))
    monkeypatch.setattr(sphstudy.dynamics.motion.time, "perf_counter",
                        lambda: float(next(readings)))
    state = start_state(domain, sites, gids)
    # when its forces are evaluated once, then again at the same positions
    accelerations(state, forces)
    once = dict(state.seconds)
    accelerations(state, forces)
    # then each part took time, and the second evaluation added as much again
    assert set(once) == {"halo", "passes"} and min(once.values()) > 0
    assert state.seconds == {key: 2 * value for key, value in once.items()}


def _dense_difference_form(positions, h, rho, omega, pressure, mass, n_owned, kernel):
    """ẍ_a = −Σ_b m (P_b − P_a) ∇_a W_ab(h_a) / (Ω_a ρ_a ρ_b), the gather side (notes)."""
    acc = np.zeros((n_owned, positions.shape[1]))
    for a in range(n_owned):
        d = positions[a] - positions
        r = np.linalg.norm(d, axis=1)
        near = (r > 0) & (r < kernel.kappa * h[a])
        grad = (kernel.dw_dq(r[near] / h[a], 3) / h[a] ** 4 / r[near])[:, None] * d[near]
        weight = mass * (pressure[near] - pressure[a]) / (omega[a] * rho[a] * rho[near])
        acc[a] = -(weight[:, None] * grad).sum(axis=0)
    return acc


def test_the_grad_h_difference_form_is_its_gather_formula():
    # given a jittered box with h solved from the density at every step
    domain, sites, gids = _lattice(8, jitter=0.15)
    h0, mass = 1.25, 1.0
    forces = Forces(CUBIC, h0, mass, lattice_density(CUBIC, 3, 1.0, h0), 0.2, form="difference",
                    h_rule="adaptive")  # fmt: skip
    state = start_state(domain, sites, gids)
    # when its accelerations are evaluated
    accelerations(state, forces)
    halo, h = state.last["halo"], state.last["h"]
    positions, n = halo.positions, halo.n_owned
    # then they are the dense gather sum with each particle's own h, its density Σ m W(h_a),
    # Ω_a = 1 + h_a/(3ρ_a) ∂ρ_a/∂h_a (a central difference here) and P from the EOS
    def density(a, ha):
        return mass * CUBIC.W(np.linalg.norm(positions - positions[a], axis=1), ha, 3).sum()

    rho = np.array([density(a, h[a]) for a in range(n)])
    np.testing.assert_allclose(rho, state.rho, rtol=1e-12)
    eps = 1e-6
    omega = np.array([1 + h[a] / (3 * rho[a]) * (density(a, h[a] * (1 + eps))
                                                 - density(a, h[a] * (1 - eps))) / (2 * eps * h[a])
                      for a in range(n)])  # fmt: skip
    pressure = forces.pressure0 + forces.sound_speed**2 * (halo.fill(rho) - forces.rho0)
    want = _dense_difference_form(positions, h, halo.fill(rho), halo.fill(omega), pressure,
                                  mass, n, CUBIC)  # fmt: skip
    assert np.abs(want).max() > 1e-3
    np.testing.assert_allclose(state.acc, want, rtol=0, atol=1e-7 * np.abs(want).max())
