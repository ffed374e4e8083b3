r"""SPH derivative estimators: one fused numba pass per neighbour set, plain arrays in and out.

Notation (DESIGN.md): target particle a, neighbours b within the support,
:math:`\mathbf x = \mathbf x_a - \mathbf x_b`, :math:`\nabla W_{ab} = \nabla_a W(\mathbf x, h)
= h^{-d-1} w_d'(q)\,\mathbf x/r`, volumes :math:`V_b`, field values :math:`A_b`.
Each pass accumulates, per target and per kernel, the sums that the requested
estimators need and nothing more, then finishes each estimator per particle:

=============  ==================================================================
``standard``   :math:`\sum_b V_b A_b \nabla W_{ab}`  (the seed's form)
``difference`` :math:`\sum_b V_b (A_b - A_a) \nabla W_{ab}`  (exact for constants)
``symmetric``  :math:`\sum_b V_b (A_a + A_b) \nabla W_{ab}`  (conservative "+" form)
``shepard``    :math:`\nabla(\sum_b V_b A_b W_{ab} / \sum_c V_c W_{ac})`
``corrected``  :math:`L_a \sum_b V_b (A_b - A_a)\nabla W_{ab}`,
               :math:`L_a = (\sum_b V_b \nabla W_{ab}\otimes(\mathbf x_b - \mathbf x_a))^{-1}`
               (Bonet & Lok 1999; Randles & Libersky 1996)
``rk1``        gradient of the linear reproducing-kernel interpolant,
               :math:`W^R_{ab} = A_a(1 + \mathbf B_a\cdot\mathbf x)W_{ab}` with its
               correction gradients (Liu et al. 1995; Frontiere, Raskin & Owen 2017)
=============  ==================================================================

Laplacians: ``brookshaw`` :math:`2\sum_b V_b (A_a - A_b)\,\mathbf x\cdot\nabla W_{ab}/r^2`
(Brookshaw 1985) and ``corrected``: the trace of the Hessian :math:`H_a` that makes
:math:`\sum_b V_b (A_b - A_a - \tilde{\nabla}A_a\cdot\mathbf y)\,K_{ab} = \mathcal T_a : H_a`
exact for quadratics, with :math:`\mathbf y = \mathbf x_b - \mathbf x_a`, the Brookshaw
weight tensor :math:`K_{ab} = 2(\mathbf x\cdot\nabla W_{ab})\,\mathbf x\otimes\mathbf x/r^4`
and the corrected gradient :math:`\tilde\nabla A_a` (in the spirit of Fatehi &
Manzari 2011).  It reproduces every quadratic on any particle set where its
matrices are regular.

Ill-conditioning rule: each small matrix (the correction matrix
:math:`M_a` of ``corrected``, the moment matrix :math:`m_{2,a}` of ``rk1``, the
Hessian system of the corrected Laplacian) is inverted by Gauss–Jordan
elimination with partial pivoting and its 1-norm condition number
:math:`\kappa_1 = \|A\|_1\|A^{-1}\|_1` is recorded.  A particle whose
:math:`\kappa_1` exceeds :func:`condition_limit` :math:`= \varepsilon^{-1/2}`
(ε the working precision's machine epsilon: 6.7e7 in float64, 2.9e3 in float32),
or is infinite (a zero pivot) or NaN, falls back to the uncorrected estimate
(``difference`` for ``corrected``, ``shepard`` for ``rk1``, ``brookshaw`` for the
corrected Laplacian) and a bit is set in its flag.  Why ε^(-1/2): the relative
error of a solve is bounded by about κ₁ε (Higham 2002, §7), so past the limit a
correction carries fewer than half of the working digits, and it is better
replaced by the estimate it corrects.  The rule is scale-free (κ₁ does not change
when A is scaled) and depends only on the matrix, so it can be checked exactly.
Shepard's normalisation :math:`\sum_b V_b W_{ab}` contains the particle's own
:math:`V_a W(0) > 0` and never falls back.

Precision: arrays and accumulators take the dtype of the positions (float64 by
default, float32 selectable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

# the pass contract: the need bits, the scratch layout and each estimator's slots, which
# every generated pass shares
from sphstudy.core.contract import (
    NEED_DWDH,
    condition_limit,
    finishing_entries,
    finishing_offsets,
    groups_of,
    layout,
    need_flags,
)

# the registry owns the names, their order (the pass's output slots) and the matrices
from sphstudy.core.estimators import (
    CONDITIONED,
    FALLBACK_BITS,
    FIXED_H_GRADIENTS,
    GRADIENT_ESTIMATORS,
    GRADIENTS,
    H_FORMS,
    LAPLACIAN_ESTIMATORS,
    LAPLACIANS,
)
from sphstudy.core.general import (
    all_slots,
    general_pass,
    pair_symmetric_groups,
    pair_symmetric_pass,
)
from sphstudy.core.neighbours import CellList, build_cell_list, candidate_ranges
from sphstudy.core.passes import disorder_pass, full_pass, gradient_pass, nearest_pass
from sphstudy.core.tables import FORM_CODES, kernel_f_df, stack_tables, target_scales

__all__ = [
    "GRADIENT_ESTIMATORS",
    "FIXED_H_GRADIENTS",
    "LAPLACIAN_ESTIMATORS",
    "FALLBACK_BITS",
    "CONDITIONED",
    "Estimates",
    "condition_limit",
    "evaluate",
    "number_density",
    "disorder_sums",
    "nearest_distances",
    "sorted_columns",
    "validate_names",
]

# ------------------------------------------------------------------ Python face
@dataclass
class Estimates:
    """Result of one fused pass.

    Attributes
    ----------
    gradients : dict
        ``gradients[kernel_label][estimator]`` is an (n_targets, d) array.
    laplacians : dict
        ``laplacians[kernel_label][estimator]`` is an (n_targets,) array.
    fallback_flags : dict
        ``fallback_flags[kernel_label]``: per-target bit mask, see ``FALLBACK_BITS``.
    shepard_sum : dict
        ``Σ_b V_b W_ab`` per kernel (when any estimator needed it, else zeros).
    condition : dict
        ``condition[kernel_label][name]``: per-target κ₁ of each matrix in
        ``CONDITIONED`` that the pass inverted (absent when none was).
    neighbour_count : ndarray
        Neighbours (self included) within the largest support, per target.
    disorder : tuple or None
        ``(zeroth, matrix)``, the disorder statistics' sums of :func:`disorder_sums`
        (n_kernels, n_targets, d) and (n_kernels, n_targets, d, d), where ``disorder`` was
        asked for and the pass could add them (the specialised gradient pass); else None.
    """

    gradients: dict = field(default_factory=dict)
    laplacians: dict = field(default_factory=dict)
    fallback_flags: dict = field(default_factory=dict)
    shepard_sum: dict = field(default_factory=dict)
    condition: dict = field(default_factory=dict)
    neighbour_count: np.ndarray | None = None
    disorder: tuple | None = None


def validate_names(names, allowed, what):
    """``names`` as a tuple, each one of ``allowed``; else ValueError naming the first
    unknown one as a ``what`` and listing what is allowed."""
    names = tuple(names)
    for name in names:
        if name not in allowed:
            raise ValueError(f"unknown {what} {name!r}; allowed: {', '.join(allowed)}")
    return names


def evaluate(
    positions: np.ndarray,
    n_targets: int,
    volumes: np.ndarray,
    field_values: np.ndarray,
    kernels,
    h: float,
    gradients=FIXED_H_GRADIENTS,
    laplacians=(),
    cells: CellList | None = None,
    dtype=np.float64,
    h_form: str = "gather",
    grad_h: np.ndarray | None = None,
    disorder: bool = False,
) -> Estimates:
    r"""Evaluate estimators of one field for several kernels in one pass over the neighbours.

    Parameters
    ----------
    positions : (n, d) array
        Targets first (``positions[:n_targets]``), then every other particle
        (ghosts included) that may be a neighbour.
    n_targets : int
    volumes : (n,) or (n_kernels, n) array
        V_b, shared or per kernel (summation volumes differ per kernel).
    field_values : (n,) array
        A_b at every particle.
    kernels : sequence of :class:`~sphstudy.core.kernels.Kernel`
    h : float or (n,) array
        Smoothing length, one for all or one per particle.  Per particle, the kernel of
        each pair is that of ``h_form``.
    h_form : str
        One of ``H_FORMS`` (:mod:`sphstudy.core.estimators`): ``gather`` (the kernel at the
        target's h_a), ``scatter`` (at the neighbour's h_b), ``mean_h`` (at
        (h_a + h_b)/2) or ``mean_kernel`` (½[W(h_a) + W(h_b)]), for every sum of the
        pass.  With one h for all they are the same, bit for bit.
    grad_h : (n_targets, d) array, optional
        ∇h at each target, for ``standard_gradh`` (:mod:`sphstudy.core.smoothing`); with one
        h for all it defaults to zero (then ``standard_gradh`` is ``standard``).
    gradients, laplacians : sequence of str
        Estimator names from ``GRADIENT_ESTIMATORS`` / ``LAPLACIAN_ESTIMATORS``.
    cells : CellList, optional
        Reuse a cell list built on ``positions`` for at least the largest support.
    dtype : {np.float64, np.float32}
    disorder : bool
        Also return the disorder statistics' sums (``Estimates.disorder``) where the
        pass can add them to its walk: one h and only the basic forms (the specialised
        gradient pass, where they cost d(d+1)/2 sums more a kernel, and d more where
        neither difference nor symmetric asked for Σ V ∇W, instead of a walk of their
        own); elsewhere ``Estimates.disorder`` is None and :func:`disorder_sums` walks.
    """
    gradients, laplacians, dtype, kernels = _checked_request(gradients, laplacians, dtype,
                                                             kernels, h_form)  # fmt: skip
    positions = np.asarray(positions)
    n, dim = positions.shape
    if not 0 <= n_targets <= n:
        raise ValueError(f"n_targets must be in [0, {n}], got {n_targets}")
    h, h_all = _smoothing_lengths(h, n, dtype)
    grad_h = _checked_grad_h(grad_h, gradients, h_form, h_all, n_targets, dim)
    volumes = np.asarray(volumes, dtype=dtype)
    if volumes.ndim == 1:
        volumes = np.broadcast_to(volumes, (len(kernels), n))
    radius = max(k.kappa for k in kernels) * (h if h_all is None else float(h_all.max()))
    positions, cells, order, rank = _sorted_by_cell(positions, radius, cells, dtype)
    vol_s = np.ascontiguousarray(volumes[:, order])
    field_s = np.ascontiguousarray(np.asarray(field_values, dtype=dtype)[order])
    # targets in cell order for locality; results land at their original index
    target_sorted = np.sort(rank[:n_targets])
    target_original = order[target_sorted]

    requested = [GRADIENTS[e] for e in gradients] + [LAPLACIANS[e] for e in laplacians]
    flags = need_flags(requested)
    if flags == 0 and h_all is None:  # the basic sums at one h: the specialised gradient pass
        return _constant_h_estimates(sorted_columns(positions, order, dtype), vol_s, field_s,
                                     target_sorted, target_original, cells, h, kernels,
                                     gradients, dim, dtype, disorder)  # fmt: skip
    return _full_estimates(positions, order, vol_s, field_s, target_sorted, target_original,
                           cells, h, h_all, FORM_CODES[h_form], grad_h, kernels, gradients,
                           laplacians, flags, dim, dtype)  # fmt: skip


def _checked_request(gradients, laplacians, dtype, kernels, h_form):
    """``(gradients, laplacians, dtype, kernels)`` of an :func:`evaluate` call as tuples, a
    numpy dtype and a list, each checked (ValueError naming the argument)."""
    gradients = validate_names(gradients, GRADIENT_ESTIMATORS, "gradient estimator")
    laplacians = validate_names(laplacians, LAPLACIAN_ESTIMATORS, "laplacian estimator")
    dtype = np.dtype(dtype)
    if dtype not in (np.float64, np.float32):
        raise ValueError(f"dtype must be float64 or float32, got {dtype}")
    kernels = list(kernels)
    if not kernels:
        raise ValueError("at least one kernel is needed")
    if h_form not in FORM_CODES:
        raise ValueError(f"unknown h_form {h_form!r}; allowed: {', '.join(H_FORMS)}")
    return gradients, laplacians, dtype, kernels


def _checked_grad_h(grad_h, gradients, h_form, h_all, n_targets, dim):
    """∇h per target as an (n_targets, d) float64 array (zero where none is given), after
    the checks of ``standard_gradh`` (the gather form; ∇h given where h varies)."""
    if "standard_gradh" in gradients:
        if h_form != "gather":
            raise ValueError(f"standard_gradh is the gather form's correction; h_form must be "
                             f"'gather', got {h_form!r}")  # fmt: skip
        if grad_h is None and h_all is not None:
            raise ValueError("standard_gradh with an h per particle needs grad_h (∇h per "
                             "target, from an adaptive h)")  # fmt: skip
    return (np.zeros((n_targets, dim)) if grad_h is None
            else np.asarray(grad_h, dtype=float).reshape(n_targets, dim))  # fmt: skip


class _Finishing:
    """The outputs every pass finishes into, per kernel and target (in the order the pass
    writes them), and the offsets its finishing reads (:mod:`sphstudy.core.contract`)."""

    def __init__(self, requested, flags, nk, n_targets, dim, dtype):
        self.grad = np.zeros((nk, len(GRADIENT_ESTIMATORS), n_targets, dim), dtype=dtype)
        self.lap = np.zeros((nk, len(LAPLACIAN_ESTIMATORS), n_targets), dtype=dtype)
        self.flag = np.zeros((nk, n_targets), dtype=np.int64)
        self.density = np.zeros((nk, n_targets), dtype=dtype)
        self.cond = np.full((nk, len(CONDITIONED), n_targets), np.nan)
        self.offsets, self.n_row = layout(dim, flags)
        est_off = finishing_offsets(dim, flags)
        # an estimate nobody asked for is not finished, but for a matrix's condition and
        # fallbacks, which every pass that holds its sums records
        for row, (_, _, entry) in enumerate(finishing_entries()):
            if entry not in requested and not entry.inverts:
                est_off[row] = -1
        self.arguments = (est_off, self.offsets.get("S0", -1), condition_limit(dtype),
                          self.grad, self.lap, self.flag, self.cond, self.density)  # fmt: skip

    def slot_offsets(self):
        """Each declared slot's offset in the row (−1 where the pass does not hold it)."""
        return np.array([self.offsets.get(entry.name, -1) for _, entry in all_slots()],
                        dtype=np.int64)  # fmt: skip

    def estimates(self, requested, kernels, gradients, laplacians, count, in_order):
        """The :class:`Estimates` of the requested estimators, put in the targets' order by
        ``in_order``."""
        inverted = {name: any(name in e.inverts for e in requested) for name in CONDITIONED}
        result = Estimates(neighbour_count=in_order(count))
        for ki, kernel in enumerate(kernels):
            label = kernel.label
            result.gradients[label] = {name: in_order(self.grad[ki, ei])
                                       for ei, name in enumerate(GRADIENT_ESTIMATORS)
                                       if name in gradients}  # fmt: skip
            result.laplacians[label] = {name: in_order(self.lap[ki, ei])
                                        for ei, name in enumerate(LAPLACIAN_ESTIMATORS)
                                        if name in laplacians}  # fmt: skip
            result.fallback_flags[label] = in_order(self.flag[ki])
            result.shepard_sum[label] = in_order(self.density[ki])
            result.condition[label] = {name: in_order(self.cond[ki, ci])
                                       for ci, name in enumerate(CONDITIONED) if inverted[name]}
        return result


def _full_estimates(positions, order, vol_s, field_s, target_sorted, target_original, cells,
                    h, h_all, form, grad_h, kernels, gradients, laplacians, flags, dim,
                    dtype):  # fmt: skip
    """The Estimates of a pass that needs more than the basic sums at one h (``flags``), or
    any where h varies: at one h (and no grad-h sum) from the pass specialised for it;
    with an h per particle from the pair-symmetric pass where it takes every group needed
    (:func:`sphstudy.core.general.pair_symmetric_groups`); else from the general pass.

    Arguments as :func:`evaluate` has them after sorting the particles into cell order;
    ``form`` is the h form's code.
    """
    n = positions.shape[0]
    n_targets = target_sorted.shape[0]
    nk = len(kernels)
    requested = [GRADIENTS[e] for e in gradients] + [LAPLACIANS[e] for e in laplacians]
    done = _Finishing(requested, flags, nk, n_targets, dim, dtype)
    if h_all is None and not flags & NEED_DWDH:  # one h: the pass specialised for it,
        out_count = np.zeros(n_targets, dtype=np.int64)  # each target in its own row
        full_pass(kernels, dim, flags, dtype)(
            *sorted_columns(positions, order, dtype), vol_s, field_s,
            target_sorted, target_original, cells.origin, float(cells.cell_size),
            cells.shape, cells.start, cells.reach, dtype.type(h),
            np.ascontiguousarray(grad_h, dtype=dtype), *done.arguments, out_count)  # fmt: skip
        return done.estimates(requested, kernels, gradients, laplacians, out_count,
                              lambda values: values)  # fmt: skip
    pos_s = np.ascontiguousarray(positions[order], dtype=dtype)
    hs = np.full(n, h, dtype=dtype) if h_all is None else h_all[order]
    common = (cells.origin, float(cells.cell_size), cells.shape, cells.start, cells.reach, hs,
              form, np.ascontiguousarray(grad_h[target_original], dtype=dtype),
              *stack_tables(kernels, dim, dtype), flags, done.slot_offsets())  # fmt: skip
    if h_all is not None and set(groups_of(flags)) <= set(pair_symmetric_groups()):
        is_target = np.zeros(n, dtype=np.bool_)
        is_target[target_sorted] = True
        # the sums of every particle (a pair adds to both sides), finished per target after
        acc_p = np.zeros((nk, n, max(done.n_row, 1)), dtype=dtype)
        count = np.zeros(n, dtype=np.int64)
        pair_symmetric_pass()(pos_s, vol_s, field_s, target_sorted, is_target, *common, acc_p,
                              *done.arguments, count)  # fmt: skip
        out_count = count[target_sorted]
    else:
        out_count = np.zeros(n_targets, dtype=np.int64)
        general_pass()(pos_s, vol_s, field_s, target_sorted, *common, done.n_row,
                       *done.arguments, out_count)  # fmt: skip
    # these passes wrote sorted rows
    return done.estimates(requested, kernels, gradients, laplacians, out_count,
                          lambda values: _in_target_order(values, target_original))


def _sorted_by_cell(positions, radius, cells, dtype):
    """``(positions, cells, order, rank)``: the positions in ``dtype``, a cell list of them
    for ``radius`` (``cells`` where it is one, of the same positions and wide enough),
    its permutation to cell order and that permutation's inverse (each particle's place)."""
    if dtype != positions.dtype:
        # bucket the rounded positions the pass will see, so cell indices agree
        positions = positions.astype(dtype)
        cells = None
    if cells is None or cells.radius < radius:
        cells = build_cell_list(positions, radius)
    order = cells.order
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return positions, cells, order, rank


def sorted_columns(positions, order, dtype):
    """The cell-sorted coordinates, one contiguous column per axis, as the specialised
    passes (:mod:`sphstudy.core.passes`) read them."""
    return [np.ascontiguousarray(positions[order, a], dtype=dtype)
            for a in range(positions.shape[1])]  # fmt: skip


def _in_target_order(values, target_original):
    """Per-target ``values`` (first axis) written in sorted-target order, put back in the
    targets' own order; as they are where ``target_original`` is None (already in it)."""
    if target_original is None:
        return values
    out = np.empty_like(values)
    out[target_original] = values
    return out


def _smoothing_lengths(h, n, dtype):
    """``(h, None)`` for one smoothing length (a scalar or a constant array), else
    ``(None, h_all)`` with the (n,) per-particle lengths in ``dtype``.

    A constant array is treated as the scalar it is, so it gives the same bits and
    takes the same (pair-symmetric) pass.
    """
    values = np.asarray(h, dtype=float)
    if values.ndim == 0:
        values = values.reshape(1)
    elif values.shape == (0,) == (n,):  # an empty rank: nothing is evaluated
        return 1.0, None
    elif values.shape != (n,):
        raise ValueError(f"h must be a scalar or one value per particle ({n}), "
                         f"got shape {values.shape}")  # fmt: skip
    if not (values.size and np.all(values > 0) and np.all(np.isfinite(values))):
        bad = values[~((values > 0) & np.isfinite(values))]
        raise ValueError(f"h must be positive and finite, got {bad[:1].tolist() or values}")
    if np.all(values == values[0]):
        return float(values[0]), None
    return None, np.ascontiguousarray(values, dtype=dtype)


def _constant_h_estimates(columns, vol_s, field_s, target_sorted, target_original, cells, h,
                          kernels, gradients, dim, dtype, disorder=False):  # fmt: skip
    """The Estimates of the estimators that need only the basic sums, at one h, from the
    specialised gradient pass (:mod:`sphstudy.core.passes`): one walk for every kernel,
    Σ V ∇W only where a requested finishing reads it (or for ``disorder``, with the
    correction matrix: ``Estimates.disorder``), each target finished in the pass."""
    n_targets = target_sorted.shape[0]
    nk = len(kernels)
    requested = [GRADIENTS[e] for e in gradients]
    done = _Finishing(requested, 0, nk, n_targets, dim, dtype)
    # Σ V ∇W is the basic group's second sum; a finishing that reads only the first (the
    # standard form) lets the pass skip it
    want_s = disorder or any(e.name != "standard" for e in requested)
    out_count = np.zeros(n_targets, dtype=np.int64)
    out_disorder = ((np.zeros((nk, n_targets, dim), dtype=dtype),
                     np.zeros((nk, n_targets, dim, dim), dtype=dtype)) if disorder else ())
    gradient_pass(kernels, dim, want_s, dtype, disorder)(
        *columns, vol_s, field_s, target_sorted, target_original, cells.origin,
        float(cells.cell_size), cells.shape, cells.start, cells.reach, dtype.type(h),
        np.zeros((n_targets, dim), dtype=dtype), *done.arguments, out_count,
        *out_disorder)  # fmt: skip
    result = done.estimates(requested, kernels, gradients, (), out_count, lambda v: v)
    if disorder:
        result.disorder = out_disorder
    return result


def number_density(positions, n_targets, kernel, h, cells=None, dtype=np.float64):
    r"""Σ_c W_ac over all particles c (self included) for the first ``n_targets``.

    Summation volumes are its reciprocal, :math:`V_a = 1/\sum_c W_{ac}`.
    """
    ones = np.ones(positions.shape[0], dtype=dtype)
    zero_field = np.zeros(positions.shape[0], dtype=dtype)
    est = evaluate(positions, n_targets, ones, zero_field, [kernel], h,
                   gradients=("shepard",), cells=cells, dtype=dtype)  # fmt: skip
    return est.shepard_sum[kernel.label]


# ------------------------------------------------------------------ disorder sums
@nb.njit(cache=True)
def _disorder_pass(
    pos, vol, targets, origin, cell_size, shape, start, reach, hs,
    kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
    out_zeroth, out_matrix, out_nearest,
):  # fmt: skip
    """Σ_b V_b ∇W_ab, Σ_b V_b ∇W_ab ⊗ (x_b − x_a) per kernel, and min_b r_ab, in one walk.

    Gather form (h_a at target a).  The nearest distance is over the other particles within
    the largest support (coincident ones give 0), inf where there is none.
    """
    dim = pos.shape[1]
    nk = kinds.shape[0]
    wscale = np.empty(nk, dtype=pos.dtype)
    gscale = np.empty(nk, dtype=pos.dtype)
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    x = np.zeros(3, dtype=pos.dtype)
    for t in range(targets.shape[0]):
        ia = targets[t]
        r2max, inv_h = target_scales(kappas, norms, hs[ia], dim, wscale, gscale)
        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, ranges)
        nearest = np.inf
        for run in range(n_runs):
            for jb in range(ranges[run, 0], ranges[run, 1]):
                if jb == ia:
                    continue
                r2 = 0.0
                for i in range(dim):
                    x[i] = pos[ia, i] - pos[jb, i]
                    r2 += x[i] * x[i]
                if r2 >= r2max:
                    continue
                nearest = min(nearest, r2)
                if r2 == 0.0:
                    continue
                r = math.sqrt(r2)
                q = r * inv_h
                for k in range(nk):
                    if q >= kappas[k]:
                        continue
                    f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
                    scale = vol[k, jb] * gscale[k] * df / r  # V_b ∇W_ab = scale · x
                    for i in range(dim):
                        out_zeroth[k, t, i] += scale * x[i]
                        for j in range(dim):
                            out_matrix[k, t, i, j] -= scale * x[i] * x[j]
        out_nearest[t] = math.sqrt(nearest)


def disorder_sums(positions, n_targets, volumes, kernels, h, cells=None, dtype=np.float64):
    r"""The sums of the disorder statistics for the first ``n_targets`` particles, one walk.

    Returns ``(zeroth, matrix, nearest)``: :math:`\sum_b V_b\nabla W_{ab}` (n_kernels,
    n_targets, d), the correction matrix :math:`M_a = \sum_b V_b \nabla W_{ab}\otimes
    (\mathbf x_b - \mathbf x_a)` (n_kernels, n_targets, d, d) — the same sums the
    ``standard`` estimate of A = 1 and the ``difference`` estimates of A = x_j give —
    and the nearest-neighbour distance (n_targets,).  ``h`` and ``volumes`` as in
    :func:`evaluate`.
    """
    dtype = np.dtype(dtype)
    positions = np.asarray(positions)
    n, dim = positions.shape
    kernels = list(kernels)
    h, h_all = _smoothing_lengths(h, n, dtype)
    volumes = np.broadcast_to(np.asarray(volumes, dtype=dtype), (len(kernels), n))
    radius = max(k.kappa for k in kernels) * (h if h_all is None else float(h_all.max()))
    positions, cells, order, rank = _sorted_by_cell(positions, radius, cells, dtype)
    targets = rank[:n_targets]
    nk = len(kernels)
    zeroth = np.zeros((nk, n_targets, dim), dtype=dtype)
    matrix = np.zeros((nk, n_targets, dim, dim), dtype=dtype)
    nearest = np.empty(n_targets)
    if h_all is None:  # one h: the pass specialised for these kernels, in cell order
        walk = np.sort(targets)
        columns = sorted_columns(positions, order, dtype)
        grid = (walk, order[walk], cells.origin, float(cells.cell_size), cells.shape,
                cells.start, cells.reach, dtype.type(h))  # fmt: skip
        sums = disorder_pass(kernels, dim, dtype)
        sums(*columns, np.ascontiguousarray(volumes[:, order]), *grid, zeroth, matrix)
        return zeroth, matrix, _nearest_at_one_h(columns, rank, grid, kernels, dim, dtype)
    _disorder_pass(
        np.ascontiguousarray(positions[order], dtype=dtype),
        np.ascontiguousarray(volumes[:, order]), targets,
        cells.origin, float(cells.cell_size), cells.shape, cells.start, cells.reach,
        np.full(n, h, dtype=dtype) if h_all is None else h_all[order],
        *stack_tables(kernels, dim, dtype), zeroth, matrix, nearest,
    )  # fmt: skip
    return zeroth, matrix, nearest


def nearest_distances(positions, n_targets, kernels, h, cells=None, dtype=np.float64):
    """The nearest-neighbour distance of the first ``n_targets`` particles at one h, as
    :func:`disorder_sums` returns it, without its sums (where a gradient pass added them,
    ``evaluate(..., disorder=True)``)."""
    dtype = np.dtype(dtype)
    positions = np.asarray(positions)
    n, dim = positions.shape
    h, h_all = _smoothing_lengths(h, n, dtype)  # a constant array is the scalar it is
    if h_all is not None:
        raise ValueError("nearest_distances is the one-h walk; with an h per particle, "
                         "disorder_sums gives the nearest distance")  # fmt: skip
    radius = max(k.kappa for k in kernels) * float(h)
    positions, cells, order, rank = _sorted_by_cell(positions, radius, cells, dtype)
    walk = np.sort(rank[:n_targets])
    grid = (walk, order[walk], cells.origin, float(cells.cell_size), cells.shape, cells.start,
            cells.reach, dtype.type(h))  # fmt: skip
    return _nearest_at_one_h(sorted_columns(positions, order, dtype), rank, grid, list(kernels),
                             dim, dtype)  # fmt: skip


def _nearest_at_one_h(columns, rank, grid, kernels, dim, dtype):
    """The nearest-distance walk (:func:`~sphstudy.core.passes.nearest_pass`) within the
    largest support of ``kernels``, targets in ``grid``."""
    closest = nearest_pass(dim, dtype)
    walk, slots, origin, cell_size, shape, start, reach, h = grid
    n = columns[0].shape[0]
    nearest = np.empty(walk.shape[0])
    kappa_max = max(k.kappa for k in kernels)
    radius = kappa_max * float(h)
    kappa = dtype.type(kappa_max)
    # the nearest particle is searched first within 1.5 mean spacings (a few rows of
    # cells), and within the whole support only for targets with none that close; each
    # radius rounded as a pass of these kernels rounds κ h, in the working dtype
    spacing = (np.prod(np.asarray(shape[:dim]) * cell_size) / max(n, 1)) ** (1 / dim)
    small = min(1.0, 1.5 * spacing / radius)
    closest(*columns, *grid[:-1], kappa * dtype.type(h * small), nearest)
    far = np.flatnonzero(~np.isfinite(nearest))  # original indices, which are the slots
    if small < 1.0 and far.size:
        closest(*columns, rank[far], far, *grid[2:-1], kappa * h, nearest)
    return nearest
