"""The adaptive-h solve where it has no root, where the box cannot hold its caps, and the
statistics it records, each against what the module notes state."""

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.core import smoothing
from sphstudy.core.boxes import BoxGeometry
from sphstudy.core.kernels import get_kernel
from sphstudy.parallel.domain import Domain
from sphstudy.particles.case import build_periodic_set

CUBIC = get_kernel("cubic")


def test_a_lone_particle_has_no_root_and_climbs_to_its_cap():
    # given one particle with no neighbour in 1D (cubic: σ w(0) = 2/3 < η = 1), so that
    # f(h) = ρ − ρ_h = m (2/3 − 1)/h < 0 at every h: with m = 3 and a first guess h = 1,
    # ρ = 2 and ρ_h = 3, a residual of exactly −1 that is no root
    with np.errstate(divide="ignore", invalid="ignore"):  # ∇h = ∇ρ/Ω with Ω = 0, below
        out = smoothing.adaptive_h(np.zeros((1, 1)), 1, 3.0, CUBIC, 1.0, 1.0, 8.0)
    # then h rises to the cap and the particle is reported as not bracketed, alone
    assert out.h[0] == pytest.approx(8.0, rel=1e-9)
    assert not out.bracketed[0] and out.neighbours[0] == 1
    # and its recorded residual is that of the cap: |ρ − ρ_h|/ρ_h = 1 − (2/3)/1
    assert out.residual[0] == pytest.approx(1 / 3, rel=1e-9)
    # and Ω = 1 + h/(dρ) ∂ρ/∂h = 0 there, since ρ = m σ w(0)/h alone
    assert out.omega[0] == pytest.approx(0.0, abs=1e-12)


def _box(n, h_over_dx, sigma=0.15):
    geom = BoxGeometry(3, n, float(n), 1.0, h_over_dx, 1 / h_over_dx, h_over_dx / n,
                       h_over_dx / n, 1, (1, 0, 0), CUBIC.kappa)  # fmt: skip
    domain = Domain.for_box(MPI.COMM_SELF.Dup(), geom)
    return build_periodic_set(geom, sigma_over_dx=sigma, seed=4, domain=domain), domain


def test_a_box_too_small_for_the_caps_is_refused_naming_the_halo_they_need():
    # given a box of 6 spacings (L/2 = 3) at h = 1.25 Δx: κh = 2.5 fits, but the first caps,
    # FIRST_CAP × h, need a halo of κ × FIRST_CAP × h ≥ L/2
    pset, domain = _box(6, 1.25)
    need = CUBIC.kappa * smoothing.FIRST_CAP * 1.25
    assert need >= 3.0
    # then the solve is refused, naming the halo width the caps need and the way out
    with pytest.raises(ValueError, match="box is too small") as err:
        smoothing.solve_adaptive(pset, CUBIC)
    assert f"κ·h_cap = {need:.4g} (" in str(err.value)
    domain.free()


def test_the_recorded_range_of_h_is_that_of_the_solved_particles_over_the_scene_h():
    # given a jittered box (every particle its own h)
    pset, domain = _box(8, 1.25, sigma=0.3)
    # when h is solved from the density
    out = smoothing.solve_adaptive(pset, CUBIC)
    domain.free()
    h = np.asarray(out.h)[: out.n_owned]
    stats = out.provenance
    # then the recorded range is that of h / h₀, h₀ the scene's h, and it is a real range
    assert stats["adaptive_h_min_over_h0"] == h.min() / pset.geom.h
    assert stats["adaptive_h_max_over_h0"] == h.max() / pset.geom.h
    assert stats["adaptive_h_min_over_h0"] < 1 < stats["adaptive_h_max_over_h0"]
    # and each particle's residual is within the recorded worst, itself converged
    assert 0 <= stats["adaptive_residual_max"] <= 1e-10
    assert 1 <= stats["adaptive_iterations_mean"] <= stats["adaptive_iterations_max"]
