"""The graded scene: a periodic lattice whose spacing follows Δx₀(1 + a sin 2πx/L).

Pinned by the mathematics of its map (the spacing law, periodicity, a bijection of
the box), by the lattice (at a = 0 it is the lattice scene bit for bit), by
quadrature (the cell volumes of the lattice add up to the box, spectrally), and by
the decomposition (1 and 3 ranks build the same particles and the same estimates).

Run as ``mpiexec -n N python -m tests.test_graded SPEC OUT.npz`` it is also the
driver of the rank test: it dumps every owned particle's position, h, nominal
volume and estimates by global id (``tests.scene_driver`` evaluates every gradient
estimator, and ``standard_gradh`` needs an adaptive h, which this scene's own h is
not).
"""

import math
import sys

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.campaign.runner import _group_cases
from sphstudy.campaign.spec import SpecError, parse_spec
from sphstudy.core.fields import PlaneWave
from sphstudy.core.lattice import gaussian_displacements, lattice_positions
from sphstudy.parallel.domain import Domain
from sphstudy.particles.case import evaluate_set
from sphstudy.scenes import scene_of
from sphstudy.scenes.graded import graded_jacobian, graded_map
from tests.scene_driver import launch

# every gradient but standard_gradh, which needs the Ω and ∇h of an adaptive h
ESTIMATORS = ("standard", "difference", "symmetric", "shepard", "corrected", "rk1")


def _spec(grid, graded_axes=(0,), dim=3, campaign=""):
    """A spec; ``graded_axes=None`` for one with no graded scene (no [scene.graded] table)."""
    axes = ", ".join(str(i) for i in graded_axes or ())
    table = "" if graded_axes is None else f"[scene.graded]\ngraded_axes = [{axes}]\n"
    return (f'[campaign]\nname = "g"\ndim = {dim}\ndirection = [1{", 0" * (dim - 1)}]\n'
            f'{campaign}\n[grid]\nkernel = ["cubic", "wendland_c4"]\n{grid}\n{table}')


def _graded(grading, sigma=0.0, h_over_lambda=0.25, seed=3, **kw):
    return _spec(f'scene = ["graded"]\ndx_over_h = [1.0]\nh_over_lambda = [{h_over_lambda}]\n'
                 f"sigma_over_dx = [{sigma}]\nseed = [{seed}]\ngrading = [{grading}]", **kw)


def _first_group(text):
    kernels, geom, cases = _group_cases(list(parse_spec(text).cases))[0]
    return kernels, geom, scene_of(cases[0].params)


def _build(text, comm=MPI.COMM_SELF):
    kernels, geom, scene = _first_group(text)
    return kernels, geom, scene.build(geom, Domain.for_box(comm, geom), np.float64)


def _by_gid(pset, values):
    """Owned entries of ``values`` in gid order."""
    return np.asarray(values)[: pset.n_owned][np.argsort(pset.gids[: pset.n_owned])]


# ------------------------------------------------------------------ the map
@pytest.mark.parametrize("a", [0.1, 0.5, 0.95])
def test_the_map_spaces_neighbours_by_the_grading_law(a):
    # given the map of a box of length L and a fine set of lattice coordinates over 3 periods
    length = 2.0
    s, k = math.sqrt(1 - a * a), 2 * math.pi / length
    xi = np.linspace(-1.3 * length, 1.7 * length, 6001)
    # when it is differentiated by central differences
    step = 1e-5 * length
    slope = (graded_map(xi + step, a, length) - graded_map(xi - step, a, length)) / (2 * step)
    x = graded_map(xi, a, length)
    # then dφ/dξ = (1 + a sin kφ)/s (to the O(step²) of the difference), which is also
    # s/(1 − a sin(kξ − β)), sin β = a, as a function of ξ
    law = (1 + a * np.sin(k * x)) / s
    np.testing.assert_allclose(slope, law, rtol=1e-7)
    np.testing.assert_allclose(graded_jacobian(x, a, length), law, rtol=1e-15)
    np.testing.assert_allclose(s / (1 - a * np.sin(k * xi - math.asin(a))), law, rtol=1e-13)
    # so neighbours Δξ = L/n apart sit Δx₀(1 + a sin kx) apart, Δx₀ = L/(n s): n per L,
    # from Δx₀(1 − a) to Δx₀(1 + a)
    n = 40
    spacing = graded_jacobian(x, a, length) * length / n
    dx0 = length / (n * s)
    assert spacing.min() >= dx0 * (1 - a) * (1 - 1e-12)
    assert spacing.max() <= dx0 * (1 + a) * (1 + 1e-12)


@pytest.mark.parametrize("a", [0.3, 0.95])
def test_the_map_is_monotone_periodic_and_maps_the_box_onto_itself(a):
    # given the map of a box of length L
    length = 1.7
    xi = np.linspace(-length, 2 * length, 30001)
    x = graded_map(xi, a, length)
    # then it is strictly increasing and moves one period by one period (to the rounding of
    # ξ + L, stretched by the map's largest slope (1 + a)/s)
    assert np.all(np.diff(x) > 0)
    roundoff = 4 * np.finfo(float).eps * 3 * length * (1 + a) / math.sqrt(1 - a * a)
    np.testing.assert_allclose(graded_map(xi + length, a, length), x + length, rtol=0,
                               atol=roundoff)  # fmt: skip
    # and it fixes the half-box points ±L/2 (where the branch of tan is joined)
    np.testing.assert_allclose(graded_map([-length / 2, length / 2], a, length),
                               [-length / 2, length / 2], rtol=1e-15)  # fmt: skip
    # and, wrapped, it maps [0, L) onto [0, L): every image inside, no gap (the wrap's
    # included) wider than the grid's spacing stretched by at most (1 + a)/s
    grid = np.linspace(0, length, 20000, endpoint=False)
    image = np.sort(np.mod(graded_map(grid, a, length), length))
    assert image.min() >= 0 and image.max() < length
    gaps = np.diff(np.concatenate([image, [image[0] + length]]))
    assert gaps.max() <= (grid[1] - grid[0]) * (1 + a) / math.sqrt(1 - a * a) * (1 + 1e-9)


# ------------------------------------------------------------------ the particle set
def test_a_zero_grading_is_the_lattice_scene_bit_for_bit():
    # given the graded scene at a = 0 along every axis, and the lattice scene, jittered alike
    common = "dx_over_h = [1.0]\nh_over_lambda = [0.25]\nsigma_over_dx = [0.2]\nseed = [5]"
    kernels, geom, graded = _build(_spec(f'scene = ["graded"]\n{common}\ngrading = [0.0]',
                                         graded_axes=(0, 1, 2)))  # fmt: skip
    _, lgeom, lattice = _build(_spec(f'scene = ["lattice"]\n{common}', graded_axes=None))
    assert scene_of({"scene": "graded", "grading": 0.0, "sigma_over_dx": 0.0}).exact_lattice()
    # then the particles are the lattice's, to the last bit, with its scalar h and Δx^d
    assert geom.h == lgeom.h and geom.h_max == geom.h_min == geom.h
    assert np.array_equal(_by_gid(graded, graded.positions), _by_gid(lattice, lattice.positions))
    assert graded.h == lattice.h and graded.nominal_volume == lattice.nominal_volume
    # and so is every estimate, particle by particle, and every norm
    wave = PlaneWave(lgeom.wave_vector)
    assert np.array_equal(geom.wave_vector, lgeom.wave_vector)
    a = evaluate_set(graded, kernels, wave, ESTIMATORS)
    b = evaluate_set(lattice, kernels, wave, ESTIMATORS)
    for kernel in kernels:
        for name in ESTIMATORS:
            assert np.array_equal(_by_gid(graded, a["estimates"].gradients[kernel.label][name]),
                                  _by_gid(lattice, b["estimates"].gradients[kernel.label][name]))
            norms_a = a["kernels"][kernel.label]["gradient"][name]
            norms_b = b["kernels"][kernel.label]["gradient"][name]
            assert norms_a.keys() == norms_b.keys()
            for key, value in norms_a.items():
                assert np.array_equal(value, norms_b[key], equal_nan=True), (name, key)


def test_h_and_the_volume_follow_the_local_spacing():
    # given a jittered box graded along x and z
    a = 0.5
    kernels, geom, pset = _build(_graded(a, sigma=0.1, graded_axes=(0, 2)))
    owned = pset.positions[: pset.n_owned]
    k, s = 2 * math.pi / geom.box_length, math.sqrt(1 - a * a)
    # then every lattice particle is there once
    assert pset.n_owned == geom.n**3 and np.unique(pset.gids[: pset.n_owned]).size == geom.n**3
    # and its cell volume is Δx̄³ times the map's stretch along x and z, h = η V^(1/3)
    stretch = (1 + a * np.sin(k * owned[:, 0])) * (1 + a * np.sin(k * owned[:, 2])) / s**2
    volume = pset.nominal_volume[: pset.n_owned]
    np.testing.assert_allclose(volume, geom.dx**3 * stretch, rtol=1e-14)
    np.testing.assert_allclose(pset.h[: pset.n_owned], volume ** (1 / 3) / geom.dx_over_h,
                               rtol=1e-14)  # fmt: skip
    # within the geometry's exact extremes, which the lattice nearly reaches
    h = pset.h[: pset.n_owned]
    assert geom.h_min <= h.min() and h.max() <= geom.h_max
    assert h.max() > 0.99 * geom.h_max and h.min() < 1.01 * geom.h_min
    # and every ghost carries its owner's h and volume
    owner = dict(zip(pset.gids[: pset.n_owned].tolist(), range(pset.n_owned), strict=True))
    source = np.array([owner[g] for g in pset.gids.tolist()])
    assert np.array_equal(pset.h, pset.h[source])
    assert np.array_equal(pset.nominal_volume, pset.nominal_volume[source])
    # so the halo reaches every particle's support: the neighbours of a brute-force
    # minimum-image search at each target's own h
    sep = owned[:, None, :] - owned[None, :, :]
    sep -= geom.box_length * np.round(sep / geom.box_length)
    brute = np.sum(np.sum(sep**2, axis=2) < (2.0 * h[:, None]) ** 2, axis=1)
    from sphstudy.core.operators import evaluate

    est = evaluate(pset.positions, pset.n_targets, pset.nominal_volume,
                   np.zeros(pset.positions.shape[0]), kernels[:1], pset.h, ("standard",))
    np.testing.assert_array_equal(est.neighbour_count, brute)


def test_the_cell_volumes_add_up_to_the_box_spectrally():
    # given unjittered boxes graded along both axes of the plane, 8 and 25 planes per side
    a = 0.5
    s, beta = math.sqrt(1 - a * a), math.asin(a)
    r = (1 - s) / a  # the Jacobian s/(1 − a cos ψ) = 1 + 2 Σ r^m cos mψ
    for h_over_lambda in (0.25, 0.04):
        kernels, geom, pset = _build(_graded(a, h_over_lambda=h_over_lambda, dim=2,
                                             graded_axes=(0, 1)))  # fmt: skip
        n = geom.n
        # when the owned particles' volumes are summed
        total = float(np.sum(pset.nominal_volume[: pset.n_owned]))
        # then the sum is the midpoint rule of the periodic Jacobian: it aliases only the
        # modes m = n, 2n, …, so per axis 1 + 2 Re z/(1 − z), z = r^n exp(i n ψ₀)
        z = r**n * np.exp(1j * n * (math.pi / n - beta - math.pi / 2))
        per_axis = 1 + 2 * (z / (1 - z)).real
        assert total / geom.box_length**2 == pytest.approx(per_axis**2, rel=1e-14, abs=0)
        assert abs(per_axis - 1) <= 2 * r**n / (1 - r**n)
    # and with 25 planes the box is filled to round-off
    assert n == 25 and abs(total / geom.box_length**2 - 1) <= 1e-12


def test_the_jitter_is_relative_to_the_local_spacing():
    # given a box graded along x, jittered by a tiny σ/Δx
    a, sigma = 0.8, 1e-4
    kernels, geom, pset = _build(_graded(a, sigma=sigma))
    gids = np.sort(pset.gids[: pset.n_owned])
    x = _by_gid(pset, pset.positions)[:, 0]
    # when each particle's offset from its unjittered place is compared with the lattice's
    site = np.mod(graded_map(lattice_positions(geom, gids)[:, 0], a, geom.box_length),
                  geom.box_length)  # fmt: skip
    offset = np.mod(x - site + geom.box_length / 2, geom.box_length) - geom.box_length / 2
    jitter = sigma * geom.dx * gaussian_displacements(gids, 3, 3)[:, 0]
    # then it is the lattice's jitter stretched by the local spacing over Δx̄ (to O(σ²))
    np.testing.assert_allclose(offset, graded_jacobian(site, a, geom.box_length) * jitter,
                               rtol=0, atol=1e-3 * np.abs(jitter).max())  # fmt: skip


def test_the_geometry_records_the_grading_and_keeps_the_mean_h():
    # given a box graded along y in 3D
    a = 0.6
    kernels, geom, scene = _first_group(_graded(a, graded_axes=(1,)))
    s = math.sqrt(1 - a * a)
    # then h, Δx and h/λ are the mean spacing's, as on the lattice, and the extremes exact
    assert geom.h == geom.dx / geom.dx_over_h == geom.h_over_lambda
    assert geom.dx0 == pytest.approx(geom.box_length / (geom.n * s), rel=1e-15)
    assert geom.h_max == pytest.approx(geom.h * ((1 + a) / s) ** (1 / 3), rel=1e-15)
    assert geom.h_min == pytest.approx(geom.h * ((1 - a) / s) ** (1 / 3), rel=1e-15)
    record = geom.as_dict()
    assert record["grading"] == a and record["graded_axes"] == [1]
    assert {"dx0", "h_min", "h_max", "n", "box_length", "wavelengths"} <= set(record)
    # and the cost model's halo is the widest support's
    ghost = 2 * 2.0 * geom.h_max
    assert scene.halo_fraction(geom, 2.0) == pytest.approx(((geom.box_length + ghost)
                                                            / geom.box_length) ** 3)  # fmt: skip
    # and the grading and its axes are part of what makes the set
    _, other_geom, other = _first_group(_graded(a, graded_axes=(0,)))
    assert scene.identity(geom) != other.identity(other_geom)
    assert not scene.exact_lattice() and not scene.sampling


# ------------------------------------------------------------------ the spec
def test_a_case_that_cannot_be_graded_is_refused_naming_the_key():
    with pytest.raises(SpecError, match=r"grid\.grading\[0\] = 0\.99 is not allowed"):
        parse_spec(_graded(0.99))
    with pytest.raises(SpecError, match=r"scene\.graded\.graded_axes = \[5\].*beyond dim = 3"):
        parse_spec(_graded(0.5, graded_axes=(5,)))
    for axes in ((0, 0), ()):
        with pytest.raises(SpecError, match=r"scene\.graded\.graded_axes = .*distinct axis"):
            parse_spec(_graded(0.5, graded_axes=axes))
    with pytest.raises(SpecError, match="targets.*not available on scene graded"):
        parse_spec(_graded(0.5, campaign="targets = 10"))
    # a support κ h_max of half the box is refused with the largest grading the box allows:
    # ((1 + a)/s)^(3/3) < L/(2κh) = 2 gives a < 0.6
    parse_spec(_graded(0.59, graded_axes=(0, 1, 2)))
    with pytest.raises(SpecError, match=r"grading = 0\.61 .*halo would wrap.*grading < 0\.6000"):
        parse_spec(_graded(0.61, graded_axes=(0, 1, 2)))


# ------------------------------------------------------------------ ranks
def _run_driver(spec_text, n_ranks, tmp_path):
    # this module is its own driver: it dumps positions and volumes too
    return launch(spec_text, n_ranks, tmp_path, module="tests.test_graded")


@pytest.mark.mpi
def test_one_and_three_ranks_build_the_same_particles_and_estimates(tmp_path):
    # given a jittered box graded along x and y (the map moves particles across slabs)
    text = _graded(0.5, sigma=0.1, graded_axes=(0, 1))
    # when it runs on one rank and decomposed over three
    one, three = _run_driver(text, 1, tmp_path), _run_driver(text, 3, tmp_path)
    a, b = np.argsort(one["gids"]), np.argsort(three["gids"])
    # then the same particles sit at the same places with the same h and volume
    assert np.array_equal(one["gids"][a], three["gids"][b])
    length = float(one["box_length"])
    np.testing.assert_allclose(three["positions"][b], one["positions"][a], rtol=0,
                               atol=4 * np.finfo(float).eps * length)  # fmt: skip
    for key in ("h", "nominal_volume"):
        np.testing.assert_allclose(three[key][b], one[key][a], rtol=4 * np.finfo(float).eps)
    # and every estimate, matched by global id, agrees to 1e-12, as do the norms
    for key in one.files:
        if key.startswith(("gradient/", "laplacian/")):
            want, got = one[key][a], three[key][b]
            assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), key
        elif key.startswith("l2/"):
            assert math.isclose(float(one[key]), float(three[key]), rel_tol=1e-12), key


def _driver_main(spec_path, out_path):
    """Build the spec's first group on every rank of the world; rank 0 dumps all particles."""
    from sphstudy.campaign.spec import load_spec

    comm = MPI.COMM_WORLD
    kernels, geom, cases = _group_cases(list(load_spec(spec_path).cases))[0]
    domain = Domain.for_box(comm, geom)
    pset = scene_of(cases[0].params).build(geom, domain, np.float64)
    result = evaluate_set(pset, kernels, PlaneWave(geom.wave_vector), ESTIMATORS,
                          ("brookshaw", "corrected"), cases[0].params["volume"])  # fmt: skip
    owned = slice(0, pset.n_owned)
    local = {"gids": pset.gids[owned], "positions": pset.positions[owned],
             "h": np.broadcast_to(pset.h, pset.gids.shape)[owned],
             "nominal_volume": np.broadcast_to(pset.nominal_volume, pset.gids.shape)[owned]}
    est = result["estimates"]
    for label in est.gradients:
        local |= {f"gradient/{label}/{name}": g for name, g in est.gradients[label].items()}
        local |= {f"laplacian/{label}/{name}": v for name, v in est.laplacians[label].items()}
    parts = comm.gather(local, root=0)
    if comm.Get_rank() == 0:
        merged = {k: np.concatenate([p[k] for p in parts]) for k in local}
        l2 = {f"l2/{label}/{name}": v["l2"] for label, res in result["kernels"].items()
              for name, v in res["gradient"].items()}  # fmt: skip
        np.savez(out_path, box_length=geom.box_length, **merged, **l2)
    domain.free()


if __name__ == "__main__":
    _driver_main(*sys.argv[1:3])
