"""Decomposition arithmetic (pure functions, no MPI) and the single-rank Domain."""

import numpy as np
import pytest

from sphstudy.domain import block_range, coords_to_rank, owner_coords, rank_grid


@pytest.mark.parametrize(("n", "parts"), [(12, 1), (12, 5), (7, 3), (10, 4)])
def test_block_ranges_tile_the_planes(n, parts):
    ranges = [block_range(n, parts, c) for c in range(parts)]
    assert ranges[0][0] == 0 and ranges[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(ranges[:-1], ranges[1:], strict=True))
    # each plane's lattice point (i + ½)/n lies in its slab
    for c, (lo, hi) in enumerate(ranges):
        centres = (np.arange(lo, hi) + 0.5) / n
        assert np.all((centres >= c / parts) & (centres < (c + 1) / parts))


def test_rank_grid_is_balanced_and_checked():
    assert rank_grid(4, 3, 10) == (2, 2, 1)
    assert rank_grid(3, 3, 10) == (3, 1, 1)
    assert rank_grid(6, 2, 10, given=(3, 2)) == (3, 2)
    with pytest.raises(ValueError, match="must multiply to 4"):
        rank_grid(4, 3, 10, given=(2, 1, 1))
    with pytest.raises(ValueError, match="at most 2 ranks per axis"):
        rank_grid(4, 1, 2)


def test_owner_and_rank_arithmetic_is_row_major():
    dims = (2, 3)
    coords = owner_coords(np.array([[0.1, 0.1], [0.9, 0.5], [0.999999, 0.999999]]), 1.0, dims)
    assert coords.tolist() == [[0, 0], [1, 1], [1, 2]]
    assert coords_to_rank(coords, dims).tolist() == [0, 4, 5]
