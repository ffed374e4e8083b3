"""Estimators: numba against the numpy reference, consistency, conservation, fusion."""

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box
from sphstudy.core.operators import FIXED_H_GRADIENTS, LAPLACIAN_ESTIMATORS, evaluate
from sphstudy.particles.case import build_open_set, build_periodic_set
from tests.cover import cover_then_product
from tests.reference import reference_gradient, reference_laplacian

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4"), get_kernel("gaussian")]


def _random_box(dim, rng, sigma_over_dx=0.3):
    """Open box: a jittered lattice with random volumes; the first n_targets are interior."""
    n = {1: 40, 2: 16, 3: 9}[dim]
    dx = 1.0 / n
    h = 1.3 * dx
    axis = (np.arange(n) + 0.5) * dx
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    positions = grid + sigma_over_dx * dx * rng.standard_normal(grid.shape)
    reach = 3.0 * h
    inside = np.all((positions > reach) & (positions < 1.0 - reach), axis=1)
    order = np.concatenate([np.flatnonzero(inside), np.flatnonzero(~inside)])
    positions = positions[order]
    volumes = dx**dim * rng.uniform(0.8, 1.2, positions.shape[0])
    return positions, int(inside.sum()), volumes, h


def _laplacian_term_scale(positions, n_targets, volumes, values, kernel, h):
    dim = positions.shape[1]
    x = positions[:n_targets, None, :] - positions[None, :, :]
    r = np.sqrt(np.sum(x * x, axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        psi = np.where(r > 0, 2 * kernel.dw_dq(r / h, dim) / h ** (dim + 1) / r, 0.0)
    return np.sum(volumes * np.abs(values[None, :] - values[:n_targets, None]) * np.abs(psi), 1)


@pytest.mark.parametrize(("kernel", "dim"), cover_then_product(
    KERNELS, [1, 2, 3], ids=lambda v: v.name if hasattr(v, "name") else str(v)))
def test_numba_matches_numpy_reference(dim, kernel, rng):
    # given a disordered box, random volumes and a smooth random field
    positions, n_targets, volumes, h = _random_box(dim, rng)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions @ np.ones(dim))
    # when every estimator runs in one fused pass
    est = evaluate(positions, n_targets, volumes, values, [kernel], h,
                   gradients=FIXED_H_GRADIENTS, laplacians=LAPLACIAN_ESTIMATORS)  # fmt: skip
    # then each matches its independent reference to round-off
    for name in FIXED_H_GRADIENTS:
        want = reference_gradient(name, positions, n_targets, volumes, values, kernel, h)
        got = est.gradients[kernel.label][name]
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want)), name
    # Laplacians subtract the linear part of A_b − A_a after summing, so their
    # round-off yardstick is the size of the summed terms, Σ_b V_b |A_b − A_a| |ψ_ab|
    # (ψ the Brookshaw weight), not the (smaller) result.
    term_scale = np.max(_laplacian_term_scale(positions, n_targets, volumes, values, kernel, h))
    for name in LAPLACIAN_ESTIMATORS:
        want = reference_laplacian(name, positions, n_targets, volumes, values, kernel, h)
        got = est.laplacians[kernel.label][name]
        assert np.max(np.abs(got - want)) <= 1e-13 * term_scale, name
    assert not np.any(est.fallback_flags[kernel.label])


def _disordered_open_box(dim, sigma_over_dx=0.3):
    geom = size_box(dim, 0.8, {1: 0.02, 2: 0.05, 3: 0.1}[dim], 2.0)
    return build_open_set(geom, sigma_over_dx, seed=11)


def _field(dim, degree):
    rng = np.random.default_rng(degree + 10 * dim)
    linear = rng.uniform(-2, 2, dim) if degree >= 1 else np.zeros(dim)
    hess = rng.uniform(-2, 2, (dim, dim)) if degree >= 2 else np.zeros((dim, dim))
    hess = hess + hess.T
    return 0.7, linear, hess


def _evaluate_poly(pset, degree, gradients, laplacians=()):
    c0, g, hess = _field(pset.geom.dim, degree)
    x = pset.positions
    values = c0 + x @ g + 0.5 * np.einsum("ai,ij,aj->a", x, hess, x)
    volumes = np.full(x.shape[0], pset.geom.dx**pset.geom.dim)
    est = evaluate(x, pset.n_targets, volumes, values, [get_kernel("cubic")], pset.geom.h,
                   gradients=gradients, laplacians=laplacians)  # fmt: skip
    exact = g + x[: pset.n_targets] @ hess
    return est, exact, hess


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_first_order_estimators_reproduce_linear_fields(dim):
    # given a linear field on a disordered (σ/Δx = 0.3) open box
    pset = _disordered_open_box(dim)
    est, exact, _ = _evaluate_poly(pset, 1, ("corrected", "rk1", "standard"))
    scale = np.max(np.abs(exact))
    # then corrected and rk1 are exact to round-off
    for name in ("corrected", "rk1"):
        err = np.max(np.abs(est.gradients["cubic"][name] - exact))
        assert err <= 1e-11 * scale, (name, err)
    # while the standard form is not (the test can tell the difference)
    assert np.max(np.abs(est.gradients["cubic"]["standard"] - exact)) > 1e-3 * scale


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_zeroth_order_estimators_are_exact_for_constants(dim):
    pset = _disordered_open_box(dim)
    est, exact, _ = _evaluate_poly(pset, 0, ("difference", "shepard", "standard"))
    gradient_scale = 0.7 / pset.geom.h  # size of the individual terms that cancel
    for name in ("difference", "shepard"):
        assert np.max(np.abs(est.gradients["cubic"][name])) <= 1e-12 * gradient_scale
    assert np.max(np.abs(est.gradients["cubic"]["standard"])) > 1e-3 * gradient_scale


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_corrected_laplacian_reproduces_quadratics(dim):
    pset = _disordered_open_box(dim)
    est, _, hess = _evaluate_poly(pset, 2, (), ("corrected", "brookshaw"))
    trace = np.trace(hess)
    err = np.abs(est.laplacians["cubic"]["corrected"] - trace)
    assert np.max(err) <= 2e-11 * max(1.0, abs(trace))
    brookshaw_err = np.abs(est.laplacians["cubic"]["brookshaw"] - trace)
    assert np.max(brookshaw_err) > 1e-2 * abs(trace)


def test_symmetric_form_conserves_exactly():
    # given a disordered periodic box
    geom = size_box(3, 0.8, 0.1, 2.0)
    pset = build_periodic_set(geom, sigma_over_dx=0.2, seed=3)
    values = pset.fill(np.sin(pset.positions[: pset.n_owned] @ geom.wave_vector) + 2.0)
    vol = np.full(pset.positions.shape[0], geom.dx**3)
    est = evaluate(pset.positions, pset.n_targets, vol, values, [get_kernel("cubic")], geom.h,
                   gradients=("symmetric", "difference"))  # fmt: skip
    # when the estimates are summed with the particle volumes
    sym = est.gradients["cubic"]["symmetric"]
    total = np.abs(np.sum(vol[: pset.n_targets, None] * sym, axis=0))
    magnitude = np.sum(np.abs(vol[: pset.n_targets, None] * sym), axis=0)
    # then Σ V_a (A_a + A_b)∇W_ab cancels pairwise to round-off; the difference form does not
    assert np.all(total <= 1e-13 * magnitude)
    diff = est.gradients["cubic"]["difference"]
    assert np.any(np.abs(np.sum(vol[: pset.n_targets, None] * diff, axis=0)) > 1e-8)


@pytest.mark.parametrize(("kernel", "name"), cover_then_product(
    KERNELS[:2], FIXED_H_GRADIENTS, ids=lambda v: getattr(v, "name", v)))
def test_fused_pass_equals_separate_passes(kernel, name, rng):
    # given a disordered box and a field
    positions, n_targets, volumes, h = _random_box(3, rng)
    values = np.cos(positions @ np.array([1.0, 2.0, 3.0]))
    # when every estimator and Laplacian of two kernels runs in one fused pass, and one
    # estimator of one kernel alone (each a pass of its own)
    fused = evaluate(positions, n_targets, volumes, values, KERNELS[:2], h,
                     laplacians=LAPLACIAN_ESTIMATORS)  # fmt: skip
    alone = evaluate(positions, n_targets, volumes, values, [kernel], h, gradients=(name,))
    # then they agree to round-off of the summation order: 1e-13 of the gradient's scale,
    # as the other pass comparisons here (γ_N ~ 1e-14 for ~100 neighbours, of terms a few
    # times the result)
    want = fused.gradients[kernel.label][name]
    got = alone.gradients[kernel.label][name]
    assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want))


def test_float32_is_selectable_and_close(rng):
    # given a disordered 3D box with random volumes (3D and the cubic: the passes the
    # conditioning tests compile in both precisions, so this test compiles none of its own)
    pset = _disordered_open_box(3)
    positions, n_targets, h = pset.positions, pset.n_targets, pset.geom.h
    volumes = pset.geom.dx**3 * rng.uniform(0.8, 1.2, positions.shape[0])
    values = np.sin(positions[:, 0] * 4)
    # when every fixed-h gradient is evaluated in float64 and in float32
    est64 = evaluate(positions, n_targets, volumes, values, [KERNELS[0]], h)
    est32 = evaluate(positions, n_targets, volumes, values, [KERNELS[0]], h, dtype=np.float32)
    # then float32 is what comes back, within float32's reach of float64
    for name in FIXED_H_GRADIENTS:
        g32 = est32.gradients["cubic"][name]
        assert g32.dtype == np.float32
        g64 = est64.gradients["cubic"][name]
        assert np.max(np.abs(g32 - g64)) < 1e-4 * np.max(np.abs(g64))


def test_unknown_estimator_names_the_allowed_ones():
    with pytest.raises(ValueError, match="allowed: standard, difference"):
        evaluate(np.zeros((2, 3)), 1, np.ones(2), np.ones(2), KERNELS[:1], 1.0,
                 gradients=("bonet",))  # fmt: skip
    with pytest.raises(ValueError, match="allowed: brookshaw, corrected"):
        evaluate(np.zeros((2, 3)), 1, np.ones(2), np.ones(2), KERNELS[:1], 1.0,
                 gradients=(), laplacians=("morris",))  # fmt: skip


def test_sine_product_field_has_the_right_derivatives():
    from sphstudy.core.fields import SineProduct

    # given a product of sines, its gradient and Laplacian against finite differences
    field = SineProduct(np.array([2.0, 3.0, 1.0]), amplitude=1.5, phase=0.3)
    x = np.random.default_rng(2).uniform(0, 1, (5, 3))
    step = 1e-5
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = step
        fd = (field.value(x + e) - field.value(x - e)) / (2 * step)
        assert np.max(np.abs(fd - field.gradient(x)[:, axis])) < 1e-8
    lap = sum((field.value(x + e) - 2 * field.value(x) + field.value(x - e)) / 1e-6
              for e in np.eye(3) * 1e-3)  # fmt: skip
    assert np.max(np.abs(lap - field.laplacian(x))) < 1e-5


@pytest.mark.parametrize("volume", ["nominal", "summation"])
def test_recorded_conservation_residual_is_round_off_only_for_the_symmetric_form(volume):
    from sphstudy.core.fields import PlaneWave
    from sphstudy.particles.case import evaluate_set

    # given a disordered periodic box and every gradient estimator
    geom = size_box(3, 0.8, 0.1, 2.0)
    pset = build_periodic_set(geom, sigma_over_dx=0.2, seed=5)
    result = evaluate_set(pset, [get_kernel("cubic")], PlaneWave(geom.wave_vector),
                          volume=volume)  # fmt: skip
    residual = {k: v["conservation"] for k, v in result["kernels"]["cubic"]["gradient"].items()}
    # then |Σ V_a ĝ_a| / Σ V_a |ĝ_a| vanishes for the "+" form and for no other
    assert residual.pop("symmetric") < 1e-14
    assert min(residual.values()) > 1e-6


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("periodic", [True, False])
def test_basic_sums_pass_equals_the_full_pass(dtype, periodic):
    # given a disordered box (periodic with ghosts, or open with boundary non-targets) and
    # two kernels of different support, per-kernel volumes
    geom = size_box(3, 0.7, 0.1, 3.0)
    pset = (build_periodic_set(geom, 0.3, seed=2) if periodic
            else build_open_set(geom, 0.3, seed=2))  # fmt: skip
    kernels = [get_kernel("cubic"), get_kernel("quintic")]
    n = pset.positions.shape[0]
    rng = np.random.default_rng(0)
    vol = geom.dx**3 * (1 + 0.1 * rng.random((2, n)))
    values = np.sin(pset.positions @ geom.wave_vector) + 0.5
    basic = ("standard", "difference", "symmetric")
    # when the basic estimators come from the pass of the basic sums, and from the pass of
    # every sum (asking for Shepard too routes every estimator through it)
    fast = evaluate(pset.positions, pset.n_targets, vol, values, kernels, geom.h, basic,
                    dtype=dtype)  # fmt: skip
    general = evaluate(pset.positions, pset.n_targets, vol, values, kernels, geom.h,
                       basic + ("shepard",), dtype=dtype)  # fmt: skip
    # then they agree to round-off of the summation order (observed 2e-15 and 1.5e-6 of the
    # gradient scale: ~10 eps of each precision), and so do the neighbour counts
    tol = 1e-13 if dtype == np.float64 else 2e-5
    for k in kernels:
        for name in basic:
            a, b = fast.gradients[k.label][name], general.gradients[k.label][name]
            scale = np.max(np.abs(general.gradients[k.label]["standard"]))
            assert np.max(np.abs(a - b)) <= tol * scale, (k.label, name)
    assert np.array_equal(fast.neighbour_count, general.neighbour_count)


@pytest.mark.parametrize("varied", [False, True])
def test_coincident_particles_add_no_gradient_and_break_no_pass(varied):
    # given a disordered open set in which two targets sit at exactly one point, and a
    # non-target exactly on a third (what a paired glass leaves: nearest distance 0)
    geom = size_box(3, 0.7, 0.1, 2.0)
    pset = build_open_set(geom, 0.3, seed=4)
    positions = pset.positions.copy()
    positions[1] = positions[0]
    positions[-1] = positions[2]
    n = positions.shape[0]
    kernel = get_kernel("cubic")
    rng = np.random.default_rng(3)
    volumes = geom.dx**3 * (1 + 0.1 * rng.random(n))
    values = np.sin(positions @ geom.wave_vector) + 0.5
    h = geom.h * (1 - 0.1 * rng.random(n)) if varied else geom.h
    ref_h = ("gather", h) if varied else h
    # when the pair-symmetric pass (basic estimators) and the general pass evaluate it
    basic = ("standard", "difference", "symmetric")
    fast = evaluate(positions, pset.n_targets, volumes[None], values, [kernel], h, basic)
    general = evaluate(positions, pset.n_targets, volumes[None], values, [kernel], h,
                       basic + ("corrected",))  # fmt: skip
    # then every estimate is finite and the reference's, in which ∇W(0) = 0
    for name in basic:
        expected = reference_gradient(name, positions, pset.n_targets, volumes, values, kernel,
                                      ref_h)  # fmt: skip
        scale = np.max(np.abs(expected))
        for est in (fast, general):
            got = est.gradients["cubic"][name]
            assert np.all(np.isfinite(got))
            assert np.max(np.abs(got - expected)) <= 1e-12 * scale, name


ALL_KERNELS = ["cubic", "quintic", "wendland_c2", "wendland_c4", "wendland_c6", "gaussian",
               "poly5"]  # fmt: skip


@pytest.mark.parametrize(("name", "dim", "dtype"), cover_then_product(
    ALL_KERNELS, [1, 2, 3], [np.float64, np.float32],
    ids=lambda v: v.__name__ if isinstance(v, type) else str(v)))
def test_specialised_constant_h_pass_matches_the_numpy_reference(name, dim, dtype, rng):
    # given a disordered open box with random volumes and a smooth random field
    positions, n_targets, volumes, h = _random_box(dim, rng)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions @ np.ones(dim))
    kernel = get_kernel(name)
    basic = ("standard", "difference", "symmetric")
    # when the basic gradients alone are asked for at one h: the pass generated for this
    # kernel, dimension and dtype (sphstudy.core.passes)
    est = evaluate(positions, n_targets, volumes, values, [kernel], h, basic, dtype=dtype)
    # then each matches its independent reference to round-off of the working precision
    tol = 1e-13 if dtype == np.float64 else 3e-5
    for estimator in basic:
        want = reference_gradient(estimator, positions, n_targets, volumes, values, kernel, h)
        got = est.gradients[kernel.label][estimator]
        assert got.dtype == dtype
        assert np.max(np.abs(got - want)) <= tol * np.max(np.abs(want)), estimator
    # and every target counts exactly the particles within its support (self included)
    r2 = np.sum((positions[:n_targets, None, :] - positions[None, :, :]) ** 2, axis=2)
    assert np.array_equal(est.neighbour_count, np.sum(r2 < (kernel.kappa * h) ** 2, axis=1))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sphere_clipped_rows_miss_no_pair_at_the_edge_of_the_support(dtype):
    # given targets on cell corners, faces and edges of the cell list, each with neighbours
    # at r = R(1 − 1e-4) (inside) and R(1 + 1e-4) (outside) in many directions, axes and
    # diagonals included (R = κh, the cells of side R/2 start at the lowest particle)
    rng = np.random.default_rng(5)
    h, kappa = 0.1, 2.0
    radius = kappa * h
    directions = np.concatenate([np.eye(3), -np.eye(3), rng.standard_normal((120, 3)),
                                 np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    centres = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0], [0.1, 0.1, 0.1],
                        [0.05, 0.1, 0.2]]) + 1.0  # fmt: skip
    shells = [centres[i] + radius * f * directions for i in range(len(centres))
              for f in (1 - 1e-4, 1 + 1e-4)]  # fmt: skip
    positions = np.concatenate([centres, *shells]).astype(dtype)
    n = positions.shape[0]
    # when the standard gradient of the centres is evaluated at one h
    est = evaluate(positions, len(centres), np.ones(n), np.ones(n), [get_kernel("cubic")], h,
                   ("standard",), dtype=dtype)  # fmt: skip
    # then each centre counts itself and exactly its inner shell (and the other centres
    # within R): no row was clipped short, none too long
    x = positions.astype(float)
    r2 = np.sum((x[: len(centres), None, :] - x[None, :, :]) ** 2, axis=2)
    assert np.array_equal(est.neighbour_count, np.sum(r2 < radius**2, axis=1))
    assert np.all(est.neighbour_count >= 1 + len(directions))


def _general_pass(positions, n_targets, volumes, values, kernels, h, gradients, laplacians):
    """The estimates of the general (run-time tables) pass at one h, which evaluate() no
    longer takes there: the same inputs, cells and finishing, the general pass's loops."""
    from sphstudy.core.contract import finishing_offsets, layout, need_flags
    from sphstudy.core.estimators import CONDITIONED, GRADIENTS, LAPLACIANS
    from sphstudy.core.general import all_slots, general_pass
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.core.operators import GRADIENT_ESTIMATORS, condition_limit
    from sphstudy.core.tables import FORM_CODES, stack_tables

    n, dim = positions.shape
    nk = len(kernels)
    cells = build_cell_list(positions, max(k.kappa for k in kernels) * h)
    order = cells.order
    rank = np.empty_like(order)
    rank[order] = np.arange(n)
    targets = np.sort(rank[:n_targets])
    flags = need_flags([GRADIENTS[e] for e in gradients] + [LAPLACIANS[e] for e in laplacians])
    offsets, n_row = layout(dim, flags)
    out_grad = np.zeros((nk, len(GRADIENT_ESTIMATORS), n_targets, dim))
    out_lap = np.zeros((nk, len(LAPLACIAN_ESTIMATORS), n_targets))
    out_flag = np.zeros((nk, n_targets), dtype=np.int64)
    out_density = np.zeros((nk, n_targets))
    out_cond = np.full((nk, len(CONDITIONED), n_targets), np.nan)
    out_count = np.zeros(n_targets, dtype=np.int64)
    vol = np.ascontiguousarray(np.broadcast_to(volumes, (nk, n))[:, order])
    general_pass()(np.ascontiguousarray(positions[order]), vol,
                   np.ascontiguousarray(values[order]), targets, cells.origin,
                   float(cells.cell_size), cells.shape, cells.start, cells.reach, np.full(n, h),
                   FORM_CODES["gather"], np.zeros((n_targets, dim)),
                   *stack_tables(kernels, dim, np.float64), flags,
                   np.array([offsets.get(e.name, -1) for _, e in all_slots()]), n_row,
                   finishing_offsets(dim, flags), offsets.get("S0", -1),
                   condition_limit(np.float64), out_grad, out_lap, out_flag, out_cond,
                   out_density, out_count)  # fmt: skip
    back = np.empty(n_targets, dtype=np.int64)
    back[order[targets]] = np.arange(n_targets)  # sorted slot of each original target
    return out_grad[:, :, back], out_lap[:, :, back], out_flag[:, back], out_cond[:, :, back]


KERNEL_SETS = [("cubic",), ("cubic", "wendland_c4"), ("cubic", "quintic"), ("gaussian",),
               ("cubic", "wendland_c2", "wendland_c4", "wendland_c6")]  # fmt: skip
ESTIMATOR_SETS = [(("shepard",), ()), (("standard", "corrected"), ()),
                  (FIXED_H_GRADIENTS, ()), (("difference",), LAPLACIAN_ESTIMATORS)]  # fmt: skip


# every kernel set in 3D, and two supports in 1D and 2D (each case is a compiled pass)
DIM_KERNELS = [(3, names) for names in KERNEL_SETS] + [(1, ("cubic", "quintic")),
                                                       (2, ("cubic", "quintic"))]  # fmt: skip


def _pass_id(value):
    if isinstance(value[0], int):  # (dim, kernel names)
        return f"{value[0]}-" + "+".join(value[1])
    return "+".join(value[0] + value[1])  # (gradients, laplacians)


@pytest.mark.parametrize(("dim_names", "estimators"),
                         cover_then_product(DIM_KERNELS, ESTIMATOR_SETS, ids=_pass_id))
def test_specialised_general_pass_equals_the_run_time_table_pass(dim_names, estimators, rng):
    dim, names = dim_names
    # given a disordered open box, random volumes, a smooth field, kernels as the campaigns
    # combine them (one support or two) and estimator sets as they ask for them
    positions, n_targets, volumes, h = _random_box(dim, rng)
    values = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions @ np.ones(dim))
    kernels = [get_kernel(n) for n in names]
    gradients, laplacians = estimators
    # when evaluate() runs the pass generated for them, and the general pass runs as before
    est = evaluate(positions, n_targets, volumes, values, kernels, h, gradients, laplacians)
    grad, lap, flag, cond = _general_pass(positions, n_targets, volumes, values, kernels, h,
                                          gradients, laplacians)  # fmt: skip
    # then every estimate agrees to round-off of the summation order, and so do the
    # fallback flags and condition numbers
    from sphstudy.core.estimators import CONDITIONED
    from sphstudy.core.operators import GRADIENT_ESTIMATORS

    for k, kernel in enumerate(kernels):
        for name in gradients:
            want = grad[k, GRADIENT_ESTIMATORS.index(name)]
            got = est.gradients[kernel.label][name]
            assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)), (name, kernel)
        for name in laplacians:
            want = lap[k, LAPLACIAN_ESTIMATORS.index(name)]
            got = est.laplacians[kernel.label][name]
            scale = _laplacian_term_scale(positions, n_targets, volumes, values, kernel, h)
            bound = 1e-13 * scale
            if name == "corrected":
                # its Hessian system's Schur complement cancels (Wendland C6 in 1D: either
                # pass is 2.5e-12 of the term scale from the dense reference), so the
                # specialised pass is held to the general one's own distance from that
                # independent evaluation (which the specialised one cannot widen)
                ref = reference_laplacian(name, positions, n_targets, volumes, values, kernel, h)
                bound = bound + 4 * np.max(np.abs(want - ref))
            assert np.all(np.abs(got - want) <= bound), (name, kernel)
        assert np.array_equal(est.fallback_flags[kernel.label], flag[k])
        for c, name in enumerate(CONDITIONED):
            if name in est.condition[kernel.label]:
                np.testing.assert_allclose(est.condition[kernel.label][name], cond[k, c],
                                           rtol=1e-10)  # fmt: skip
