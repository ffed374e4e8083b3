"""3D particle dynamics (sphstudy.dynamics.motion) against conservation, decomposition, theory.

The linear theory (sphstudy.dynamics.stability.dispersion_3d) is derived independently of the
force code (docs/dynamics.md); here it is checked twice: against the accelerations the
force pass gives a lattice displaced by one small mode (the linearisation itself), and
against the growth of that mode over time (the dynamics).
"""


import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.motion import Forces, accelerations, lattice_density, start_state
from sphstudy.dynamics.stability import (
    box_modes_3d,
    dispersion_3d_matrix,
    linear_growth_rate_3d,
    tensile_run_3d,
)
from sphstudy.parallel.domain import Domain
from tests.scene_driver import launch

SETTINGS = """
kernel = "{kernel}"
n = 8
dx_over_h = {dx_over_h}
pressure0 = {pressure0}
form = "{form}"
stress_epsilon = {stress}
sigma_over_dx = 0.1
seed = 3
steps = {steps}
h_rule = "{h_rule}"
"""


def _settings(kernel="cubic", dx_over_h=1.0, pressure0=1.0, form="symmetric", stress=0.0,
              steps=100, h_rule="constant"):  # fmt: skip
    return SETTINGS.format(kernel=kernel, dx_over_h=dx_over_h, pressure0=pressure0, form=form,
                           stress=stress, steps=steps, h_rule=h_rule)  # fmt: skip


@pytest.mark.mpi
@pytest.mark.parametrize("n_ranks", [1, 3])
@pytest.mark.parametrize("h_rule", ["constant", "adaptive"])
def test_the_plus_form_conserves_momentum_to_round_off_over_100_steps(tmp_path, n_ranks, h_rule):
    # given a jittered lattice at rest (zero momentum) under tension, with artificial
    # stress on (it is antisymmetric too) at one h, and with the grad-h forces where h is
    # solved from the density at every step
    text = (_settings(pressure0=-0.05, stress=0.3, steps=100) if h_rule == "constant"
            else _settings(pressure0=0.5, steps=100, h_rule="adaptive"))  # fmt: skip
    out = launch(text, n_ranks, tmp_path, module="tests.dynamics_driver")
    # when it has moved for 100 CFL steps, then the total momentum is round-off of Σ m|v|
    assert out["steps"] == 100 and out["scale"] > 1.0  # the particles did move
    assert np.abs(out["momentum"]).max() <= 1e-13 * out["scale"]


@pytest.mark.mpi
def test_the_difference_form_does_not_conserve_momentum(tmp_path):
    # given the same start under the difference form (not antisymmetric per pair)
    out = launch(_settings(pressure0=1.0, form="difference", steps=20), 1, tmp_path,
                 module="tests.dynamics_driver")  # fmt: skip
    # then momentum drifts far beyond round-off: the conservation test above can fail
    assert np.abs(out["momentum"]).max() > 1e-8 * out["scale"]


@pytest.mark.parametrize("form,h_rule", [("symmetric", "constant"), ("difference", "constant"),
                                         ("symmetric", "adaptive")])
@pytest.mark.mpi
def test_one_and_three_ranks_give_the_same_trajectory_for_20_steps(tmp_path, form, h_rule):
    # given the same start on one rank and decomposed over three (particles migrate
    # between ranks as they move, halos are rebuilt every step; an adaptive h is solved
    # again at every step)
    text = _settings(pressure0=1.0, form=form, steps=20, h_rule=h_rule)
    one, three = (launch(text, n_ranks, tmp_path, module="tests.dynamics_driver")
                  for n_ranks in (1, 3))  # fmt: skip
    # then every particle is where it would be on one rank, to 1e-12 of the spacing
    assert np.array_equal(one["gids"], three["gids"]) and one["gids"].size == 8**3
    assert np.abs(one["positions"] - three["positions"]).max() <= 1e-12
    assert np.abs(one["velocities"] - three["velocities"]).max() <= 1e-12
    assert abs(float(one["time"]) - float(three["time"])) <= 1e-12 * float(one["time"])
    assert np.abs(one["h"] - three["h"]).max() <= 1e-12
    if h_rule == "adaptive":  # the solve moved h off the first guess, per particle
        assert np.ptp(one["h"]) > 1e-3


def _mode_accelerations(kernel, dx_over_h, pressure, form, k, polarisation, amplitude, stress):
    n = 8
    h = 1.0 / dx_over_h
    domain = Domain(MPI.COMM_SELF, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    shape = np.cos(sites @ k) + np.sin(sites @ k)
    forces = Forces(kernel, h, 1.0, lattice_density(kernel, 3, 1.0, h), pressure, form=form,
                    stress_epsilon=stress)  # fmt: skip
    out = []
    for sign in (1.0, -1.0):
        state = start_state(domain, sites + sign * amplitude * np.outer(shape, polarisation), gids)
        accelerations(state, forces)
        out.append(state.acc[np.argsort(state.gids)])
    domain.free()
    return (out[0] - out[1]) / (2.0 * amplitude), shape


@pytest.mark.parametrize("form,pressure,stress", [("symmetric", -0.1, 0.0), ("symmetric", 0.3, 0.0),
                                                  ("symmetric", -0.1, 0.3),
                                                  ("difference", 0.5, 0.0)])
# no lattice distance on a knot of the cubic spline (q = 1), where its third derivative
# jumps and the central difference would carry an O(amplitude) error
@pytest.mark.parametrize("kernel,dx_over_h", [("cubic", 0.9), ("wendland_c4", 0.8)])
def test_the_linear_theory_is_the_linearised_force_of_the_code(kernel, dx_over_h, form, pressure,
                                                               stress):  # fmt: skip
    # given box modes of an 8³ lattice along and off the axes, each polarisation
    kernel = get_kernel(kernel)
    modes = box_modes_3d(8)[[4, 9, 73, 300, 511 - 1]]
    for k in modes:
        matrix = dispersion_3d_matrix(kernel, dx_over_h, pressure, form, k[None], 1.0, stress)[0]
        for polarisation in np.eye(3):
            # when the force pass acts on the lattice displaced by that mode (central
            # difference of ±1e-6 Δx cancels the quadratic response)
            response, shape = _mode_accelerations(kernel, dx_over_h, pressure, form, k,
                                                  polarisation, 1e-6, stress)  # fmt: skip
            # then each particle's acceleration is −M ε times the mode's shape
            expected = -np.outer(shape, matrix @ polarisation)
            # (the floor: round-off of ρ, ~1e-16, over the 2e-6 of the difference, times
            # c² |∇W| sums of order one)
            floor = 1e-9
            assert np.abs(response - expected).max() <= 1e-7 * np.abs(matrix).max() + floor


@pytest.mark.parametrize("kernel,dx_over_h,pressure,stress", [
    ("cubic", 1.0, -0.1, 0.0), ("cubic", 1.2, -0.1, 0.0), ("wendland_c4", 1.0, -0.1, 0.0),
    ("cubic", 1.0, -0.1, 0.2), ("quintic", 1.0, -0.2, 0.0)])  # fmt: skip
def test_a_tension_mode_grows_at_the_rate_of_the_3d_lattice_linear_theory(kernel, dx_over_h,
                                                                          pressure, stress):
    # given the fastest-growing eigenmode of a lattice under tension seeded at 1e-7 Δx
    run = tensile_run_3d(get_kernel(kernel), dx_over_h, pressure, n=10 if kernel != "quintic"
                         else 12, start="mode", stress_epsilon=stress)  # fmt: skip
    # when it grows (unstable, as the theory says), then at the predicted rate within 1%
    assert run.rate_predicted > 0 and run.unstable
    assert run.rate_measured == pytest.approx(run.rate_predicted, rel=0.01)


def test_noise_on_a_lattice_under_tension_grows_no_faster_than_the_fastest_mode():
    # given random displacements (every mode at once) on the cubic lattice under tension
    run = tensile_run_3d(get_kernel("cubic"), 1.0, -0.1, n=10, start="noise")
    # then the rms grows, but never faster than the fastest mode, and within 20% of it
    assert run.unstable
    assert 0.8 * run.rate_predicted <= run.rate_measured <= 1.01 * run.rate_predicted


def test_the_difference_form_has_no_tensile_instability():
    # given a lattice under tension: the difference form's force has no P0 term at all
    kernel = get_kernel("cubic")
    modes = box_modes_3d(8)
    for pressure in (-0.5, 0.0, 0.5):
        # then its linear theory predicts no growing mode, at any pressure
        assert linear_growth_rate_3d(kernel, 1.0, pressure, "difference", 8) == 0.0
    # while the "+" form's does under tension
    assert linear_growth_rate_3d(kernel, 1.0, -0.5, "symmetric", 8) > 0.1
    assert modes.shape == (8**3 - 1, 3)


@pytest.mark.parametrize("dx_over_h", [0.8, 1.0, 1.2])
def test_monaghans_artificial_stress_slows_the_fastest_tension_mode(dx_over_h):
    # given the cubic lattice under tension, with Monaghan's (2000) ε up to 0.2 at n = 4
    kernel = get_kernel("cubic")
    rates = [linear_growth_rate_3d(kernel, dx_over_h, -0.1, "symmetric", 10, stress_epsilon=eps)
             for eps in (0.0, 0.1, 0.2)]  # fmt: skip
    # then each stronger stress slows the fastest mode (it does not reach zero: the
    # repulsion then acts like a pressure, and the simple cubic lattice is unstable under
    # compression too; the report's tension section shows it)
    assert rates[0] > rates[1] > rates[2] > 0


def _energy_drift(h_rule, dt, steps):
    from sphstudy.dynamics.motion import energy, integrate

    n, dx_over_h = 8, 0.8
    kernel = get_kernel("cubic")
    h = 1.0 / dx_over_h
    domain = Domain(MPI.COMM_SELF, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    start = sites + 0.15 * np.random.default_rng([7, 0]).standard_normal(sites.shape)
    forces = Forces(kernel, h, 1.0, lattice_density(kernel, 3, 1.0, h), 1.0, h_rule=h_rule)
    state = start_state(domain, start, gids)
    accelerations(state, forces)
    e0, _ = energy(state, forces)
    integrate(state, forces, steps, dt=dt)
    e1, kinetic = energy(state, forces)
    domain.free()
    return abs(e1 - e0) / kinetic


@pytest.mark.parametrize("h_rule", ["constant", "adaptive"])
def test_the_plus_form_conserves_energy_at_second_order_in_the_step(h_rule):
    # given a jittered lattice released at positive pressure, integrated to the same time
    # with a step and with half of it (no damping)
    coarse = _energy_drift(h_rule, 0.08, 25)
    fine = _energy_drift(h_rule, 0.04, 50)
    # then the energy error is small against the kinetic energy gained, and falls as Δt²:
    # with an adaptive h this holds only with the grad-h (Ω) terms in the force
    assert coarse < 5e-3
    assert 3.5 < coarse / fine < 4.5


def test_without_the_grad_h_terms_the_energy_error_does_not_fall_with_the_step(monkeypatch):
    # given the adaptive-h forces with Ω forced to 1 (the grad-h terms dropped)
    import dataclasses

    import sphstudy.core.smoothing

    solve = sphstudy.core.smoothing.adaptive_h

    def without_omega(*args, **kwargs):
        out = solve(*args, **kwargs)
        return dataclasses.replace(out, omega=np.ones_like(out.omega))

    monkeypatch.setattr(sphstudy.core.smoothing, "adaptive_h", without_omega)
    coarse = _energy_drift("adaptive", 0.08, 25)
    fine = _energy_drift("adaptive", 0.04, 50)
    # then halving the step no longer divides the error by four: the check above can fail
    assert coarse / fine < 2.0
