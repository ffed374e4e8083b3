"""Cell-list search against brute force, including particles on cell edges and at the radius."""

import numpy as np
import pytest

from sphstudy.core.neighbours import brute_force_neighbours, build_cell_list, neighbour_lists


def _compare(positions, n_targets, radius):
    want = brute_force_neighbours(positions, n_targets, radius)
    for reach in (1, 2, 3):  # cells of side r, r/2, r/3: the same neighbours
        got = neighbour_lists(positions, n_targets, radius, reach=reach)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_random_points(dim, rng):
    positions = rng.uniform(-1.0, 2.0, (600, dim))
    _compare(positions, 150, 0.3)


@pytest.mark.parametrize("dim", [2, 3])
def test_clustered_points(dim, rng):
    centres = rng.uniform(0, 1, (5, dim))
    positions = np.concatenate([c + 0.01 * rng.standard_normal((120, dim)) for c in centres])
    _compare(positions, 200, 0.05)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_lattice_points_at_cell_edges_and_exactly_at_the_radius(dim):
    # given a lattice whose spacing divides the radius: many pairs sit exactly at
    # r = radius (excluded: the support is open) and on cell boundaries
    axis = np.arange(8) * 0.25
    grid = np.stack(np.meshgrid(*([axis] * dim), indexing="ij"), -1).reshape(-1, dim)
    _compare(grid, grid.shape[0], 0.5)
    _compare(grid, grid.shape[0], 0.5 + 1e-12)


def test_empty_and_single():
    _compare(np.zeros((1, 3)), 1, 1.0)
    with pytest.raises(ValueError, match="search radius must be positive"):
        neighbour_lists(np.zeros((2, 3)), 1, 0.0)
    with pytest.raises(ValueError, match="reach must be a positive integer"):
        neighbour_lists(np.zeros((2, 3)), 1, 1.0, reach=0)


def test_each_cell_is_sorted_in_x_so_every_row_of_cells_is_one_sorted_run():
    # given a clumped random set (many particles per cell, ties in x included)
    rng = np.random.default_rng(3)
    positions = rng.random((3000, 3)) ** 2
    positions[::7, 0] = positions[1::7, 0][: positions[::7, 0].size]
    # when it is bucketed
    cells = build_cell_list(positions, 0.2)
    # then within every cell the particles run in non-decreasing x, ties in input order
    x = positions[cells.order, 0]
    for c in range(cells.start.size - 1):
        lo, hi = cells.start[c], cells.start[c + 1]
        assert np.all(np.diff(x[lo:hi]) >= 0)
        ties = np.flatnonzero(np.diff(x[lo:hi]) == 0)
        assert np.all(cells.order[lo:hi][ties] < cells.order[lo:hi][ties + 1])
    # and the permutation is still one
    assert np.array_equal(np.sort(cells.order), np.arange(positions.shape[0]))


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_support_counts_match_brute_force_for_radii_below_the_search_radius(dim):
    # given random particles, a cell list for radius 0.3 and a radius per target below it
    from sphstudy.core.neighbours import support_counts

    rng = np.random.default_rng(dim)
    positions = rng.uniform(0, 1, (700, dim))
    cells = build_cell_list(positions, 0.3)
    radii = rng.uniform(0.05, 0.3, 200)
    # when each target's neighbours within its own radius are counted
    counts = support_counts(positions, 200, radii, cells)
    # then they are the brute-force counts (self included, r < radius)
    r = np.linalg.norm(positions[:200, None, :] - positions[None, :, :], axis=-1)
    np.testing.assert_array_equal(counts, np.sum(r < radii[:, None], axis=1))
    # and a radius beyond the cell list's is refused
    with pytest.raises(ValueError, match="exceeds"):
        support_counts(positions, 200, 0.31, cells)
