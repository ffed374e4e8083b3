"""The perfect-lattice oracle: computed estimates against Poisson / lattice sums."""

import numpy as np
import pytest

from sphstudy.core import theory
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box
from sphstudy.core.operators import number_density
from sphstudy.particles.case import build_periodic_set, evaluate_set

from .conftest import ACCEPTANCE_KERNELS, ALL_KERNELS, kernel_by_name

CASES_1D = [(d, hl) for d in (0.5, 0.8, 1.0) for hl in (0.01, 0.05)]
CASES_3D = [(d, hl) for d in (0.6, 0.8, 1.0) for hl in (0.1, 0.2)]


def _check_against_theory(kernel, dim, dx_over_h, h_over_lambda, direction=None):
    # given a perfect periodic lattice and a plane wave
    geom = size_box(dim, dx_over_h, h_over_lambda, kernel.kappa, direction=direction)
    pset = build_periodic_set(geom)
    wave = PlaneWave(geom.wave_vector)
    # when the standard and corrected gradients are computed particle by particle
    result = evaluate_set(pset, [kernel], wave, gradients=("standard", "corrected"))
    est = result["estimates"].gradients[kernel.label]
    # then each particle's value is cos(k·x_a) times the lattice-sum amplitude
    sums = theory.lattice_sums(kernel, dim, dx_over_h, geom.wave_vector * geom.h)
    phase = np.cos(pset.positions[: pset.n_targets] @ geom.wave_vector)[:, None]
    for name, amplitude in (("standard", sums.gh), ("corrected", sums.gh / sums.matrix)):
        predicted = phase * amplitude / geom.h
        scale = np.max(np.abs(predicted))
        assert np.max(np.abs(est[name] - predicted)) <= 1e-11 * scale, name
    # and the L2 norms agree with the prediction for the box
    pred = theory.predict(kernel, geom)
    norms = result["kernels"][kernel.label]["gradient"]
    for name in ("standard", "corrected"):
        assert norms[name]["l2"] == pytest.approx(pred[f"l2_{name}"], rel=1e-9, abs=1e-13)


@pytest.mark.parametrize("volume", ["nominal", "summation"])
@pytest.mark.parametrize(("name", "dx_over_h"), [("cubic", 0.7), ("wendland_c4", 0.5),
                                                 ("quintic", 1.0)])  # fmt: skip
def test_every_estimator_with_a_lattice_equivalent_matches_its_prediction(name, dx_over_h,
                                                                          volume):  # fmt: skip
    # given a perfect 3D lattice with nominal or summation volumes
    kernel = get_kernel(name)
    geom = size_box(3, dx_over_h, 0.1, kernel.kappa)
    pset = build_periodic_set(geom)
    # when every gradient estimator is evaluated
    result = evaluate_set(pset, [kernel], PlaneWave(geom.wave_vector), volume=volume)
    norms = result["kernels"][kernel.label]["gradient"]
    # then each estimator with a closed form matches it (standard family, Shepard, corrected)
    pred = theory.predict(kernel, geom)
    covered = [e for e in norms if theory.predicted_l2(pred, e, volume) is not None]
    assert set(covered) == set(norms) - {"rk1"}
    for estimator in covered:
        expected = theory.predicted_l2(pred, estimator, volume)
        assert norms[estimator]["l2"] == pytest.approx(expected, rel=1e-10), estimator
    # and the Shepard form differs from the standard one, so the division by S is tested
    assert abs(pred["l2_shepard"] - pred["l2_standard"]) > 1e-6 * pred["l2_standard"]


@pytest.mark.parametrize("name", ACCEPTANCE_KERNELS)
@pytest.mark.parametrize(("dx_over_h", "h_over_lambda"), CASES_1D)
def test_1d_lattice_matches_theory(name, dx_over_h, h_over_lambda):
    _check_against_theory(kernel_by_name(name), 1, dx_over_h, h_over_lambda)


@pytest.mark.parametrize("name", ACCEPTANCE_KERNELS)
@pytest.mark.parametrize(("dx_over_h", "h_over_lambda"), CASES_3D)
def test_3d_lattice_matches_theory(name, dx_over_h, h_over_lambda):
    _check_against_theory(kernel_by_name(name), 3, dx_over_h, h_over_lambda)


@pytest.mark.parametrize("direction", [(1, 1, 0), (1, 1, 1), (2, 1, 0)])
def test_3d_lattice_matches_theory_off_axis(direction):
    _check_against_theory(get_kernel("cubic"), 3, 0.8, 0.1, direction)


@pytest.mark.parametrize("name", ALL_KERNELS)
@pytest.mark.parametrize("dx_over_h", [0.4, 0.7, 1.0, 1.3])
def test_fourier_and_real_space_sums_agree_in_1d(name, dx_over_h):
    # given both independent forms of the perfect-lattice sum (the Gaussian cut
    # at κ = 8, so that its jump exp(-64) does not limit the Fourier sum)
    kernel = get_kernel(name, kappa=8.0) if name == "gaussian" else get_kernel(name)
    for kh in (0.05, 0.6):
        real, fourier = theory.lattice_sums(kernel, 1, dx_over_h, np.array([kh]), "both")
        # then the Fourier sum has converged for every kernel smoother than β = 1
        # (Ŵ ~ s^-(β+2) in 1D), and agrees with the exact real-space sum to
        # round-off or, where it has not converged, to within its own estimate
        # (measured over these kernels, Δx/h and kh where the sum converged: ĝ to 9.97e-13
        # relative, poly5 at Δx/h = 1.3, and M to 2.9e-14 absolute; where it has not
        # converged, poly2, the differences are at most 1.00003× the truncation estimate)
        if kernel.beta >= 2 or kernel.is_gaussian:
            assert fourier.truncation < 1e-13
        bound = max(1e-12 * abs(real.gh[0]), 10 * fourier.truncation)
        assert abs(fourier.gh[0] - real.gh[0]) <= bound
        assert abs(fourier.matrix - real.matrix) <= max(1e-13, 10 * fourier.truncation)


# Measured |Fourier − real| of Wendland C6 in 3D (ĝh, M): 1.09e-13 and 2.9e-14 at Δx/h = 0.6,
# 2.48e-12 and 4.09e-12 at Δx/h = 1.0, where the term budget stops the Fourier sum short
# (estimated truncation 5.2e-10).  Each tolerance is 2.4–3.4× the measured value.
C6_3D_TOLERANCE = {0.6: (3e-13, 1e-13), 1.0: (7.5e-12, 1e-11)}


@pytest.mark.parametrize("dx_over_h", sorted(C6_3D_TOLERANCE))
def test_fourier_and_real_space_sums_agree_in_3d_for_a_smooth_kernel(dx_over_h):
    # given Wendland C6 (β = 7), whose Fourier sum converges in 3D within the term budget
    kernel = get_kernel("wendland_c6")
    # when both forms of the lattice sum are computed
    real, fourier = theory.lattice_sums(kernel, 3, dx_over_h, np.array([0.6, 0, 0]), "both")
    # then they agree to what is measured for them, not to a bound 100× looser
    gh_tolerance, matrix_tolerance = C6_3D_TOLERANCE[dx_over_h]
    assert fourier.truncation < 1e-9
    assert np.max(np.abs(fourier.gh - real.gh)) <= gh_tolerance
    assert abs(fourier.matrix - real.matrix) <= matrix_tolerance


def test_fourier_and_real_space_sums_agree_in_3d_for_the_gaussian():
    kernel = get_kernel("gaussian", kappa=6.0)
    for dx_over_h in (0.8, 1.2):
        real, fourier = theory.lattice_sums(kernel, 3, dx_over_h, np.array([0.6, 0.3, 0.0]),
                                            "both")  # fmt: skip
        assert np.max(np.abs(fourier.gh - real.gh)) < 1e-13
        assert abs(fourier.matrix - real.matrix) < 1e-13


def test_fourier_and_real_space_sums_agree_in_2d_for_the_gaussian():
    # given the Gaussian cut at κ = 6 in 2D, where the Fourier sum's matrix needs Ŵ' by
    # five-point differences (no complex step through J0)
    kernel = get_kernel("gaussian", kappa=6.0)
    for dx_over_h in (0.8, 1.2):
        real, fourier = theory.lattice_sums(kernel, 2, dx_over_h, np.array([0.6, 0.3]), "both")
        # then the amplitudes agree to round-off (measured 1.0e-14 and 2.1e-15) and the
        # matrices to the differences' error (measured 2.4e-11 and 9.1e-11)
        assert np.max(np.abs(fourier.gh - real.gh)) < 1e-13
        assert abs(fourier.matrix - real.matrix) < 3e-10


def test_smoothing_error_is_quadratic_in_h_over_lambda():
    # Ŵ(kh) − 1 ≈ −(kh)² ∫q²w/(2d)... : halving h/λ quarters the smoothing error
    kernel = get_kernel("cubic")
    errors = [1 - kernel.fourier(np.array([2 * np.pi * hl]), 3)[0] for hl in (0.01, 0.005)]
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=1e-3)


def test_corrected_estimate_on_lattice_has_unit_linear_response():
    # dividing by M makes the corrected estimate exact as k -> 0
    kernel = get_kernel("quintic")
    sums = theory.real_space_sums(kernel, 3, 0.7, np.array([1e-6, 0.0, 0.0]))
    assert sums.gh[0] / sums.matrix / 1e-6 == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize(("dim", "name"), [(1, "quintic"), (1, "wendland_c4"), (1, "cubic"),
                                           (3, "cubic"), (3, "wendland_c6")])  # fmt: skip
@pytest.mark.parametrize("dx_over_h", [0.6, 1.0])
def test_summation_volume_on_a_lattice_matches_the_lattice_density(dim, name, dx_over_h):
    # given a perfect periodic lattice
    kernel = get_kernel(name)
    geom = size_box(dim, dx_over_h, 0.1, kernel.kappa)
    pset = build_periodic_set(geom)
    # when Σ_c W_ac is computed through the cell lists and ghosts
    density = number_density(pset.positions, pset.n_targets, kernel, geom.h)
    # then Δx^d Σ_c W_ac is the lattice sum at every particle ...
    exact = theory.lattice_density(kernel, dim, dx_over_h)
    assert np.max(np.abs(density * geom.dx**dim - exact)) < 1e-13
    # ... which Poisson summation, Σ_G Ŵ(|G|h), confirms independently
    # (Ŵ decays as s^-(β+d+1) in d = 3 and s^-(β+2) in d = 1; the cubic's 3D sum
    # converges too slowly to confirm below ~1e-7 and is left to the real-space sum)
    if dim == 1 or kernel.beta >= 4:
        tolerance = 1e-12 if dim == 1 else 1e-11
        assert abs(theory.lattice_density(kernel, dim, dx_over_h, "fourier") - exact) < tolerance
    # and a case run with summation volumes is the nominal case scaled by 1/that sum
    wave = PlaneWave(geom.wave_vector)
    summed = evaluate_set(pset, [kernel], wave, ("standard",), volume="summation")
    nominal = evaluate_set(pset, [kernel], wave, ("standard",), volume="nominal")
    g_sum = summed["estimates"].gradients[kernel.label]["standard"]
    g_nom = nominal["estimates"].gradients[kernel.label]["standard"]
    np.testing.assert_allclose(g_sum, g_nom / exact, rtol=0, atol=1e-12 * np.abs(g_nom).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in ALL_KERNELS if n != "gaussian"])
@pytest.mark.parametrize(("dx_over_h", "h_over_lambda"), [(0.5, 0.05), (0.35, 0.1)])
def test_3d_lattice_matches_theory_on_fine_lattices(name, dx_over_h, h_over_lambda):
    # the acceptance sweep extended to every compact kernel and to finer, larger
    # boxes (the κ = 5.3 Gaussian would need ~1e4 neighbours per particle here)
    _check_against_theory(kernel_by_name(name), 3, dx_over_h, h_over_lambda)


def test_support_without_lattice_neighbours_predicts_the_fallback():
    # given a support narrower than the spacing (cubic, κh = Δx: no neighbour inside)
    from sphstudy.core.fields import PlaneWave
    from sphstudy.core.kernels import get_kernel
    from sphstudy.core.lattice import size_box
    from sphstudy.core.theory import predict
    from sphstudy.particles.case import build_periodic_set, evaluate_set

    kernel = get_kernel("cubic")
    geom = size_box(3, 2.0, 0.1, kernel.kappa)
    # when theory predicts and the pass computes the corrected gradient
    prediction = predict(kernel, geom)
    pset = build_periodic_set(geom, 0.0)
    res = evaluate_set(pset, [kernel], PlaneWave(geom.wave_vector), ("corrected",),
                       perfect_lattice=True)["kernels"][kernel.label]
    # then the singular matrix makes every particle fall back, as theory says: the
    # estimate is the (here zero) standard one, with no NaN on either side
    assert prediction["correction_matrix"] == 0.0
    assert prediction["ratio_corrected"] == prediction["ratio_standard"] == 0.0
    assert res["fallbacks"]["corrected"] == geom.n_particles
    assert res["gradient"]["corrected"]["lattice_residual"] == 0.0


# ------------------------------------------------- the split into smoothing and discretisation
def _cubic_spline_w(q, dim):
    """Monaghan's M4 cubic spline w_d(q), support 2 (Monaghan 1992, ARA&A 30, 543, Eq. 2.6),
    σ₁ = 2/3, σ₃ = 1/π — written out here, not taken from sphstudy.core.kernels."""
    sigma = {1: 2.0 / 3.0, 3: 1.0 / np.pi}[dim]
    q = np.abs(q)
    inner = 1.0 - 1.5 * q**2 + 0.75 * q**3
    outer = 0.25 * (2.0 - q) ** 3
    return sigma * np.where(q < 1.0, inner, np.where(q < 2.0, outer, 0.0))


def _cubic_spline_w_hat(s, dim):
    """Ŵ(kh) of the cubic spline, independently of sphstudy: in 1D the M4 B-spline's
    transform sinc⁴(kh/2) (Schoenberg 1946; Monaghan 1985, J. Comput. Phys. 60, 253), in 3D
    4π∫ w₃(q) q² sin(sq)/(sq) dq by adaptive quadrature of the literal polynomial."""
    from scipy.integrate import quad

    if dim == 1:
        return (np.sin(s / 2) / (s / 2)) ** 4

    def integrand(q):
        return 4 * np.pi * _cubic_spline_w(q, 3) * q * np.sin(s * q) / s

    return sum(quad(integrand, a, b, epsabs=1e-14, epsrel=1e-13)[0] for a, b in ((0, 1), (1, 2)))


@pytest.mark.parametrize(("dim", "h_over_lambda"), [(1, 0.1), (3, 0.2)])
def test_smoothing_and_discretisation_parts_match_theory_on_lattices(dim, h_over_lambda):
    from mpi4py import MPI

    from sphstudy.campaign.runner import run_campaign
    from sphstudy.campaign.spec import parse_spec

    # given perfect cubic-spline lattices at two Δx/h, with the standard and corrected
    # gradients, run as a campaign through the public path (in memory)
    campaign = parse_spec(f"""
[campaign]
name = "split"
dim = {dim}
[grid]
kernel = ["cubic"]
dx_over_h = [0.7, 0.9]
h_over_lambda = [{h_over_lambda}]
sigma_over_dx = [0.0]
estimator = ["standard", "corrected"]
""")
    # when each case's error is split into the smoothing part (Ŵ(kh) − 1)∇A and the rest
    records = run_campaign(campaign, None, MPI.COMM_WORLD, quiet=True)
    assert len(records) == 4
    kernel = get_kernel("cubic")
    for record in records.values():
        params, measured = record["params"], record["metrics"]
        geom = size_box(dim, params["dx_over_h"], params["h_over_lambda"], kernel.kappa)
        assert record["geometry"]["n"] == geom.n and record["geometry"]["h"] == geom.h
        where = f"{params['estimator']} at Δx/h = {params['dx_over_h']}"
        # then the smoothing part is |Ŵ(kh) − 1| times the rms of cos(k·x_a), √½ here (more
        # than 2 particles per wavelength, so 2k does not alias to zero), with Ŵ computed
        # independently of sphstudy (measured agreement ≤ 7e-16 relative)
        assert geom.dx * np.linalg.norm(geom.wave_vector) < np.pi / 2
        w_hat = _cubic_spline_w_hat(np.linalg.norm(geom.wave_vector) * geom.h, dim)
        smoothing = abs(w_hat - 1.0) * np.sqrt(0.5)
        assert measured["l2_smoothing"] == pytest.approx(smoothing, rel=1e-13, abs=0), where
        # and theory predicts both parts as they are measured (discretisation: measured worst
        # 3.9e-15 absolute, 1.3e-11 relative of a 3e-4 part; allowed 1e-13 absolute)
        pred = theory.predict(kernel, geom)
        assert pred["l2_smoothing"] == pytest.approx(smoothing, rel=1e-13, abs=0), where
        disc = theory.predicted_l2(pred, params["estimator"], metric="l2_discretisation")
        assert measured["l2_discretisation"] == pytest.approx(disc, rel=0, abs=1e-13), where
        # and the parts are far enough apart, and from the whole error, that a swap of the
        # two or a split with Ŵ = 1 (discretisation part = the whole error) could not pass
        assert disc < 0.5 * smoothing and abs(measured["l2"] - disc) > 0.5 * measured["l2"]
        # and on the lattice the error is along k, so the parts add up to it, with a sign
        # (measured ≤ 1e-13 relative)
        l2 = measured["l2"]
        assert min(abs(l2 - abs(smoothing - disc)), abs(l2 - (smoothing + disc))) <= 1e-12 * l2


def test_auto_takes_the_fourier_sum_only_where_it_has_converged():
    # given poly2 (β = 1: Ŵ ~ s^-3 in 1D, a Fourier sum that the term budget stops short)
    # and Wendland C6 (β = 7, converged)
    for name, method in (("poly2", "real"), ("wendland_c6", "fourier")):
        sums = theory.lattice_sums(get_kernel(name), 1, 0.7, np.array([0.3]), "auto")
        # then auto returns the real-space sum where the Fourier one has not converged
        assert sums.method == method
        assert sums.method == "real" or sums.truncation < 1e-14
