"""Cell lists over owned + ghost particles (numba).

Periodic images arrive as ghosts (from :mod:`sphstudy.parallel.domain`), so the search
never wraps: the same code serves one rank or many.  Particles are bucketed by
a counting sort into cubic cells of side ≥ radius / reach (reach 2 by default),
each cell sorted in x, so that every row of cells is one run sorted in x;
the estimators in :mod:`sphstudy.core.operators` walk the (2·reach + 1)^d cells around
each target over the cell-sorted arrays, so no neighbour list is ever stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

__all__ = ["CellList", "build_cell_list", "neighbour_lists", "brute_force_neighbours",
           "support_counts"]


@dataclass(frozen=True)
class CellList:
    """Cell-sorted view of a particle set.

    Attributes
    ----------
    origin : (3,) float
        Lower corner of cell (0, 0, 0).
    cell_size : float
        Side of a cell, ≥ the search radius.
    shape : (3,) int
        Cells per axis (1 in unused dimensions).
    start : (n_cells + 1,) int64
        Particles of cell c are ``order[start[c]:start[c + 1]]``.
    order : (n,) int64
        Permutation that sorts particles by cell (x fastest) and, within a cell, by x
        (ties in input order).
    radius : float
        The search radius the list was built for.
    reach : int
        Cells per search radius: every neighbour lies within ``reach`` cells of
        the target's cell along each axis (cell side ≥ radius / reach).
    """

    origin: np.ndarray
    cell_size: float
    shape: np.ndarray
    start: np.ndarray
    order: np.ndarray
    radius: float
    reach: int = 1


@nb.njit(cache=True)
def _bucket(positions, origin, cell_size, shape):
    n, dim = positions.shape
    n_cells = shape[0] * shape[1] * shape[2]
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = np.zeros(3, dtype=np.int64)
        for a in range(dim):
            v = int((float(positions[i, a]) - origin[a]) / cell_size)
            c[a] = min(max(v, 0), shape[a] - 1)
        cell[i] = c[0] + shape[0] * (c[1] + shape[1] * c[2])
    counts = np.zeros(n_cells + 1, dtype=np.int64)
    for i in range(n):
        counts[cell[i] + 1] += 1
    for c in range(n_cells):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    # each cell sorted in x (insertion sort: a few particles per cell, stable), so that a row
    # of cells is one run sorted in x, which the specialised passes trim to a sphere's reach
    for c in range(n_cells):
        for i in range(counts[c] + 1, counts[c + 1]):
            moving = order[i]
            x = positions[moving, 0]
            j = i - 1
            while j >= counts[c] and positions[order[j], 0] > x:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = moving
    return counts, order


# Cells of half the search radius: a target's candidates are the (2·2+1)^d cells around it,
# (5/6)^3 ≈ 0.58 of the 3^d cells of side r in 3D, which measured 24% faster on the basic pass.
DEFAULT_REACH = 2


def build_cell_list(positions: np.ndarray, radius: float, max_cells: int = 1 << 24,
                    reach: int = DEFAULT_REACH) -> CellList:  # fmt: skip
    """Bucket ``positions`` (n, d) into cells of side ≥ ``radius / reach``.

    Raises
    ------
    ValueError
        Non-positive radius or reach, or non-finite positions.
    """
    if not radius > 0:
        raise ValueError(f"search radius must be positive, got {radius!r}")
    if int(reach) != reach or reach < 1:
        raise ValueError(f"reach must be a positive integer, got {reach!r}")
    positions = np.ascontiguousarray(positions)
    if positions.size and not np.all(np.isfinite(positions)):
        raise ValueError("positions contain non-finite values")
    dim = positions.shape[1]
    origin = np.zeros(3)
    shape = np.ones(3, dtype=np.int64)
    if positions.shape[0]:
        lo, hi = positions.min(axis=0), positions.max(axis=0)
        origin[:dim] = lo
    # Never more cells than the budget: coarser cells stay correct (size >= radius/reach).
    # A hair above radius/reach, so rounding in the cell index can never put a neighbour
    # closer than the radius more than `reach` cells away.
    cell_size = float(radius) / reach * (1.0 + 1e-12)
    if positions.shape[0]:
        # counted in floats: a radius far below the spacing gives more cells than int64
        # holds, whose product would wrap negative and pass the budget
        while np.prod(np.floor((hi - lo) / cell_size) + 1.0) > max_cells:
            cell_size *= 2.0
        shape[:dim] = np.floor((hi - lo) / cell_size).astype(np.int64) + 1
    start, order = _bucket(positions, origin, cell_size, shape)
    return CellList(origin, cell_size, shape, start, order, float(radius), int(reach))


@nb.njit(cache=True, inline="always")
def candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, ranges):
    """Fill ``ranges`` with the [lo, hi) runs of cell-sorted particles around ``pos[ia]``.

    The (2·reach + 1)^d cells around the target's cell are, per (y, z) row, one
    contiguous run of the sorted arrays (x is the fastest cell index), so at most
    (2·reach + 1)^2 runs: size ``ranges`` so.  Returns how many were written.
    """
    # float64 arithmetic whatever the dtype of pos, exactly as in _bucket
    dim = pos.shape[1]
    c1 = 0
    c2 = 0
    c0 = min(max(int((float(pos[ia, 0]) - origin[0]) / cell_size), 0), shape[0] - 1)
    if dim > 1:
        c1 = min(max(int((float(pos[ia, 1]) - origin[1]) / cell_size), 0), shape[1] - 1)
    if dim > 2:
        c2 = min(max(int((float(pos[ia, 2]) - origin[2]) / cell_size), 0), shape[2] - 1)
    n = 0
    for cz in range(max(c2 - reach, 0), min(c2 + reach + 1, shape[2])):
        for cy in range(max(c1 - reach, 0), min(c1 + reach + 1, shape[1])):
            row = shape[0] * (cy + shape[1] * cz)
            ranges[n, 0] = start[row + max(c0 - reach, 0)]
            ranges[n, 1] = start[row + min(c0 + reach + 1, shape[0])]
            n += 1
    return n


@nb.njit(cache=True)
def _count_and_fill(sorted_pos, targets_sorted, origin, cell_size, shape, start, reach, radius,
                    fill, out):  # fmt: skip
    """Count (fill=False) or write (fill=True) neighbours within radius, i.e. r < radius."""
    dim = sorted_pos.shape[1]
    r2max = radius * radius
    total = 0
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    for t in range(targets_sorted.shape[0]):
        ia = targets_sorted[t]
        count = 0
        n_runs = candidate_ranges(sorted_pos, ia, origin, cell_size, shape, start, reach, ranges)
        for run in range(n_runs):
            for jb in range(ranges[run, 0], ranges[run, 1]):
                r2 = 0.0
                for a in range(dim):
                    d = sorted_pos[ia, a] - sorted_pos[jb, a]
                    r2 += d * d
                if r2 < r2max:
                    if fill:
                        out[total + count] = jb
                    count += 1
        total += count
    return total


@nb.njit(cache=True)
def _support_counts(sorted_pos, targets_sorted, origin, cell_size, shape, start, radii, out):
    """``out[t]`` = particles within ``radii[t]`` of target t (r < radius, self included).

    Only the cells the target's own sphere reaches: rows whose (y, z) gap exceeds the
    radius are skipped and each row's x-range is cut to the sphere's chord, so a narrow
    kernel's count costs its own support, not the cell list's.
    """
    dim = sorted_pos.shape[1]
    for t in range(targets_sorted.shape[0]):
        ia = targets_sorted[t]
        radius = radii[t]
        r2max = radius * radius
        # the cell ranges a hair wider than the sphere, so rounding never drops a neighbour
        reach = radius * (1.0 + 1e-12)
        rel = np.zeros(3)
        lo = np.zeros(3, dtype=np.int64)
        hi = np.zeros(3, dtype=np.int64)
        for a in range(dim):
            rel[a] = float(sorted_pos[ia, a]) - origin[a]
            lo[a] = max(int((rel[a] - reach) / cell_size), 0)
            hi[a] = min(int((rel[a] + reach) / cell_size), shape[a] - 1)
        count = 0
        for cz in range(lo[2], hi[2] + 1):
            gz = 0.0
            if dim > 2:
                gz = max(rel[2] - (cz + 1) * cell_size, cz * cell_size - rel[2], 0.0)
            for cy in range(lo[1], hi[1] + 1):
                gy = 0.0
                if dim > 1:
                    gy = max(rel[1] - (cy + 1) * cell_size, cy * cell_size - rel[1], 0.0)
                rest = reach * reach - gy * gy - gz * gz
                if rest <= 0.0:
                    continue
                half = math.sqrt(rest)
                x_lo = max(int((rel[0] - half) / cell_size), lo[0])
                x_hi = min(int((rel[0] + half) / cell_size), hi[0])
                row = shape[0] * (cy + shape[1] * cz)
                for jb in range(start[row + x_lo], start[row + x_hi + 1]):
                    r2 = 0.0
                    for a in range(dim):
                        d = sorted_pos[ia, a] - sorted_pos[jb, a]
                        r2 += d * d
                    count += r2 < r2max
        out[t] = count


def support_counts(positions: np.ndarray, n_targets: int, radii, cells: CellList) -> np.ndarray:
    """Neighbours of each of the first ``n_targets`` particles within its own radius.

    The neighbour count of a kernel narrower than the cell list's search radius (a
    kernel sharing a particle set with a wider one): ``radii`` is κ h_a per target (a
    scalar for one h), each at most ``cells.radius``.  Self included, as in the passes'
    ``neighbour_count``.
    """
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n_targets,))
    if radii.size and radii.max() > cells.radius * (1.0 + 1e-12):
        raise ValueError(f"radius {radii.max()} exceeds the cell list's {cells.radius}")
    sorted_pos = np.ascontiguousarray(positions[cells.order])
    rank = np.empty_like(cells.order)
    rank[cells.order] = np.arange(cells.order.size)
    out = np.empty(n_targets, dtype=np.int64)
    _support_counts(sorted_pos, rank[:n_targets], cells.origin, cells.cell_size, cells.shape,
                    cells.start, np.ascontiguousarray(radii), out)  # fmt: skip
    return out


def neighbour_lists(positions: np.ndarray, n_targets: int, radius: float,
                    reach: int = DEFAULT_REACH):  # fmt: skip
    """CSR neighbour lists of the first ``n_targets`` particles (self included).

    For tests and statistics only; the estimators never store lists.

    Returns
    -------
    offsets : (n_targets + 1,) int64
    neighbours : (offsets[-1],) int64, indices into ``positions``, sorted per target
    """
    cells = build_cell_list(positions, radius, reach=reach)
    sorted_pos = np.ascontiguousarray(positions[cells.order])
    rank = np.empty_like(cells.order)
    rank[cells.order] = np.arange(cells.order.size)
    offsets = np.zeros(n_targets + 1, dtype=np.int64)
    lists = []
    for t in range(n_targets):
        one = np.array([rank[t]])
        dummy = np.empty(0, dtype=np.int64)
        k = _count_and_fill(sorted_pos, one, cells.origin, cells.cell_size, cells.shape,
                            cells.start, cells.reach, radius, False, dummy)
        out = np.empty(k, dtype=np.int64)
        _count_and_fill(sorted_pos, one, cells.origin, cells.cell_size, cells.shape,
                        cells.start, cells.reach, radius, True, out)
        lists.append(np.sort(cells.order[out]))
        offsets[t + 1] = offsets[t] + k
    return offsets, np.concatenate(lists) if lists else np.empty(0, dtype=np.int64)


def brute_force_neighbours(positions: np.ndarray, n_targets: int, radius: float):
    """O(n²) reference for :func:`neighbour_lists`, same output convention."""
    offsets = [0]
    lists = []
    for t in range(n_targets):
        r2 = np.sum((positions - positions[t]) ** 2, axis=1)
        found = np.flatnonzero(r2 < radius * radius)
        lists.append(found)
        offsets.append(offsets[-1] + found.size)
    return np.array(offsets), np.concatenate(lists) if lists else np.empty(0, dtype=np.int64)

