"""Adaptive h from the density (sphstudy.core.smoothing) against small independent computations.

The references here are numpy direct sums of the kernel's own definition
(``Kernel.W``, not the passes' polynomial tables), roots from scipy's brentq, and
derivatives by central finite differences, so they share no algebra with the
Newton–Raphson solve, its analytic ∂W/∂h, Ω or ∇h.
"""


import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from sphstudy.campaign.spec import SpecError, parse_spec
from sphstudy.core import smoothing
from sphstudy.core.boxes import size_box
from sphstudy.core.estimators import H_FORMS, H_RULES
from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from sphstudy.core.smoothing import adaptive_h
from sphstudy.particles.case import build_periodic_set
from tests.scene_driver import launch
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]


def _density(point, positions, masses, kernel, h):
    """ρ(point, h) = Σ_b m_b W(|point − x_b|, h), the kernel's own definition."""
    r = np.linalg.norm(positions - point, axis=1)
    return float(np.sum(masses * kernel.W(r, h, positions.shape[1])))


def _solve_h(point, positions, masses, mass, kernel, eta, lo, hi):
    """The h with ρ(point, h) = mass (η/h)^d, by bracketing (brentq)."""
    dim = positions.shape[1]

    def f(h):
        return _density(point, positions, masses, kernel, h) - mass * (eta / h) ** dim

    return brentq(f, lo, hi, xtol=1e-15 * hi, rtol=1e-15, maxiter=500)


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dx_over_h", [0.6, 1.0])
def test_on_a_perfect_lattice_h_rho_omega_and_the_count_are_the_lattice_sums(kernel, dx_over_h):
    # given a periodic perfect lattice with ghosts beyond any h the solve may reach
    geom = size_box(3, dx_over_h, 0.2, kernel.kappa)
    pset = build_periodic_set(geom, halo_width=1.4 * kernel.kappa * geom.h)
    mass = geom.dx**3
    eta = 1.0 / dx_over_h
    # when every owned particle's h is solved from the density
    res = adaptive_h(pset.positions, pset.n_owned, mass, kernel, eta,
                     np.full(pset.n_owned, geom.h), 1.4 * geom.h)  # fmt: skip
    # then each agrees with the lattice sum Σ_o m W(|o|Δx, h) over integer offsets o
    reach = int(np.ceil(1.4 * kernel.kappa * geom.h / geom.dx))
    axis = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    sites = offsets * geom.dx
    masses = np.full(len(sites), mass)
    origin = np.zeros(3)
    h = _solve_h(origin, sites, masses, mass, kernel, eta, 0.5 * geom.h, 1.4 * geom.h)
    rho = _density(origin, sites, masses, kernel, h)
    step = 1e-6 * h
    drho_dh = (_density(origin, sites, masses, kernel, h + step)
               - _density(origin, sites, masses, kernel, h - step)) / (2 * step)  # fmt: skip
    omega = 1.0 + h / (3 * rho) * drho_dh
    count = int(np.count_nonzero(np.linalg.norm(sites, axis=1) < kernel.kappa * h))
    assert np.all(res.bracketed)
    assert np.abs(res.h / h - 1).max() < 1e-12
    assert np.abs(res.rho / rho - 1).max() < 1e-12
    assert np.abs(res.omega - omega).max() < 1e-7
    assert np.all(res.neighbours == count)
    # and the solve converged: residual at round-off, a handful of Newton steps, ∇h = 0
    assert res.residual.max() < 1e-13
    assert 1 <= res.iterations.max() <= 8
    assert np.abs(res.grad_h).max() < 1e-12


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
def test_grad_h_and_the_gradh_gradient_are_the_derivatives_along_h_of_x(kernel, rng):
    # given a disordered open box with unequal masses (the interior particles are solved)
    positions, n_targets, masses, h0 = _random_box(3, rng, sigma_over_dx=0.2)
    eta = h0 / np.cbrt(masses.mean())
    res = adaptive_h(positions, n_targets, masses, kernel, eta, np.full(n_targets, h0), 1.5 * h0)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions[:, 1])
    volumes = masses  # unit density
    # (the estimate needs every neighbour's own h; only the targets' is used in gather form)
    h_all = np.full(len(positions), h0)
    h_all[:n_targets] = res.h
    est = evaluate(positions, n_targets, volumes, values, [kernel], h_all,
                   ("standard", "standard_gradh"), grad_h=res.grad_h)  # fmt: skip
    gradh = est.gradients[kernel.label]["standard_gradh"]
    standard = est.gradients[kernel.label]["standard"]
    for a in range(0, n_targets, max(1, n_targets // 5)):
        # when h(x) is solved at points beside particle a (everything else fixed), and the
        # standard interpolant <A>(x) = Σ V_b A_b W(x − x_b, h(x)) is differenced there
        step = 1e-5 * h0
        fd_h, fd_interp = np.zeros(3), np.zeros(3)
        for i in range(3):
            sides = []
            for sign in (1, -1):
                point = positions[a].copy()
                point[i] += sign * step
                h = _solve_h(point, positions, masses, masses[a], kernel, eta, 0.5 * h0,
                             1.5 * h0)  # fmt: skip
                r = np.linalg.norm(positions - point, axis=1)
                sides.append((h, np.sum(volumes * values * kernel.W(r, h, 3))))
            fd_h[i] = (sides[0][0] - sides[1][0]) / (2 * step)
            fd_interp[i] = (sides[0][1] - sides[1][1]) / (2 * step)
        # then ∇h is the derivative of h(x), and standard_gradh that of the interpolant
        assert np.abs(res.grad_h[a] - fd_h).max() < 1e-6 * max(np.abs(fd_h).max(), 1e-3)
        assert np.abs(gradh[a] - fd_interp).max() < 1e-6 * np.abs(fd_interp).max()
        # while the standard gradient misses the term along ∇h
        assert np.abs(standard[a] - fd_interp).max() > 1e-4 * np.abs(fd_interp).max()


def test_a_cap_below_the_roots_grows_until_every_particle_has_one(monkeypatch):
    from mpi4py import MPI

    from sphstudy.parallel.domain import Domain
    from sphstudy.scenes.lattice import LatticeScene

    # given a jittered periodic box whose roots lie above 0.9 of the scene's h
    kernel = get_kernel("cubic")
    params = {"dim": 3, "dx_over_h": 0.8, "h_over_lambda": 0.1, "direction": [1, 0, 0],
              "sigma_over_dx": 0.1, "seed": 3}  # fmt: skip
    scene = LatticeScene(params)
    geom = scene.geometry(kernel.kappa, 10**6)

    def solve(first_cap):
        monkeypatch.setattr(smoothing, "FIRST_CAP", first_cap)
        domain = Domain.for_box(MPI.COMM_SELF.Dup(), geom)
        out = smoothing.solve_adaptive(scene.build(geom, domain, np.float64), kernel)
        domain.free()
        return out

    # when the first cap is too small for them, and when it is the default
    first_cap = smoothing.FIRST_CAP
    small, default = solve(0.9), solve(first_cap)
    # then the small cap took more rounds and gives the same h for every particle
    assert small.provenance["adaptive_cap_rounds"] > 1
    assert default.provenance["adaptive_cap_rounds"] == 1
    n = small.n_owned
    assert np.array_equal(small.gids[:n], default.gids[:n])
    assert np.abs(small.h[:n] / default.h[:n] - 1).max() < 1e-12
    # and every ghost carries its owner's h
    owner = {g: h for g, h in zip(default.gids[:n], default.h[:n], strict=True)}
    assert all(owner[g] == h for g, h in zip(default.gids, default.h, strict=True))


def test_on_a_graded_lattice_grad_h_follows_the_grading_of_equal_mass_particles():
    from mpi4py import MPI

    from sphstudy.parallel.domain import Domain
    from sphstudy.scenes import get_scene

    # given a perfect lattice graded along x (spacing Δx₀(1 + a sin kx)), equal masses
    kernel = get_kernel("cubic")
    a = 0.5
    params = {"dim": 3, "dx_over_h": 0.8, "h_over_lambda": 0.1, "sigma_over_dx": 0.0,
              "seed": 0, "direction": [1, 0, 0], "grading": a, "graded_axes": [0]}
    scene = get_scene("graded")(params)
    geom = scene.geometry(kernel.kappa, 10**6)
    domain = Domain.for_box(MPI.COMM_SELF.Dup(), geom)
    # when h is solved from the density
    pset = smoothing.solve_adaptive(scene.build(geom, domain, np.float64), kernel)
    domain.free()
    n = pset.n_owned
    x, h, grad_h = pset.positions[:n], np.asarray(pset.h)[:n], pset.grad_h
    # then ∇h follows the smooth law h ∝ (local spacing)^(1/3) of the grading: along x,
    # dh/dx = h (a k cos kx) / (3 (1 + a sin kx)), to the lattice-scale wiggle of the
    # density sum (∇h_a is the derivative of h(x) at the particle, which the probe test
    # above pins exactly; a mass per volume instead would leave ∇h ≈ 0 here)
    k = 2 * np.pi / geom.box_lengths[0]
    law = h * a * k * np.cos(k * x[:, 0]) / (3 * (1 + a * np.sin(k * x[:, 0])))
    assert np.corrcoef(grad_h[:, 0], law)[0, 1] > 0.98
    assert abs(np.sqrt(np.mean(grad_h[:, 0] ** 2)) / np.sqrt(np.mean(law**2)) - 1) < 0.1
    assert np.abs(grad_h[:, 1:]).max() < 1e-12 * np.abs(grad_h[:, 0]).max()


def _spec(grid, extra=""):
    return f"""
[campaign]
name = "t"
dim = 3
{extra}
[grid]
kernel = ["cubic"]
dx_over_h = [0.8]
h_over_lambda = [0.2]
sigma_over_dx = [0.0]
{grid}
"""


def test_impossible_smoothing_combinations_are_refused_naming_the_key():
    with pytest.raises(SpecError, match="needs the Ω and ∇h.*h_rule.*adaptive"):
        parse_spec(_spec('estimator = ["standard_gradh"]'))
    with pytest.raises(SpecError, match="h_form must be 'gather', got 'mean_h'"):
        parse_spec(_spec('estimator = ["standard_gradh"]\nh_rule = ["adaptive"]\n'
                         'h_form = ["mean_h"]'))  # fmt: skip
    with pytest.raises(SpecError, match="sampled targets"):
        parse_spec(_spec('h_rule = ["adaptive"]', "targets = 100"))
    with pytest.raises(SpecError, match=r"h_form\[0\] = 'midpoint' is not allowed.*mean_kernel"):
        parse_spec(_spec('h_form = ["midpoint"]'))
    with pytest.raises(SpecError, match=r"h_rule\[0\] = 'density' is not allowed.*adaptive"):
        parse_spec(_spec('h_rule = ["density"]'))
    # too few neighbours: one particle's own W(0) outweighs the target density at any h
    with pytest.raises(SpecError, match="no adaptive h.*dx_over_h"):
        parse_spec(_spec('h_rule = ["adaptive"]').replace("[0.8]", "[1.6]", 1))


def test_default_smoothing_axes_leave_the_case_ids_as_they_were():
    # given the same grid with and without the smoothing axes at their defaults
    plain = parse_spec(_spec('estimator = ["standard"]'))
    explicit = parse_spec(_spec('estimator = ["standard"]\nh_rule = ["scene"]\n'
                                'h_form = ["gather"]'))  # fmt: skip
    # then the cases (and so their ids and every earlier file) are the same
    assert [c.case_id for c in plain.cases] == [c.case_id for c in explicit.cases]
    assert "h_rule" not in plain.cases[0].params


@pytest.mark.mpi
def test_one_and_three_ranks_give_the_same_adaptive_h_and_estimates(tmp_path):
    # given a jittered box with adaptive h in a symmetrised form
    text = (_spec('h_rule = ["adaptive"]\nh_form = ["mean_kernel"]')
            .replace("sigma_over_dx = [0.0]", "sigma_over_dx = [0.2]")
            .replace("h_over_lambda = [0.2]", "h_over_lambda = [0.15]"))
    # when it runs on one rank and decomposed over three
    one, three = (launch(text, n_ranks, tmp_path) for n_ranks in (1, 3))
    # then every particle, matched by global id, has the same h and estimates to 1e-12
    a, b = np.argsort(one["gids"]), np.argsort(three["gids"])
    assert np.array_equal(one["gids"][a], three["gids"][b])
    assert np.abs(three["h"][b] / one["h"][a] - 1).max() <= 1e-12
    assert np.ptp(one["h"]) > 0.02 * one["h"].mean()  # h does vary
    for key in one.files:
        if key.startswith("gradient/"):
            want, got = one[key][a], three[key][b]
            assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), key


# ------------------------------------------------------------------ robustness
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grading=st.floats(0.0, 0.95), form=st.sampled_from(H_FORMS),
       rule=st.sampled_from(H_RULES), estimator=st.sampled_from(["standard", "corrected",
                                                                  "standard_gradh"]),
       dx_over_h=st.sampled_from([0.6, 0.8, 1.2, 1.5]),
       h_over_lambda=st.sampled_from([0.25, 0.125]), sigma=st.sampled_from([0.0, 0.3]),
       axes=st.sampled_from([[0], [0, 1], [2], [0, 3]]))  # fmt: skip
def test_every_form_and_grading_runs_or_is_refused_with_one_clear_message(
        grading, form, rule, estimator, dx_over_h, h_over_lambda, sigma, axes):
    from mpi4py import MPI

    from sphstudy.campaign.runner import run_campaign

    # given a graded case with any form, rule and grading up to 0.95
    text = f"""
[campaign]
name = "prop"
dim = 3
[grid]
scene = ["graded"]
kernel = ["cubic"]
dx_over_h = [{dx_over_h}]
h_over_lambda = [{h_over_lambda}]
sigma_over_dx = [{sigma}]
grading = [{grading}]
h_rule = ["{rule}"]
h_form = ["{form}"]
estimator = ["{estimator}"]
[scene.graded]
graded_axes = {axes}
"""
    # when it is parsed and run
    try:
        campaign = parse_spec(text)
    except SpecError as exc:
        # then either it is refused before any work, in one line naming what is wrong
        message = str(exc)
        assert "\n" not in message
        assert any(word in message for word in ("grading", "graded_axes", "h_rule", "h_form",
                                                "dx_over_h", "h_over_lambda")), message
        return
    records = run_campaign(campaign, None, MPI.COMM_WORLD, quiet=True)
    # or every case runs to finite norms
    assert len(records) == len(campaign.cases)
    for record in records.values() if isinstance(records, dict) else records:
        assert record["status"] in ("ok", "fallback"), record["reason"]
        assert np.isfinite(record["metrics"]["l2"])
