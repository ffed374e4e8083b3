r"""Disorder statistics of a particle set: how far it is from a lattice, without a test field.

Three per-particle measures, each recorded as its median and 99th percentile over the
targets (read off a histogram at 1/100 decade, :func:`sphstudy.core.metrics.log_counts`, so
they reduce over ranks exactly), so that errors from different scenes can be put on
one axis:

* **zeroth-moment residual** :math:`|\sum_b V_b \nabla W_{ab}|\,h_a` — the gradient of
  a constant by the ``standard`` form, non-dimensional; zero on a perfect lattice,
  O(1) where a support is cut by a free surface (per kernel and volume rule);
* **correction-matrix deviation** :math:`\|M_a - I\|_F` (Frobenius) with
  :math:`M_a = \sum_b V_b \nabla W_{ab}\otimes(\mathbf x_b - \mathbf x_a)`, the matrix
  the ``corrected`` form inverts (Bonet & Lok 1999); the identity in the continuum
  and on a perfect lattice to its discretisation error (per kernel and volume rule);
* **nearest-neighbour distance** over the mean spacing, :math:`\min_b r_{ab}/\Delta x`
  (Δx the lattice spacing, or :math:`(V_{box}/N)^{1/d}` of a snapshot); its median
  and its 1st and 99th percentiles — close pairs are what pairing leaves.

All three come from one walk over the neighbours (:func:`sphstudy.core.operators.disorder_sums`);
its sums are those of the estimators (with A = 1 the ``standard`` estimate is
:math:`\sum_b V_b\nabla W_{ab}`, and with A = x_j the ``difference`` estimate is column
j of :math:`M_a`), which ``tests/test_disorder.py`` checks.  Where the set's estimator
pass was the specialised gradient pass, it added the two sums to its own walk
(``evaluate(..., disorder=True)``, kept in ``pset.cache``), and only the nearest distance
walks here.

A campaign measures the statistics its ``disorder_statistics`` setting names
(:data:`DISORDER_STATISTICS`, all by default; the nearest distance needs a walk of its own,
the two sums ride on the estimators' pass).  On a perfect periodic lattice at one h every
particle sees the same neighbourhood (the lattice's translations map any particle onto any
other), so there the statistics are measured on one particle per rank and counted for all
of its targets (``alike``): the values are the whole set's, to round-off.
"""

from __future__ import annotations

import time

import numpy as np

from sphstudy.core import metrics
from sphstudy.core.neighbours import build_cell_list
from sphstudy.core.operators import disorder_sums, nearest_distances
from sphstudy.particles.case import Partial, particle_volumes

__all__ = ["measure_disorder", "finish_disorder", "DISORDER_KEYS", "DISORDER_STATISTICS"]

DISORDER_KEYS = ("zeroth_moment", "matrix_deviation")
DISORDER_STATISTICS = metrics.DISORDER_STATISTICS


def measure_disorder(pset, kernels, volume="nominal", dtype=np.float64,
                     statistics=DISORDER_STATISTICS, alike=False) -> tuple[Partial, float]:
    """Partial histograms of the disorder statistics on this rank's targets; and the seconds.

    ``statistics`` names those to measure (:data:`DISORDER_STATISTICS`); with ``alike``
    (a perfect periodic lattice at one h: see the module notes) they are measured on this
    rank's first target and counted once for each of its targets.
    """
    t0 = time.perf_counter()
    sums = any(k in statistics for k in DISORDER_KEYS)
    n_t, dim = pset.n_targets, pset.positions.shape[1]
    n_measured = min(n_t, 1) if alike else n_t
    part = Partial()
    if not sums and "nearest" not in statistics:
        return part, time.perf_counter() - t0
    radius = max(k.kappa for k in kernels) * max(pset.h_max, pset.geom.h)
    # the estimators' pass over the same set built these already, where it ran every kernel
    cells = pset.cache.get("cells")
    if cells is None or cells.radius < radius:
        cells = build_cell_list(pset.positions, radius)
    summed = pset.cache.pop("disorder_sums", None)  # what the estimators' pass added
    if not sums:
        nearest = nearest_distances(pset.positions, n_measured, kernels, pset.h, cells, dtype)
    elif summed is not None and not alike and summed[0] == (
            volume, tuple(k.label for k in kernels), np.dtype(dtype).name):  # fmt: skip
        _, zeroth, matrix = summed
        if "nearest" in statistics:
            nearest = nearest_distances(pset.positions, n_t, kernels, pset.h, cells, dtype)
    else:
        key, volumes = pset.cache.get("volumes", (None, None))
        if key != (volume, tuple(k.label for k in kernels)):
            volumes = particle_volumes(pset, kernels, volume, cells, dtype)
        zeroth, matrix, nearest = disorder_sums(pset.positions, n_measured, volumes, kernels,
                                                pset.h, cells, dtype)  # fmt: skip
    weight = n_t if alike else 1  # (an empty rank measures nothing and counts nothing)
    if sums:
        h_t = np.broadcast_to(np.asarray(pset.h, dtype=float),
                              (pset.positions.shape[0],))[:n_measured]  # fmt: skip
        for i, kernel in enumerate(kernels):
            label = kernel.label
            if "zeroth_moment" in statistics:
                moment = np.sqrt(np.einsum("ij,ij->i", zeroth[i], zeroth[i])) * h_t
                _add(part, f"{label}/disorder/zeroth_moment", moment, weight)
            if "matrix_deviation" in statistics:
                deviation = matrix[i].reshape(n_measured, dim * dim) - np.eye(dim).ravel()
                _add(part, f"{label}/disorder/matrix_deviation",
                     np.sqrt(np.einsum("ij,ij->i", deviation, deviation)), weight)
    if "nearest" in statistics:
        _add(part, "disorder/nearest", nearest / pset.geom.dx, weight)
    return part, time.perf_counter() - t0


def _add(part, key, values, weight=1):
    part.counts[key] = metrics.log_counts(values) * weight
    finite = values[np.isfinite(values)]
    part.maxima[f"{key}/max"] = float(finite.max()) if finite.size else -np.inf
    part.maxima[f"{key}/neg_min"] = -float(finite.min()) if finite.size else -np.inf


def _quantile(part, key, q):
    return metrics.log_quantile(part.counts[key], q, -part.maxima[f"{key}/neg_min"],
                                part.maxima[f"{key}/max"])  # fmt: skip


def finish_disorder(part: Partial, kernels) -> dict:
    """``{kernel label: {statistic: value}}`` from reduced partials (see the module notes):
    the statistics measured, and no key for those that were not."""
    common = {}
    if "disorder/nearest" in part.counts:
        common = {f"nn_distance_{name}": _quantile(part, "disorder/nearest", q)
                  for name, q in (("median", 0.5), ("p01", 0.01), ("p99", 0.99))}
    out = {}
    for kernel in kernels:
        stats = dict(common)
        for key in DISORDER_KEYS:
            if f"{kernel.label}/disorder/{key}" in part.counts:
                stats[f"{key}_median"] = _quantile(part, f"{kernel.label}/disorder/{key}", 0.5)
                stats[f"{key}_p99"] = _quantile(part, f"{kernel.label}/disorder/{key}", 0.99)
        out[kernel.label] = stats
    return out
