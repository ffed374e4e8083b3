r"""The pass contract: what every pass that sums and the step that finishes agree on.

A pass (generated from the registry's declarations by :mod:`sphstudy.core.general` or
:mod:`sphstudy.core.passes`) accumulates, per target and per kernel, the sums its
estimators need into one scratch row, and each estimator's finishing function
(:mod:`sphstudy.core.finishing`) turns that row into its estimate.  Both sides read
from here, and from nowhere else:

* the **need bits** (:data:`NEED_BITS`): which sum groups a pass accumulates, one bit per
  group of :func:`sphstudy.core.estimators.sum_groups` but ``basic``
  (:math:`\sum_b V_b A_b \nabla W_{ab}` and :math:`\sum_b V_b \nabla W_{ab}`, always
  summed);
* the **scratch layout** (:func:`layout`): where each sum of the groups a pass holds
  starts in a kernel's row, those groups only, in the registry's order;
* each estimator's **slots** (:func:`finishing_offsets`): the offsets of the sums its
  finishing function reads, in the order its groups declare them.

The finishing step applies the ill-conditioning rule of :mod:`sphstudy.core.operators`:
each small matrix is inverted by Gauss–Jordan elimination with partial pivoting
(:func:`invert`), and a particle whose 1-norm condition number
:math:`\kappa_1 = \|A\|_1\|A^{-1}\|_1` exceeds :func:`condition_limit`
:math:`= \varepsilon^{-1/2}` (or is infinite or NaN) takes the estimate that the
correction corrects (Higham 2002, §7: a solve's relative error is about κ₁ε).

The module imports only the registry, so that the passes and the operators both
import it without importing each other.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sphstudy.core import estimators
from sphstudy.core.estimators import needs_of, sum_groups

__all__ = ["SUM_NAMES", "NEED_BITS", "NEED_SHEPARD", "NEED_MATRIX", "NEED_RK", "NEED_LAP_B",
           "NEED_LAP_C", "NEED_DWDH", "need_flags", "groups_of", "slot_size", "layout",
           "finishing_entries", "finishing_offsets", "WORK_SHAPE", "sym_pairs",
           "condition_limit", "store_row", "norm1", "invert"]

# ------------------------------------------------------------------ the need bits
# The group names a pass can be asked for, in the registry's order; a name's index is its
# bit, so the built-in bits are those the passes have always had (shepard 1, matrix 2,
# rk 4, lap_b 8, lap_c 16, dwdh 32) and an estimator's own sums take the next ones.
# "basic" has no bit: every pass sums it.
SUM_NAMES = tuple(name for name in sum_groups() if name != "basic")
NEED_BITS = {name: 1 << i for i, name in enumerate(SUM_NAMES)}

_named = {need for entry in (*estimators.GRADIENTS.values(), *estimators.LAPLACIANS.values())
          for need in needs_of(entry)}  # fmt: skip
if not _named <= set(sum_groups()):
    # an estimator that names a sum group nobody declares
    raise ImportError(f"the registry's estimators read the sum groups {sorted(_named)}, of "
                      f"which {sorted(_named - set(sum_groups()))} are declared nowhere "
                      "(sphstudy.core.estimators.SUMS, or an entry's own sums)")
del _named

NEED_SHEPARD = NEED_BITS["shepard"]
NEED_MATRIX = NEED_BITS["matrix"]
NEED_RK = NEED_BITS["rk"]
NEED_LAP_B = NEED_BITS["lap_b"]
NEED_LAP_C = NEED_BITS["lap_c"]
NEED_DWDH = NEED_BITS["dwdh"]


def need_flags(entries) -> int:
    """The need bits of a pass that runs the registry ``entries`` (``Estimator`` objects):
    the union of their sum groups' bits (``basic`` adds none)."""
    flags = 0
    for entry in entries:
        for need in needs_of(entry):
            flags |= NEED_BITS.get(need, 0)
    return flags


def groups_of(flags: int) -> tuple:
    """The sum groups a pass with need bits ``flags`` holds, in scratch-row order."""
    return ("basic",) + tuple(name for name in SUM_NAMES if flags & NEED_BITS[name])


# ------------------------------------------------------------------ the scratch layout
def slot_size(index: str, dim: int) -> int:
    """Entries of a sum with free indices ``index`` (:class:`~sphstudy.core.estimators.Sum`)
    in dimension ``dim``: d per axis index, d(d+1)/2 per symmetric-pair index."""
    ns = dim * (dim + 1) // 2
    size = 1
    for letter in index:
        size *= dim if letter in "ijg" else ns
    return size


def layout(dim: int, flags: int) -> tuple[dict, int]:
    """``({slot: offset}, length)`` of a kernel's scratch row for need bits ``flags``:
    the sums of :func:`groups_of`, each slot flattened row-major over its indices."""
    groups = sum_groups()
    offsets = {}
    at = 0
    for name in groups_of(flags):
        for entry in groups[name]:
            offsets[entry.name] = at
            at += slot_size(entry.index, dim)
    return offsets, at


def finishing_entries() -> tuple:
    """``(kind, index, Estimator)`` of every estimator, gradients then Laplacians: the
    order in which a pass finishes them, and the rows of :func:`finishing_offsets`."""
    return (tuple(("gradient", i, e) for i, e in enumerate(estimators.GRADIENTS.values()))
            + tuple(("laplacian", i, e) for i, e in enumerate(estimators.LAPLACIANS.values())))


def finishing_offsets(dim: int, flags: int) -> np.ndarray:
    """Per estimator (rows of :func:`finishing_entries`), the offsets in the scratch row of
    :func:`layout` of the sums its finishing function reads — those of its groups
    (:func:`~sphstudy.core.estimators.needs_of`), in their declared order — padded with −1;
    a row is all −1 where the pass lacks one of its groups."""
    offsets, _ = layout(dim, flags)
    groups = sum_groups()
    rows = []
    for _, _, entry in finishing_entries():
        names = [s.name for g in needs_of(entry) for s in groups[g]]
        rows.append([offsets.get(n, -1) for n in names] if all(n in offsets for n in names)
                    else [-1] * len(names))  # fmt: skip
    width = max(len(r) for r in rows)
    return np.array([r + [-1] * (width - len(r)) for r in rows], dtype=np.int64).reshape(
        len(rows), width)


# The finishing step's scratch (no allocation per target): planes 0 and 1 are general
# matrices (up to the corrected Laplacian's d(d+1)/2 square, 6 × 6 in 3D), 2–4 the d × d
# inverses and ∂B, 5 a row per vector; the caller allocates it in the working dtype.
WORK_SHAPE = (6, 9, 9)


@nb.njit(cache=True)
def sym_pairs(dim):
    """The independent entries (k ≤ l) of a symmetric d × d tensor, as index arrays
    ``(pk, pl)``: entry m of the corrected Laplacian's slots is (pk[m], pl[m])."""
    ns = dim * (dim + 1) // 2
    pk = np.empty(ns, dtype=np.int64)
    pl = np.empty(ns, dtype=np.int64)
    m = 0
    for k in range(dim):
        for l in range(k, dim):
            pk[m] = k
            pl[m] = l
            m += 1
    return pk, pl


# ------------------------------------------------------------------ the finishing step
def condition_limit(dtype) -> float:
    """κ₁ above which a correction falls back: ε^(-1/2) of ``dtype`` (see the module notes)."""
    return float(np.finfo(np.dtype(dtype)).eps ** -0.5)


@nb.njit(cache=True)
def store_row(row, values):
    """``row[j] = values[j]`` for a tuple ``values``: a generated pass stores a target's
    registers with one call, typed once per row length (an assignment per slot, each of
    its own literal index, was typed separately: ~1 s of a pass's compile)."""
    for j in range(len(values)):
        row[j] = values[j]


@nb.njit(cache=True, inline="always")
def norm1(a, n):
    """Largest column sum of |a[:n,:n]|, the matrix 1-norm (NaN if any entry is NaN)."""
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(a[i, j])
        if math.isnan(col):  # max() would drop it, and a NaN matrix would pass as regular
            return math.nan
        norm = max(norm, col)
    return norm


@nb.njit(cache=True, fastmath=False)  # never a caller's: see finish_target
def invert(a, inv, n):
    r"""Invert a[:n,:n] into inv[:n,:n] by Gauss–Jordan elimination with partial pivoting.

    Returns the 1-norm condition number :math:`\kappa_1 = \|A\|_1\,\|A^{-1}\|_1`
    (Golub & Van Loan 2013, §2.6), ``inf`` for a zero pivot and NaN for a
    non-finite matrix.  ``a`` is overwritten.  κ₁ is invariant under scaling of A,
    so the ill-conditioning test built on it needs no scale of its own.
    """
    norm_a = norm1(a, n)
    if not math.isfinite(norm_a):
        return math.nan
    for i in range(n):
        for j in range(n):
            inv[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(a[i, col]) > abs(a[piv, col]):
                piv = i
        if a[piv, col] == 0.0:
            return math.inf
        if piv != col:
            for j in range(n):
                a[col, j], a[piv, j] = a[piv, j], a[col, j]
                inv[col, j], inv[piv, j] = inv[piv, j], inv[col, j]
        d = 1.0 / a[col, col]
        for j in range(n):
            a[col, j] *= d
            inv[col, j] *= d
        for i in range(n):
            if i != col:
                factor = a[i, col]
                if factor != 0.0:
                    for j in range(n):
                        a[i, j] -= factor * a[col, j]
                        inv[i, j] -= factor * inv[col, j]
    return norm_a * norm1(inv, n)
