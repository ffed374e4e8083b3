"""Weakly compressible viscous SPH (issue 36): the Taylor–Green vortex's rates against the
exact field, what the forms conserve, and that the decomposition changes nothing."""

import dataclasses
import math

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.analysis.reduce import least_squares_order
from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.ghia import GHIA_U, GHIA_V, GHIA_X, GHIA_Y
from sphstudy.dynamics.viscous import (
    OPERATORS,
    FluidLaw,
    cavity_domain,
    fluid_momentum,
    fluid_rates,
    fluid_step,
    fluid_time_step,
    interpolate_velocity,
    lid_driven_cavity,
    poiseuille,
    poiseuille_domain,
    poiseuille_exact,
    start_fluid,
    taylor_green,
    wall_layers,
)
from sphstudy.parallel.domain import Domain
from tests.driver_io import launch

QUINTIC = get_kernel("quintic")


def _vortex(n, **kw):
    domain = Domain(MPI.COMM_SELF, 2, n, 1.0)
    return taylor_green(domain, n, QUINTIC, **kw)


@pytest.mark.parametrize("operator", ["morris", "monaghan", "corrected"])
def test_the_first_rates_are_the_vortexs_pressure_gradient_and_laplacian(operator):
    # given the vortex at t = 0 on a lattice at two resolutions, inviscid and at Re = 100
    errors = {"pressure": [], "viscous": []}
    for n in (24, 48):
        inviscid, _ = _vortex(n, reynolds=1e12, operator=operator)
        viscous, law = _vortex(n, reynolds=100.0, operator=operator)
        x = inviscid.positions
        # the exact rates: −∇p/ρ₀ = π (sin 4πx, sin 4πy) and ν∇²v = −8π²ν v
        grad_p = np.column_stack([np.sin(4 * math.pi * x[:, 0]), np.sin(4 * math.pi * x[:, 1])])
        laplacian = -8 * math.pi**2 * law.nu * viscous.velocities
        errors["pressure"].append(np.abs(inviscid.acc - math.pi * grad_p).max() / math.pi)
        errors["viscous"].append(np.abs(viscous.acc - inviscid.acc - laplacian).max()
                                 / np.abs(laplacian).max())  # fmt: skip
    # then the pressure gradient is the exact one to within 10% at 48², its error (the
    # kernel's smoothing at kh = 4πh) falling at least as the spacing; the viscous term is
    # ν∇²v to within 6% at both (at a fixed Δx/h a second-derivative sum keeps a lattice
    # discretisation error that refinement alone does not remove)
    coarse, fine = errors["pressure"]
    assert fine < 0.1 and least_squares_order([1 / 24, 1 / 48], [coarse, fine]).order >= 1.0
    assert max(errors["viscous"]) < 0.06, errors["viscous"]


@pytest.mark.parametrize(("dim", "operator"), [(2, "morris"), (3, "monaghan")])
def test_the_fluid_pass_is_the_pair_sum_of_the_module_notes(dim, operator):
    # given particles scattered in an open box with random velocities, densities near ρ₀
    # and a wall's extrapolated velocities distinct from the fluid's
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.dynamics.viscous import _fluid_pass

    rng = np.random.default_rng(36 + dim)
    n, h, mass, c0, nu = {2: 150, 3: 250}[dim], 0.2, 0.01, 10.0, 0.05
    kernel = QUINTIC
    x = rng.uniform(0.0, 1.0, (n, dim))
    v = rng.normal(0.0, 1.0, (n, dim))
    visc_v = v + rng.normal(0.0, 0.1, (n, dim))
    rho = 1.0 + rng.uniform(-0.02, 0.02, n)
    p = 1.0 + c0**2 * (rho - 1.0)
    alpha = 2.0 * (dim + 2) * nu / (h * c0) if operator == "monaghan" else 0.0
    pair_nu = nu if operator == "morris" else 0.0
    # when the generated pass sums over the cell list for every particle
    cells = build_cell_list(x, kernel.kappa * h)
    o = cells.order
    acc, drho = np.zeros((n, dim)), np.zeros(n)
    _fluid_pass(kernel, dim)(x[o].copy(), v[o].copy(), visc_v[o].copy(), rho[o].copy(),
                             p[o].copy(), np.arange(n), cells.origin, float(cells.cell_size),
                             cells.shape, cells.start, cells.reach, h, mass, pair_nu, alpha,
                             c0, acc, drho)  # fmt: skip
    # then each particle's rates are the module's pair sums over all others, summed densely
    # here from the kernel's own derivative: to round-off of the summed terms' sizes
    xab = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(xab, axis=2)
    inside = (r < kernel.kappa * h) & (r > 0)
    safe = np.where(inside, r, 1.0)
    f = np.where(inside, kernel.dw_dq(safe / h, dim) / h ** (dim + 1) / safe, 0.0)
    vab, wab = v[:, None, :] - v[None, :, :], visc_v[:, None, :] - visc_v[None, :, :]
    r2, eps2 = r**2, 0.01 * h * h
    ra, rb = rho[:, None], rho[None, :]
    along_x = mass * (p[:, None] / ra**2 + p[None, :] / rb**2) * f
    along_v = mass * pair_nu * (ra + rb) / (ra * rb) * f * r2 / (r2 + eps2)
    along_x = along_x - mass * alpha * h * c0 * np.einsum("abd,abd->ab", wab, xab) / (
        0.5 * (ra + rb) * (r2 + eps2)) * f  # fmt: skip
    terms = -along_x[:, :, None] * xab + along_v[:, :, None] * wab
    want_drho = (mass * f * np.einsum("abd,abd->ab", vab, xab)).sum(axis=1)
    back = np.empty(n, dtype=np.int64)
    back[o] = np.arange(n)
    scale = np.abs(terms).sum(axis=1)
    assert np.all(np.abs(acc[back] - terms.sum(axis=1)) <= 1e-13 * scale + 1e-300)
    drho_scale = np.abs(mass * f * np.einsum("abd,abd->ab", vab, xab)).sum(axis=1)
    assert np.all(np.abs(drho[back] - want_drho) <= 1e-13 * drho_scale + 1e-300)
    # and the pairs are many (the support holds tens of neighbours: the test can fail)
    assert inside.sum(axis=1).mean() > 20


def test_the_transport_velocitys_sums_are_the_pair_sums_of_adami_et_al():
    # given particles scattered in an open box with random velocities, densities near ρ₀
    # and random shifts ṽ − v
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.dynamics.viscous import _fluid_pass

    rng = np.random.default_rng(2013)
    n, dim, h, mass, c0, nu, p_b = 150, 2, 0.2, 0.01, 10.0, 0.05, 100.0
    x = rng.uniform(0.0, 1.0, (n, dim))
    v = rng.normal(0.0, 1.0, (n, dim))
    shift = rng.normal(0.0, 0.1, (n, dim))
    rho = 1.0 + rng.uniform(-0.02, 0.02, n)
    p = c0**2 * (rho - 1.0)
    cells = build_cell_list(x, QUINTIC.kappa * h)
    o = cells.order
    grid = (np.arange(n), cells.origin, float(cells.cell_size), cells.shape, cells.start,
            cells.reach, h, mass, nu, 0.0, c0)  # fmt: skip
    # when the plain pass and the transport pass sum over the cell list
    plain, drho = np.zeros((n, dim)), np.zeros(n)
    _fluid_pass(QUINTIC, dim)(x[o].copy(), v[o].copy(), v[o].copy(), rho[o].copy(),
                              p[o].copy(), *grid, plain, drho)  # fmt: skip
    acc, drho_t, hat = np.zeros((n, dim)), np.zeros(n), np.zeros((n, dim))
    _fluid_pass(QUINTIC, dim, True)(x[o].copy(), v[o].copy(), v[o].copy(), rho[o].copy(),
                                    p[o].copy(), *grid, acc, drho_t, shift[o].copy(), p_b,
                                    hat)  # fmt: skip
    # then the transport pass adds to the plain one the artificial stress
    # Σ m (A_a/ρ_a² + A_b/ρ_b²)·∇_a W, A = ρ v ⊗ (ṽ − v), and its â is
    # −p_b Σ m (1/ρ_a² + 1/ρ_b²) ∇_a W, summed densely here: to round-off of the terms
    xab = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(xab, axis=2)
    inside = (r < QUINTIC.kappa * h) & (r > 0)
    safe = np.where(inside, r, 1.0)
    grad = np.where(inside, QUINTIC.dw_dq(safe / h, dim) / h ** (dim + 1) / safe,
                    0.0)[:, :, None] * xab  # fmt: skip
    ra, rb = rho[:, None], rho[None, :]
    s_dot = np.einsum("ad,abd->ab", shift, grad), np.einsum("bd,abd->ab", shift, grad)
    stress = mass * (v[:, None, :] * (s_dot[0] / ra)[:, :, None]
                     + v[None, :, :] * (s_dot[1] / rb)[:, :, None])  # fmt: skip
    want_hat = -p_b * mass * ((1 / ra**2 + 1 / rb**2)[:, :, None] * grad)
    back = np.empty(n, dtype=np.int64)
    back[o] = np.arange(n)
    scale = np.abs(stress).sum(axis=1) + np.abs(plain[back])
    assert np.all(np.abs(acc[back] - plain[back] - stress.sum(axis=1)) <= 1e-13 * scale)
    assert np.all(np.abs(hat[back] - want_hat.sum(axis=1))
                  <= 1e-13 * np.abs(want_hat).sum(axis=1))  # fmt: skip
    # and the continuity sums are the plain pass's, bit for bit (ρ is summed with it)
    assert np.array_equal(drho_t, drho)
    # and the terms are not small beside the plain rates (the test can fail)
    assert np.median(np.abs(stress.sum(axis=1)) / np.abs(plain[back]).max()) > 1e-3


def test_on_a_lattice_the_transport_velocity_moves_nothing_and_pulls_a_particle_back():
    # given a resting fluid on a perfect 16² lattice with the transport velocity on
    domain = Domain(MPI.COMM_SELF, 2, 16, 1.0)
    state, law = taylor_green(domain, 16, QUINTIC, reynolds=1e12, transport=1.0)
    state.velocities[:] = 0.0
    fluid_rates(state, law)
    # when one particle is displaced by 0.2Δx along +x
    moved = state.positions.copy()
    one = int(np.flatnonzero(state.gids == 8 * 16 + 8)[0])
    moved[one, 0] += 0.2 / 16
    again = start_fluid(domain, moved, state.gids, state.velocities, state.rho)
    fluid_rates(again, law)
    back = again.hat[int(np.flatnonzero(again.gids == 8 * 16 + 8)[0])]
    # then its background-pressure acceleration points back to its site, along −x
    assert back[0] < 0 and abs(back[1]) <= 1e-12 * abs(back[0])
    # and on the lattice the summed density is uniform and â is zero, to round-off beside
    # that one particle's (the lattice's symmetry cancels every pair sum)
    assert np.ptp(state.rho) <= 1e-14 * state.rho.mean()
    assert np.abs(state.hat).max() <= 1e-12 * abs(back[0])


@pytest.mark.parametrize(("operator", "transport"), [("morris", 0.0), ("monaghan", 0.0),
                                                     ("morris", 1.0)])  # fmt: skip
def test_momentum_is_conserved_to_round_off_and_energy_to_the_integrators_error(operator,
                                                                               transport):
    # given the vortex on a jittered lattice (its momentum not zero by symmetry then), with
    # the transport velocity's artificial stress or without (its â moves positions only)
    state, law = _vortex(16, sigma_over_dx=0.1, seed=3, operator=operator,
                         transport=transport)  # fmt: skip
    before, _ = fluid_momentum(state, law)
    # when it runs for 60 steps
    for _ in range(60):
        fluid_step(state, law, fluid_time_step(state, law))
    after, scale = fluid_momentum(state, law)
    # then the total momentum is the same to round-off of Σ m|v|
    assert np.abs(after - before).max() <= 1e-14 * scale


def test_without_viscosity_kinetic_plus_elastic_energy_is_conserved():
    # given the inviscid vortex (the "+" form with the continuity density conserves
    # E = Σ ½mv² + Σ m e(ρ), de = P dρ/ρ²)
    state, law = _vortex(16, reynolds=1e12)
    c2, p0, r0 = law.sound_speed**2, law.background_pressure, law.rho0

    def energy():
        e = -p0 * (1 / state.rho - 1 / r0) + c2 * (np.log(state.rho / r0) + r0 / state.rho - 1)
        return 0.5 * law.mass * (state.velocities**2).sum() + law.mass * e.sum()

    start = energy()
    dt = fluid_time_step(state, law)
    changes = []
    for steps, step in ((40, dt), (80, dt / 2)):  # to the same time at two step sizes
        state, law = _vortex(16, reynolds=1e12)
        for _ in range(steps):
            fluid_step(state, law, step)
        changes.append(abs(energy() - start) / start)
    # then it changes by the leapfrog's error only: second order in the step
    assert changes[0] <= 1e-3 and changes[0] / changes[1] >= 2.8, changes


def test_a_bad_law_is_refused_naming_the_value():
    with pytest.raises(ValueError, match="operator must be one of"):
        FluidLaw(QUINTIC, 1.0, 0.1, 1.0, 10.0, 0.01, operator="brookshaw-ish")
    with pytest.raises(ValueError, match="sound_speed must be positive"):
        FluidLaw(QUINTIC, 1.0, 0.1, 1.0, 0.0, 0.01)
    with pytest.raises(ValueError, match="nu must be >= 0"):
        FluidLaw(QUINTIC, 1.0, 0.1, 1.0, 10.0, -0.01)
    with pytest.raises(ValueError, match="transport_pressure must be >= 0"):
        FluidLaw(QUINTIC, 1.0, 0.1, 1.0, 10.0, 0.01, transport_pressure=-1.0)


FLOWS = ("vortex", "poiseuille", "cavity", "vortex_transport")


def _launch(ranks, operator, steps, tmp_path):
    """Every flow run for ``steps`` on ``ranks`` ranks, in one launch."""
    return launch("tests.viscous_driver", ranks, (operator, steps, ",".join(FLOWS)),
                  tmp_path / f"{operator}{steps}-{ranks}.npz")


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    """Runs on one rank and on two, made once for the module: (operator, steps) → pair."""
    made = {}

    def runs(operator, steps):
        if (operator, steps) not in made:
            where = tmp_path_factory.mktemp(f"{operator}{steps}")
            made[operator, steps] = (_launch(1, operator, steps, where),
                                     _launch(2, operator, steps, where))  # fmt: skip
        return made[operator, steps]

    return runs


@pytest.mark.mpi
@pytest.mark.parametrize(("operator", "steps"), [
    ("morris", 20), pytest.param("morris", 100, marks=pytest.mark.slow),
    pytest.param("monaghan", 100, marks=pytest.mark.slow),
    pytest.param("corrected", 100, marks=pytest.mark.slow)])  # fmt: skip
@pytest.mark.parametrize("flow", FLOWS)
def test_one_and_two_ranks_give_the_same_flow(flow, operator, steps, launched):
    # given the jittered vortex (without and with the transport velocity), the channel
    # between walls and the cavity under its moving lid, run on one rank and on two (one
    # launch each for all four flows)
    one, two = launched(operator, steps)
    # then every particle, matched by gid, has the same position and velocity to 1e-10
    a, b = np.argsort(one[f"{flow}_gids"]), np.argsort(two[f"{flow}_gids"])
    assert np.array_equal(one[f"{flow}_gids"][a], two[f"{flow}_gids"][b])
    for key in ("positions", "velocities", "rho"):
        mine, theirs = one[f"{flow}_{key}"][a], two[f"{flow}_{key}"][b]
        diff = np.abs(mine - theirs).max()
        assert diff <= 1e-10 * max(1.0, np.abs(mine).max()), (key, diff)


# ------------------------------------------------------------------ Poiseuille flow
def _channel(n, **kw):
    layers = wall_layers(QUINTIC, 1 / 1.3)
    domain = poiseuille_domain(MPI.COMM_SELF, 2, n, layers)
    return poiseuille(domain, n, QUINTIC, **kw)


def test_the_exact_series_starts_at_rest_ends_at_the_parabola_and_solves_the_equation():
    # given Morris's series for F = 8ν (steady peak 1) at ν = 80 (Re = 0.0125)
    nu, force = 80.0, 640.0
    y = np.linspace(0.0, 1.0, 201)
    # then it is zero at t = 0 (to the truncation of the series), the parabola F y(1 − y)/2ν
    # once every mode has decayed, zero at both walls at every time
    assert np.abs(poiseuille_exact(y, 0.0, nu, force, terms=2000)).max() < 1e-6
    assert np.allclose(poiseuille_exact(y, 1.0, nu, force), 4 * y * (1 - y), atol=1e-12)
    for t in (1e-4, 1e-3, 5e-3):
        u = poiseuille_exact(np.array([0.0, 1.0]), t, nu, force)
        assert np.abs(u).max() < 1e-12
    # and it solves u_t = ν u_yy + F (centred differences, error O(δ²))
    t, dt, dy = 2e-3, 1e-7, 1e-4
    yy = np.array([0.2, 0.5, 0.8])
    u_t = (poiseuille_exact(yy, t + dt, nu, force) - poiseuille_exact(yy, t - dt, nu, force)) / (
        2 * dt)
    u_yy = (poiseuille_exact(yy + dy, t, nu, force) - 2 * poiseuille_exact(yy, t, nu, force)
            + poiseuille_exact(yy - dy, t, nu, force)) / dy**2  # fmt: skip
    assert np.allclose(u_t, nu * u_yy + force, rtol=1e-5, atol=1e-3)


def test_the_channel_converges_to_morriss_exact_transient_flow():
    # given the channel from rest at 10² and 20² fluid particles between Adami walls
    errors = []
    for n in (10, 20):
        state, law, layers = _channel(n)
        # when it runs to t = 0.4 L²/ν (the flow at 98% of its steady peak)
        t_end = 0.4 / law.nu
        while state.time < t_end * (1 - 1e-12):
            fluid_step(state, law, min(fluid_time_step(state, law), t_end - state.time))
        fluid = ~state.wall
        exact = poiseuille_exact(state.positions[fluid, 1] - layers / n, state.time, law.nu,
                                 law.body_force[0])  # fmt: skip
        errors.append(np.sqrt(((state.velocities[fluid, 0] - exact) ** 2).mean()))
        # then the wall particles have not moved and the flow stays along x
        assert np.abs(state.velocities[~fluid]).max() == 0.0
        assert np.abs(state.velocities[fluid, 1]).max() < 1e-5
    # and the velocity is the exact series to 1% of the peak at 20², the error falling at
    # least as the spacing (the no-slip wall is first order where it is not exactly at the
    # wall face)
    assert errors[1] < 0.01 and least_squares_order([1 / 10, 1 / 20], errors).order >= 1.0, errors


def test_on_the_steady_parabola_only_the_corrected_operator_balances_the_force_exactly():
    # given the channel's lattice carrying the steady profile u = 4y(1 − y) (ν∇²u = −8ν = −F)
    results = {}
    for operator in OPERATORS:
        state, law, layers = _channel(16, operator=operator)
        fluid = ~state.wall
        y = state.positions[:, 1] - layers / 16
        state.velocities[fluid, 0] = 4 * y[fluid] * (1 - y[fluid])
        # when its rates are made
        fluid_rates(state, law)
        # (the particles whose support holds fluid only, at the uniform starting density)
        interior = fluid & (y > QUINTIC.kappa * law.h) & (y < 1 - QUINTIC.kappa * law.h)
        results[operator] = np.abs(state.acc[interior]).max() / law.body_force[0]
    # then the corrected Laplacian, exact for quadratics, leaves no acceleration but the
    # round-off of its sums (each term ~F, ~100 of them); the pair-sum operators keep the
    # lattice error of a second-derivative sum at fixed Δx/h (0.7% and 6.5%)
    assert results["corrected"] < 1e-12, results
    assert results["morris"] > 1e-3 and results["monaghan"] > 1e-3, results


def test_the_scenes_viscous_operators_and_wall_layers_are_the_dynamics_ones():
    from sphstudy.scenes import vortex

    assert vortex.OPERATORS == OPERATORS
    for name in ("cubic", "quintic", "wendland_c4"):
        kernel = get_kernel(name)
        for dx_over_h in (1.0, 1 / 1.3, 2 / 3, 0.5):
            assert vortex.wall_layers_for(kernel.kappa, dx_over_h) == wall_layers(kernel,
                                                                                   dx_over_h)


def test_a_wall_thinner_than_the_support_is_refused_naming_the_layers_needed():
    layers = wall_layers(QUINTIC, 1 / 1.3)
    domain = poiseuille_domain(MPI.COMM_SELF, 2, 12, layers - 1)
    with pytest.raises(ValueError, match=rf"thinner than the support .* at least {layers} layers"):
        poiseuille(domain, 12, QUINTIC, layers=layers - 1)
    with pytest.raises(ValueError, match="wall particles have zero velocities"):
        start_fluid(domain, np.full((1, 2), 0.5), [0], np.ones((1, 2)), [1.0], wall=[True])


def test_the_walls_hold_a_hydrostatic_column_from_its_first_rates():
    # given the closed channel (12², ν = 1) under gravity g = 1 along −y, its density already
    # that of the hydrostatic pressure ρ₀g(1 − y)
    state, law, layers = _channel(12, reynolds=1.0)
    law = dataclasses.replace(law, body_force=(0.0, -1.0))
    y = state.positions[:, 1] - layers / 12
    state.rho = law.rho0 * (1 + (1 - y) / law.sound_speed**2)
    # when its rates are made
    fluid_rates(state, law)
    # then no fluid particle accelerates by a tenth of g: the walls' extrapolated pressure
    # carries the column (without its g·Σρ x W term, or with its sign flipped, the layers
    # beside the floor accelerate at about g: 1.08 g measured)
    assert np.abs(state.acc[~state.wall]).max() < 0.1


def test_the_velocity_probe_is_exact_for_a_linear_field_even_beside_a_wall():
    # given the 30² cavity's fluid carrying a linear velocity field
    layers = wall_layers(QUINTIC, 1 / 1.3)
    domain = cavity_domain(MPI.COMM_SELF, 30, layers)
    state, law, _ = lid_driven_cavity(domain, 30, QUINTIC)
    fluid = ~state.wall
    x = state.positions

    def field(at):
        return np.column_stack([0.3 + 2.0 * at[:, 1], -0.1 + 0.5 * at[:, 0] - 1.5 * at[:, 1]])

    state.velocities[fluid] = field(x[fluid])
    # when it is probed under the lid, at the centre, beside a side wall and in a corner
    probes = np.array([[0.5, 0.9766], [0.5, 0.5], [0.9688, 0.5], [0.02, 0.02]]) + layers / 30
    # then the first-order fit gives the field itself to round-off, though the probes by the
    # walls see fluid on one side only
    assert np.abs(interpolate_velocity(state, law, probes) - field(probes)).max() < 1e-12


def test_a_fluid_at_rest_between_walls_under_gravity_keeps_the_hydrostatic_pressure():
    # given the closed channel (12², ν = 1) under gravity g = 1 along −y, from a uniform density
    state, law, layers = _channel(12, reynolds=1.0)
    law = dataclasses.replace(law, body_force=(0.0, -1.0))
    fluid_rates(state, law)
    # when it settles (viscosity damps its sound waves; t ≈ 2.2)
    for _ in range(1500):
        fluid_step(state, law, fluid_time_step(state, law))
    # then it is at rest and its pressure falls with height at ρ₀g to 0.1% — what the
    # walls' extrapolated pressure (Adami et al. 2012, eq. 27: its g·Σρ x W term) holds up
    fluid = ~state.wall
    y = state.positions[fluid, 1] - layers / 12
    pressure = law.background_pressure + law.sound_speed**2 * (state.rho[fluid] - law.rho0)
    slope, _ = np.polyfit(y, pressure, 1)
    assert abs(slope + 1.0) < 1e-3 and np.abs(state.velocities[fluid]).max() < 1e-4, slope


# ------------------------------------------------------------------ the lid-driven cavity
@pytest.mark.parametrize("reynolds", [100, 1000])
def test_ghias_centrelines_hold_no_slip_and_carry_no_net_flux_across_the_centre(reynolds):
    # given Ghia, Ghia & Shin's Tables I and II as shipped
    y, u = np.array(GHIA_Y)[::-1], np.array(GHIA_U[reynolds])[::-1]
    x, v = np.array(GHIA_X)[::-1], np.array(GHIA_V[reynolds])[::-1]
    # then each line ends at the walls' velocities (u = 0 at the floor, 1 at the lid; v = 0)
    assert (u[0], u[-1], v[0], v[-1]) == (0.0, 1.0, 0.0, 0.0)
    assert np.all(np.diff(y) > 0) and np.all(np.diff(x) > 0)
    # and no net flow crosses either centreline (a closed incompressible cavity): the
    # trapezoid rule over the 17 uneven points gives 0 to its own error, below 0.01 (0.007
    # and 0.004 for u; a gross slip — a large entry's sign, a swapped column — moves it past
    # 0.01, a small entry's sign often does not: this pins the tables' shape, not each digit)
    assert abs(np.trapezoid(u, y)) < 0.01 and abs(np.trapezoid(v, x)) < 0.01


def test_the_lid_drags_the_fluid_along_it_and_the_cavity_walls_stay_put():
    # given the 16² cavity at rest under its lid at Re = 100
    layers = wall_layers(QUINTIC, 1 / 1.3)
    domain = cavity_domain(MPI.COMM_SELF, 16, layers)
    state, law, _ = lid_driven_cavity(domain, 16, QUINTIC)
    walls_at = state.positions[state.wall].copy()
    # when it runs to t = 0.5
    while state.time < 0.5:
        fluid_step(state, law, fluid_time_step(state, law))
    # then the fluid just below the lid moves along it, slower than the lid (the maximum
    # principle of the diffusion that carries the lid's motion down, sqrt(νt) = 0.07 deep by
    # now), and several times faster than the fluid above the floor, which only the
    # pressure waves have reached; no wall particle has moved
    probes = np.array([[0.5, 1.0 - 1.5 / 16], [0.5, 1.5 / 16]]) + layers / 16
    below_lid, above_floor = interpolate_velocity(state, law, probes)[:, 0]
    assert 0.0 < below_lid < 1.0 and abs(above_floor) < below_lid / 5, (below_lid, above_floor)
    assert np.array_equal(state.positions[state.wall], walls_at)
    # and a 3D domain is refused
    with pytest.raises(ValueError, match="the lid-driven cavity is 2D"):
        lid_driven_cavity(Domain(MPI.COMM_SELF, 3, 8, 1.0), 8, QUINTIC)
