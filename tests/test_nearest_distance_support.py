"""The nearest-neighbour distance (sphstudy.core.operators.nearest_distances) is searched within
the largest support only: a particle with no other within κh has none (inf), as the
disorder walk documents, however the search is split into a near and a far pass."""

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import disorder_sums, nearest_distances

CUBIC = get_kernel("cubic")


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_a_particle_with_no_neighbour_within_the_support_has_no_nearest_distance(dim):
    # given a jittered lattice of spacing 1 with κh = 0.8 < 1: some particles have a
    # neighbour within the support, many have none
    rng = np.random.default_rng(dim)
    side = np.arange({1: 16.0, 2: 6.0, 3: 5.0}[dim])
    sites = np.stack(np.meshgrid(*[side] * dim, indexing="ij"), -1).reshape(-1, dim)
    positions = sites + 0.2 * rng.standard_normal(sites.shape)
    h = 0.4
    # then each distance is the brute-force nearest within κh, and inf beyond it
    r = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    np.fill_diagonal(r, np.inf)
    nearest = r.min(axis=1)
    want = np.where(nearest < CUBIC.kappa * h, nearest, np.inf)
    assert np.isinf(want).any() and np.isfinite(want).any()
    got = nearest_distances(positions, len(positions), [CUBIC], h)
    np.testing.assert_allclose(got, want, rtol=1e-14)
    # and the disorder walk, which sums over the same supports, agrees
    _, _, walked = disorder_sums(positions, len(positions), np.ones(len(positions)), [CUBIC], h)
    np.testing.assert_array_equal(got, walked)
