"""Box sizing, counter-based disorder, volumes and the open-box mask."""

import math

import numpy as np
import pytest

from sphstudy.core.lattice import (
    gaussian_displacements,
    interior_mask,
    lattice_positions,
    philox4x32,
    size_box,
)

# Random123 known-answer vectors for Philox4x32-10: counter (4), key (2) -> output (4)
PHILOX_KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    (
        (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344),
        (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1),
    ),
]


@pytest.mark.parametrize(("counter", "key", "expected"), PHILOX_KAT)
def test_philox_matches_known_answers(counter, key, expected):
    assert tuple(int(v) for v in philox4x32(*counter, *key)) == expected


def test_displacements_are_standard_normal():
    # given a million draws
    xi = gaussian_displacements(np.arange(350_000), 3, seed=7).ravel()
    # then mean, variance and kurtosis are those of N(0, 1) within sampling error
    n = xi.size
    assert abs(xi.mean()) < 5 / math.sqrt(n)
    assert abs(xi.var() - 1) < 5 * math.sqrt(2 / n)
    assert abs(np.mean(xi**4) - 3) < 5 * math.sqrt(96 / n)
    # and the coordinates of one particle are uncorrelated
    xyz = gaussian_displacements(np.arange(200_000), 3, seed=7)
    corr = np.corrcoef(xyz.T)
    assert np.max(np.abs(corr - np.eye(3))) < 5 / math.sqrt(200_000)


def test_displacement_depends_only_on_seed_and_gid():
    # given the same particles asked for in another order and in pieces
    gids = np.arange(1000)
    whole = gaussian_displacements(gids, 3, seed=3)
    perm = np.random.default_rng(0).permutation(gids)
    parts = np.concatenate([gaussian_displacements(p, 3, seed=3) for p in np.array_split(perm, 7)])
    # then each particle gets exactly the same displacement
    np.testing.assert_array_equal(parts, whole[perm])
    # and another seed gives other displacements
    assert not np.allclose(gaussian_displacements(gids, 3, seed=4), whole)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize(("dx_over_h", "h_over_lambda"), [(0.5, 0.05), (0.7, 0.013), (1.3, 0.3)])
def test_box_sizing_rules(dim, dx_over_h, h_over_lambda):
    kappa = 2.0
    geom = size_box(dim, dx_over_h, h_over_lambda, kappa)
    # Δx/h exactly as asked
    assert geom.dx / geom.h == pytest.approx(dx_over_h, rel=1e-15)
    # L an integer number of wavelengths (λ = 1) and the support fits
    assert geom.box_length == pytest.approx(geom.wavelengths)
    assert kappa * geom.h < geom.box_length / 2
    # realised h/λ as close as the integer n allows
    assert geom.h == pytest.approx(geom.box_length / (geom.n * dx_over_h))
    for other in (geom.n - 1, geom.n + 1):
        if other > 0:
            realised = geom.box_length / (other * dx_over_h)
            assert abs(realised - h_over_lambda) >= abs(geom.h_over_lambda - h_over_lambda)


def test_box_grows_whole_wavelengths_until_support_fits():
    # given h/λ = 0.3 and κ = 2: κh = 0.6 > λ/2, so one wavelength is too small
    geom = size_box(3, 1.0, 0.3, 2.0)
    assert geom.wavelengths >= 2 and 2.0 * geom.h < geom.box_length / 2


def test_wave_vector_is_periodic_on_the_box():
    geom = size_box(3, 0.5, 0.05, 2.0, direction=(1, 1, 0))
    k = geom.wave_vector
    assert np.linalg.norm(k) == pytest.approx(2 * math.pi)
    assert np.allclose(np.mod(k * geom.box_length / (2 * math.pi) + 1e-9, 1.0), 1e-9)


def test_positions_are_in_the_box_and_undisturbed_at_zero_sigma():
    geom = size_box(2, 0.5, 0.05, 2.0)
    gids = np.arange(geom.n_particles)
    lattice = lattice_positions(geom, gids)
    assert np.allclose(np.sort(np.unique(lattice[:, 0])), (np.arange(geom.n) + 0.5) * geom.dx)
    disordered = lattice_positions(geom, gids, sigma_over_dx=1.0, seed=1)
    assert np.all((disordered >= 0) & (disordered < geom.box_length))


def test_a_displacement_a_hair_below_zero_wraps_to_zero_not_to_the_box_length(monkeypatch):
    # given site 0 at Δx/2 displaced by ξ = −½ − 2⁻⁵³ at σ/Δx = 1: x = −3.5e-18, below
    # half an ulp of L = 1, where np.mod(x, L) rounds to L itself
    geom = size_box(2, 0.5, 0.05, 2.0)
    assert geom.box_length == 1.0
    xi = np.zeros((1, 2))
    xi[0, 0] = np.nextafter(-0.5, -1.0)
    monkeypatch.setattr("sphstudy.core.lattice.gaussian_displacements", lambda gids, dim, seed: xi)
    assert np.mod(0.5 * geom.dx + geom.dx * xi[0, 0], geom.box_length) == geom.box_length
    # when the periodic position is wrapped
    position = lattice_positions(geom, np.array([0]), sigma_over_dx=1.0, seed=0)
    # then it lies in [0, L): at 0, the image of the tiny negative coordinate
    assert position[0, 0] == 0.0 and position[0, 1] == 0.5 * geom.dx


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dim": 4}, r"dim must be one of \(1, 2, 3\)"),
        ({"dx_over_h": -0.5}, r"dx_over_h must be a number in \(0, 4\]"),
        ({"h_over_lambda": 0.0}, r"h_over_lambda must be a number in \(0, 1\]"),
        ({"h_over_lambda": 1e-4}, "exceeds the memory budget max_particles"),
        ({"direction": (0, 0, 0)}, "direction must be 3 integers"),
    ],
)
def test_bad_box_parameters_name_themselves(kwargs, message):
    args = {"dim": 3, "dx_over_h": 0.5, "h_over_lambda": 0.05, "kappa": 2.0, **kwargs}
    with pytest.raises(ValueError, match=message):
        size_box(**args)


def test_negative_sigma_is_refused():
    geom = size_box(1, 0.5, 0.05, 2.0)
    with pytest.raises(ValueError, match=r"sigma_over_dx must be a number in \[0, 2\]"):
        lattice_positions(geom, np.arange(4), sigma_over_dx=-0.1)


def test_interior_mask_keeps_whole_supports_only():
    pos = np.array([[0.1, 0.5], [0.5, 0.5], [0.5, 0.95]])
    assert interior_mask(pos, 0.0, 1.0, 0.2).tolist() == [False, True, False]


# Issue 20: the (seed, gid, axis) → Philox counter and key mapping decides every disordered
# particle set sphstudy has written; these are its displacements as of 2026-12-15 (3D),
# seeds and gids on both sides of 2³² (the high words of the counter and the key).
GOLDEN_DISPLACEMENTS = [
    (0, 0, [-0.12151796233958032, -1.3500326583619138, 1.0711732613570553]),
    (0, 1, [-0.0818742106090954, -0.22270905091535637, -0.6843032843286478]),
    (0, 12345, [2.0692302997200356, -0.8211986892849843, -0.08458688365767907]),
    (7, 2**31 + 5, [-1.4133992816803354, 0.6025668243332449, 0.1993501995855104]),
    (2**32 + 3, 0, [-1.4630088604904201, -0.17954356520326645, -1.4956360065963303]),
    (2**32 + 3, 99, [0.002977209640054709, -0.9992501615344817, 0.8826433735002257]),
    (2**62 + 11, 2**40 + 1, [0.06788411041042461, -0.0376610717604506, -2.017248744698577]),
]


@pytest.mark.parametrize("seed,gid,expected", GOLDEN_DISPLACEMENTS)
def test_the_disorder_of_every_published_result_is_pinned(seed, gid, expected):
    # given a (seed, gid)
    got = gaussian_displacements(np.array([gid], dtype=np.int64), 3, seed)[0]
    # then its displacement is the one every earlier result used.  The counter/key layout
    # and the 53-bit uniforms are integer arithmetic and IEEE-exact, so a refactor of them
    # moves every value by O(1); Box–Muller then calls libm's log, cos and sin, each within
    # 1 ulp on glibc (whose variant is picked for the CPU), and a sqrt and two products,
    # each correctly rounded: |ξ − ξ₀| ≤ 8u·√(−2 log u₁) with u = 2⁻⁵³, and u₁ ≥ 2⁻⁵⁴
    # bounds the radius by √(108 ln 2) = 8.65
    radius = math.sqrt(-2.0 * math.log(2.0**-54))
    assert np.max(np.abs(got - np.array(expected))) <= 8 * 2.0**-53 * radius
    # and on one machine (one libm) it is the same bits, run after run
    again = gaussian_displacements(np.array([gid], dtype=np.int64), 3, seed)[0]
    assert again.tobytes() == got.tobytes()


@pytest.mark.parametrize("reach", [0, 2])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_neighbourhood_sites_are_the_union_of_the_targets_cubes_targets_first(dim, reach):
    # given a few targets of a small box, two of them neighbours, one on the boundary
    from sphstudy.core.lattice import neighbourhood_sites

    geom = size_box(dim, 1.0, 0.25, 2.0)
    n = geom.n
    targets = np.array([0, 1, n**dim - 1])
    # when their neighbourhood sites within ``reach`` per axis are listed
    sites = neighbourhood_sites(geom, targets, reach)
    # then the first rows are the targets' own sites (axis 0 the fastest digit), in order
    own = np.stack([(targets // n**i) % n for i in range(dim)], axis=1)
    np.testing.assert_array_equal(sites[: len(targets)], own)
    # and the rows are the union of the (2·reach + 1)^d cubes around them, each site once,
    # unwrapped (−reach .. n − 1 + reach), by brute force
    cube = np.stack(np.meshgrid(*([np.arange(-reach, reach + 1)] * dim), indexing="ij"),
                    -1).reshape(-1, dim)  # fmt: skip
    expected = {tuple(t + o) for t in own for o in cube}
    assert len(sites) == len(expected)
    assert {tuple(s) for s in sites} == expected


def test_site_positions_are_the_lattice_particles_shifted_by_their_periodic_image():
    # given unwrapped sites of a 2-D box, one inside and two beyond its edges
    from sphstudy.core.lattice import site_positions

    geom = size_box(2, 1.0, 0.25, 2.0)
    n, length = geom.n, geom.box_length
    sites = np.array([[1, 2], [-1, 0], [n, n + 1]])
    # when their positions and global ids are taken, without and with disorder
    pos, gids = site_positions(geom, sites)
    moved, same = site_positions(geom, sites, sigma_over_dx=0.3, seed=5)
    # then the ids are those of the wrapped sites (axis 0 fastest) ...
    np.testing.assert_array_equal(gids, [1 + 2 * n, (n - 1) + 0 * n, 0 + 1 * n])
    np.testing.assert_array_equal(same, gids)
    # ... the positions (i + ½)Δx unwrapped, and the disordered ones the periodic
    # lattice's particles of those ids moved by the sites' images
    np.testing.assert_allclose(pos, (sites + 0.5) * geom.dx, rtol=0, atol=1e-15)
    image = np.floor_divide(sites, n) * length
    periodic = lattice_positions(geom, gids, sigma_over_dx=0.3, seed=5, periodic=False)
    np.testing.assert_allclose(moved, periodic + image, rtol=0, atol=1e-12)


def test_nominal_volumes_are_dx_to_the_d():
    # given a 3-D box, each of its particles has the volume Δx³
    from sphstudy.core.lattice import nominal_volumes

    geom = size_box(3, 0.5, 0.1, 2.0)
    np.testing.assert_array_equal(nominal_volumes(geom, 4), np.full(4, geom.dx**3))


def test_a_one_dimensional_displacement_is_the_first_axis_of_the_others():
    # given the counter (gid, axis // 2) and Box–Muller pairs (axes 0 and 1 from block 0)
    gids = np.arange(50, 250)
    one = gaussian_displacements(gids, 1, 17)
    # then the 1-D displacement is axis 0 of the 2-D and 3-D ones, and standard normal
    np.testing.assert_array_equal(one[:, 0], gaussian_displacements(gids, 2, 17)[:, 0])
    np.testing.assert_array_equal(one[:, 0], gaussian_displacements(gids, 3, 17)[:, 0])
    assert abs(one.mean()) < 0.3 and 0.7 < one.std() < 1.3 and one.shape == (200, 1)


@pytest.mark.parametrize("seed", [-1, 2**63])
def test_a_seed_outside_the_64_bit_key_is_refused(seed):
    # given seeds just outside [0, 2**63), the two 32-bit key words of the counter
    assert gaussian_displacements(np.arange(2), 3, 2**63 - 1).shape == (2, 3)
    with pytest.raises(ValueError, match=r"\[0, 2\*\*63\)"):
        gaussian_displacements(np.arange(2), 3, seed)


def test_sampling_every_particle_gives_every_particle_once():
    # given a box and a sample as large as it (repeats are certain, so redraws happen)
    from sphstudy.core.lattice import sample_targets

    geom = size_box(2, 1.0, 0.25, 2.0)
    # then the sample is every global id, sorted
    everything = sample_targets(geom, geom.n_particles, 3)
    np.testing.assert_array_equal(everything, np.arange(geom.n_particles))
