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

# the pass contract: the need bits, the scratch layout and the finishing step, which the
# generated passes of sphstudy.core.passes share
from sphstudy.core.contract import (
    NEED_DWDH,
    NEED_LAP_B,
    NEED_LAP_C,
    NEED_MATRIX,
    NEED_RK,
    NEED_SHEPARD,
    WORK_SHAPE,
    condition_limit,
    finish_target,
    need_flags,
    scratch_layout,
    sym_pairs,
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
from sphstudy.core.kernels import KIND_GAUSSIAN
from sphstudy.core.neighbours import CellList, build_cell_list, candidate_ranges
from sphstudy.core.passes import disorder_pass, full_pass, gradient_pass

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
    "kernel_f_df",
    "stack_tables",
    "validate_names",
]

# the passes' code of each h_form (its index in the registry)
_FORM_CODES = {name: code for code, name in enumerate(H_FORMS)}
_GATHER, _SCATTER, _MEAN_H, _MEAN_KERNEL = (_FORM_CODES[f] for f in
                                            ("gather", "scatter", "mean_h", "mean_kernel"))


# ------------------------------------------------------------------ small helpers
@nb.njit(cache=True, inline="always")
def kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef):
    """Unnormalised shape f(q) and f'(q) of kernel k (q < kappa assumed), from the tables
    of :func:`stack_tables`: the piece's Taylor polynomial about its centre by Horner's rule
    (highest degree first), or the truncated Gaussian's closed form."""
    if kinds[k] == KIND_GAUSSIAN:  # exp(−q²), no table
        e = math.exp(-q * q)
        return e, -2.0 * q * e
    p = 0
    while p < npieces[k] - 1 and q >= edges[k, p + 1]:
        p += 1
    u = q - centres[k, p]
    f = coef[k, p, coef.shape[2] - 1]
    df = dcoef[k, p, dcoef.shape[2] - 1]
    for i in range(coef.shape[2] - 2, -1, -1):
        f = f * u + coef[k, p, i]
        df = df * u + dcoef[k, p, i]
    return f, df


@nb.njit(cache=True, inline="always")
def _target_scales(kappas, norms, h, dim, wscale, gscale):
    """(κ_max h)² and 1/h; σ_d/h^d (for W) and σ_d/h^(d+1) (for ∇W) per kernel, written
    into ``wscale`` and ``gscale`` in their dtype (no allocation: it runs per target)."""
    rmax = 0.0
    for k in range(kappas.shape[0]):
        rmax = max(rmax, kappas[k] * h)
    inv_h = 1.0 / h
    for k in range(kappas.shape[0]):
        wscale[k] = norms[k] * inv_h**dim
        gscale[k] = norms[k] * inv_h ** (dim + 1)
    return rmax * rmax, inv_h


@nb.njit(cache=True, inline="always")
def _support_h(form, h_own, h_other):
    """The h whose κh bounds a pair's support seen from the particle with ``h_own``."""
    if form == _GATHER:
        return h_own
    if form == _SCATTER:
        return h_other
    if form == _MEAN_H:
        return 0.5 * (h_own + h_other)
    return max(h_own, h_other)  # mean_kernel: either side's kernel may reach


@nb.njit(cache=True, inline="always")
def _power(x, p):
    """x**p for a small integer p by repeated multiplication (no call to pow)."""
    out = x
    for _ in range(p - 1):
        out = out * x
    return out


# ------------------------------------------------------------------ the fused pass
@nb.njit(cache=True)
def _fused_pass(
    pos, vol, field, targets, origin, cell_size, shape, start, reach, hs, form, grad_h,
    kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
    want_grad, want_lap, flags, cond_limit,
    out_grad, out_lap, out_flag, out_cond, out_density, out_count,
):  # fmt: skip
    """The general pass (module notes); ``form`` is the h_form's code, ``grad_h`` ∇h per
    target (read by ``standard_gradh`` only)."""
    n_targets = targets.shape[0]
    dim = pos.shape[1]
    nk = kinds.shape[0]
    ns = dim * (dim + 1) // 2
    # offsets of each accumulated sum in a kernel's scratch row
    layout = scratch_layout(dim)
    oG, oG1, oS0, oF0, oM, om1, om2, oT, oF1, oH, oB, oEK, oPK, oRK, oQ, oDH, n_acc = layout
    acc = np.zeros((nk, n_acc), dtype=pos.dtype)
    # the registry's needs are complete (rk1 and the corrected Laplacian name the matrix)
    need_shep = (flags & NEED_SHEPARD) != 0
    need_mat = (flags & NEED_MATRIX) != 0
    need_rk = (flags & NEED_RK) != 0
    need_lb = (flags & NEED_LAP_B) != 0
    need_lc = (flags & NEED_LAP_C) != 0
    need_dh = (flags & NEED_DWDH) != 0
    pk, pl = sym_pairs(dim)
    # per-particle scales for the forms that evaluate a kernel at the neighbour's h, written
    # as _target_scales writes the target's, so that one h for all gives the gather bits
    n_all = pos.shape[0]
    kappa_max = 0.0
    h_max = 0.0
    for k in range(nk):
        kappa_max = max(kappa_max, kappas[k])
    n_pp = n_all if form != _GATHER else 0
    # 1/h in float64, as _target_scales has the target's (1.0 / h is float64 in numba)
    inv_hs = np.empty(n_pp, dtype=np.float64)
    pws = np.empty((nk, n_pp), dtype=pos.dtype)
    pgs = np.empty((nk, n_pp), dtype=pos.dtype)
    for i in range(n_pp):
        h_max = max(h_max, hs[i])
        inv_hs[i] = 1.0 / hs[i]
        for k in range(nk):
            pws[k, i] = norms[k] * inv_hs[i] ** dim
            pgs[k, i] = norms[k] * inv_hs[i] ** (dim + 1)
    # gather form: every kernel of target a is evaluated at the target's own h_a
    wscale = np.empty(nk, dtype=pos.dtype)
    gscale = np.empty(nk, dtype=pos.dtype)
    x = np.zeros(3, dtype=pos.dtype)
    gw = np.zeros(3, dtype=pos.dtype)
    mu = np.zeros(6, dtype=pos.dtype)
    kvec = np.zeros(6, dtype=pos.dtype)
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    work = np.zeros(WORK_SHAPE, dtype=pos.dtype)  # the finishing step's scratch
    zero = acc[0, 0]  # 0 in the working dtype
    for t in range(n_targets):
        ia = targets[t]
        acc[:, :] = 0.0
        a_val = field[ia]
        ha = hs[ia]
        r2max, inv_h = _target_scales(kappas, norms, ha, dim, wscale, gscale)
        if form != _GATHER:  # a neighbour's h may widen the pair's support
            r2max = max(r2max, (kappa_max * h_max) ** 2)
        count = 0
        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, ranges)
        xa0 = pos[ia, 0]
        xa1 = pos[ia, 1] if dim > 1 else pos[ia, 0]
        xa2 = pos[ia, 2] if dim > 2 else pos[ia, 0]
        # one walk per kernel: the always-needed sums live in registers
        for k in range(nk):
            kappa_k = kappas[k]
            zero = acc[k, oG]  # 0 in the working dtype
            g0 = zero
            g1 = zero
            g2 = zero
            s0 = zero
            s1 = zero
            s2 = zero
            for run in range(n_runs):
                for jb in range(ranges[run, 0], ranges[run, 1]):
                    # scalars first: most candidates are rejected by the distance test
                    x0 = xa0 - pos[jb, 0]
                    r2 = x0 * x0
                    x1 = zero
                    x2 = zero
                    if dim > 1:
                        x1 = xa1 - pos[jb, 1]
                        r2 += x1 * x1
                    if dim > 2:
                        x2 = xa2 - pos[jb, 2]
                        r2 += x2 * x2
                    if r2 >= r2max:
                        continue
                    if form != _GATHER:  # the pair's own support (largest kernel)
                        if r2 >= (kappa_max * _support_h(form, ha, hs[jb])) ** 2:
                            continue
                    x[0] = x0
                    x[1] = x1
                    x[2] = x2
                    if k == 0:
                        count += 1
                    r = math.sqrt(r2)
                    q = r * inv_h
                    if form == _GATHER:
                        if q >= kappa_k:
                            continue
                        f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
                        w = wscale[k] * f
                        dwdr = gscale[k] * df
                    elif form == _MEAN_KERNEL:  # ½[W(h_a) + W(h_b)], each side where it reaches
                        w = zero
                        dwdr = zero
                        qb = r * inv_hs[jb]
                        if q >= kappa_k and qb >= kappa_k:
                            continue
                        if q < kappa_k:
                            f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef,
                                                 dcoef)  # fmt: skip
                            w += wscale[k] * f
                            dwdr += gscale[k] * df
                        if qb < kappa_k:
                            f, df = kernel_f_df(qb, k, kinds, npieces, edges, centres, coef,
                                                 dcoef)  # fmt: skip
                            w += pws[k, jb] * f
                            dwdr += pgs[k, jb] * df
                        w *= 0.5
                        dwdr *= 0.5
                    else:  # one kernel at h_b (scatter) or at h_ab = (h_a + h_b)/2
                        if form == _SCATTER:
                            ih = inv_hs[jb]
                            ws = pws[k, jb]
                            gs = pgs[k, jb]
                        elif hs[jb] == ha:  # the target's own scales: gather's bits
                            ih = inv_h
                            ws = wscale[k]
                            gs = gscale[k]
                        else:
                            ih = 1.0 / (0.5 * (ha + hs[jb]))
                            ws = norms[k] * _power(ih, dim)
                            gs = ws * ih
                        qp = r * ih
                        if qp >= kappa_k:
                            continue
                        f, df = kernel_f_df(qp, k, kinds, npieces, edges, centres, coef, dcoef)
                        w = ws * f
                        dwdr = gs * df
                    inv_r = 1.0 / r if r > 0.0 else 0.0
                    b_val = field[jb]
                    v = vol[k, jb]
                    scale = dwdr * inv_r
                    gw[0] = scale * x0
                    gw[1] = scale * x1
                    gw[2] = scale * x2
                    vb = v * b_val
                    g0 += vb * gw[0]
                    s0 += v * gw[0]
                    if dim > 1:
                        g1 += vb * gw[1]
                        s1 += v * gw[1]
                    if dim > 2:
                        g2 += vb * gw[2]
                        s2 += v * gw[2]
                    if need_dh:  # ∂W/∂h_a = −(d W + q σ h^-d w'(q)) / h_a (gather form)
                        acc[k, oDH] -= vb * inv_h * (dim * w + q * wscale[k] * df)
                    if need_shep:
                        acc[k, oS0] += v * w
                        acc[k, oF0] += v * b_val * w
                    if need_mat:
                        for i in range(dim):
                            for j in range(dim):
                                acc[k, oM + i * dim + j] -= v * gw[i] * x[j]
                    if need_rk:
                        for i in range(dim):
                            acc[k, om1 + i] += v * x[i] * w
                            acc[k, oF1 + i] += v * b_val * x[i] * w
                            for j in range(dim):
                                acc[k, om2 + i * dim + j] += v * x[i] * x[j] * w
                                acc[k, oH + i * dim + j] += v * b_val * x[i] * gw[j]
                                vxx = v * x[i] * x[j]
                                for g in range(dim):
                                    acc[k, oT + (i * dim + j) * dim + g] += vxx * gw[g]
                    if r > 0.0 and (need_lb or need_lc):
                        psi = 2.0 * dwdr * inv_r
                        if need_lb:
                            acc[k, oB] += v * (a_val - b_val) * psi
                        if need_lc:
                            for m in range(ns):
                                kvec[m] = psi * x[pk[m]] * x[pl[m]] * inv_r * inv_r
                                if pk[m] == pl[m]:
                                    mu[m] = 0.5 * x[pk[m]] * x[pl[m]]
                                else:
                                    mu[m] = x[pk[m]] * x[pl[m]]
                            for m in range(ns):
                                acc[k, oEK + m] += v * (b_val - a_val) * kvec[m]
                                for i in range(dim):
                                    acc[k, oPK + m * dim + i] -= v * x[i] * kvec[m]
                                    acc[k, oQ + m * dim + i] += v * mu[m] * gw[i]
                                for n2 in range(ns):
                                    acc[k, oRK + m * ns + n2] += v * kvec[m] * mu[n2]
            acc[k, oG] = g0
            acc[k, oG1] = s0
            if dim > 1:
                acc[k, oG + 1] = g1
                acc[k, oG1 + 1] = s1
            if dim > 2:
                acc[k, oG + 2] = g2
                acc[k, oG1 + 2] = s2
        out_count[t] = count
        # ---------------------------------------------------------- finish per kernel
        finish_target(acc, t, a_val, grad_h, dim, flags, want_grad, want_lap, cond_limit, pk,
                      pl, work, out_grad, out_lap, out_flag, out_cond, out_density)


# ------------------------------------------------------------------ the basic pass, h varying
@nb.njit(cache=True, inline="always")
def _side_scale(r, h, inv_h, gscale, kappa_k, k, kinds, npieces, edges, centres, coef, dcoef):
    """∂W/∂r / r of kernel k at smoothing length h (0 beyond its support), in r's dtype."""
    if r >= kappa_k * h:
        return r - r
    f, df = kernel_f_df(r * inv_h, k, kinds, npieces, edges, centres, coef, dcoef)
    return gscale * df / r if r > 0 else r - r  # coincident: ∇W(0) = 0 by symmetry


@nb.njit(cache=True, inline="always")
def _side_terms(r, h, inv_h, gscale, wscale, kappa_k, k, dim, kinds, npieces, edges, centres,
                coef, dcoef):  # fmt: skip
    """:func:`_side_scale` and ∂W/∂h = −(d W + q σ h^-d w'(q)) / h from one kernel value.

    Kept apart from :func:`_side_scale` on purpose: one helper for both, its ∂W/∂h unused
    outside ``standard_gradh``, measured 3–5% slower in the varied pass (A/B in one run).
    """
    if r >= kappa_k * h:
        return r - r, r - r
    q = r * inv_h
    f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
    return (gscale * df / r if r > 0 else r - r), -wscale * inv_h * (dim * f + q * df)


@nb.njit(cache=True)
def _basic_pass_varied(
    pos, vol, field, targets, is_target, origin, cell_size, shape, start, reach, hs, form,
    kinds, kappas, npieces, edges, centres, coef, dcoef, norms,
    want_dh, out_g, out_s, out_count, out_dh,
):  # fmt: skip
    """:func:`_basic_pass` with an h per particle in one of the h forms, each pair visited once.

    Seen from a, a pair's kernel is the form's (``gather``: h_a; ``scatter``: h_b;
    ``mean_h``: h_ab; ``mean_kernel``: ½[W(h_a) + W(h_b)]); seen from b, the same
    form with a and b exchanged.  The symmetrised forms are the same from both sides
    (∇W_ba = −∇W_ab, one evaluation per pair); gather and scatter evaluate the kernel
    on each side at that side's h (once where the two are equal).  A candidate counts
    for a side within that side's support.  The walk, the distance test and the loads
    of a pair are shared, which is what the symmetry saves.  Same outputs and
    conventions as :func:`_basic_pass`.  ``want_dh`` (gather form only) also gives
    ``out_dh`` (nk, n) = Σ_b V_b A_b ∂W_ab/∂h_a, self included, for ``standard_gradh``.
    """
    n_targets = targets.shape[0]
    n, dim = pos.shape
    nk = kinds.shape[0]
    kappa_max = 0.0
    for k in range(nk):
        kappa_max = max(kappa_max, kappas[k])
    inv_h = np.empty(n, dtype=pos.dtype)
    gscale = np.empty((nk, n), dtype=pos.dtype)
    wscale = np.empty((nk, n), dtype=pos.dtype)
    h_max = 0.0
    for i in range(n):
        h_max = max(h_max, hs[i])
        inv_h[i] = 1.0 / hs[i]
        for k in range(nk):
            gscale[k, i] = norms[k] * inv_h[i] ** (dim + 1)
            wscale[k, i] = norms[k] * inv_h[i] ** dim
    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)
    symmetric_form = form == _MEAN_H or form == _MEAN_KERNEL
    for t in range(n_targets):
        ia = targets[t]
        ha = hs[ia]
        a_val = field[ia]
        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, ranges)
        xa0 = pos[ia, 0]
        xa1 = pos[ia, 1] if dim > 1 else pos[ia, 0]
        xa2 = pos[ia, 2] if dim > 2 else pos[ia, 0]
        # no pair's support exceeds κ max(h_a, h_b): a bound that rejects the far candidates
        # before their h is loaded (most candidates of a cell walk are rejected)
        r2_any = (kappa_max * max(ha, h_max)) ** 2
        for k in range(nk):
            kappa_k = kappas[k]
            va = vol[k, ia]
            vaa = va * a_val
            zero = xa0 * 0.0
            g0 = zero
            g1 = zero
            g2 = zero
            s0 = zero
            s1 = zero
            s2 = zero
            dh = zero
            if want_dh:  # the self term: ∂W(0, h_a)/∂h_a = −d W(0)/h_a
                f0, _ = kernel_f_df(0.0, k, kinds, npieces, edges, centres, coef, dcoef)
                dh = -va * a_val * wscale[k, ia] * inv_h[ia] * dim * f0
            count = 1  # self
            for run in range(n_runs):
                for jb in range(ranges[run, 0], ranges[run, 1]):
                    both = is_target[jb]
                    if both and jb <= ia:
                        continue  # self, or a pair already taken from jb's side
                    x0 = xa0 - pos[jb, 0]
                    r2 = x0 * x0
                    x1 = zero
                    x2 = zero
                    if dim > 1:
                        x1 = xa1 - pos[jb, 1]
                        r2 += x1 * x1
                    if dim > 2:
                        x2 = xa2 - pos[jb, 2]
                        r2 += x2 * x2
                    if r2 >= r2_any:
                        continue
                    hb = hs[jb]
                    # the h that sets each side's support (the same for the symmetric forms)
                    h_a_side = _support_h(form, ha, hb)
                    h_b_side = _support_h(form, hb, ha)
                    reach_a = r2 < (kappa_max * h_a_side) ** 2
                    reach_b = both and r2 < (kappa_max * h_b_side) ** 2
                    if not (reach_a or reach_b):
                        continue
                    if k == 0:
                        if reach_a:
                            count += 1
                        if reach_b:
                            out_count[jb] += 1
                    r = math.sqrt(r2)
                    if form == _MEAN_H and hb != ha:
                        ih = 1.0 / h_a_side
                        scale_a = _side_scale(r, h_a_side, ih, norms[k] * _power(ih, dim + 1),
                                              kappa_k, k, kinds, npieces, edges, centres, coef,
                                              dcoef)  # fmt: skip
                    elif form == _MEAN_KERNEL:
                        scale_a = 0.5 * (
                            _side_scale(r, ha, inv_h[ia], gscale[k, ia], kappa_k, k, kinds,
                                        npieces, edges, centres, coef, dcoef)
                            + _side_scale(r, hb, inv_h[jb], gscale[k, jb], kappa_k, k, kinds,
                                          npieces, edges, centres, coef, dcoef))  # fmt: skip
                    elif want_dh:  # (gather only) the grad-h term from the same kernel value
                        scale_a, dwdh_a = _side_terms(r, ha, inv_h[ia], gscale[k, ia],
                                                      wscale[k, ia], kappa_k, k, dim, kinds,
                                                      npieces, edges, centres, coef,
                                                      dcoef)  # fmt: skip
                        dh += vol[k, jb] * field[jb] * dwdh_a
                    else:  # the kernel at the h of a's side: a's own (gather, or h_ab = h_a) or b's
                        ja = jb if form == _SCATTER else ia
                        scale_a = _side_scale(r, hs[ja], inv_h[ja], gscale[k, ja], kappa_k, k,
                                              kinds, npieces, edges, centres, coef,
                                              dcoef)  # fmt: skip
                    g0 += vol[k, jb] * field[jb] * scale_a * x0
                    s0 += vol[k, jb] * scale_a * x0
                    g1 += vol[k, jb] * field[jb] * scale_a * x1
                    s1 += vol[k, jb] * scale_a * x1
                    g2 += vol[k, jb] * field[jb] * scale_a * x2
                    s2 += vol[k, jb] * scale_a * x2
                    if both:
                        scale_b = scale_a
                        if want_dh:  # (gather only) b's own h, its kernel value once
                            dwdh_b = dwdh_a
                            if hb != ha:
                                scale_b, dwdh_b = _side_terms(r, hb, inv_h[jb], gscale[k, jb],
                                                              wscale[k, jb], kappa_k, k, dim,
                                                              kinds, npieces, edges, centres,
                                                              coef, dcoef)  # fmt: skip
                            out_dh[k, jb] += vaa * dwdh_b
                        elif not symmetric_form and hb != ha:  # equal h: a's side serves b
                            jo = jb if form == _GATHER else ia
                            scale_b = _side_scale(r, hs[jo], inv_h[jo], gscale[k, jo], kappa_k,
                                                  k, kinds, npieces, edges, centres, coef,
                                                  dcoef)  # fmt: skip
                        # seen from b: ∇_b W(x_b − x_a) = −scale_b · (x_a − x_b)
                        out_g[k, jb, 0] -= vaa * scale_b * x0
                        out_s[k, jb, 0] -= va * scale_b * x0
                        if dim > 1:
                            out_g[k, jb, 1] -= vaa * scale_b * x1
                            out_s[k, jb, 1] -= va * scale_b * x1
                        if dim > 2:
                            out_g[k, jb, 2] -= vaa * scale_b * x2
                            out_s[k, jb, 2] -= va * scale_b * x2
            if k == 0:
                out_count[ia] += count
            out_g[k, ia, 0] += g0
            out_s[k, ia, 0] += s0
            if want_dh:
                out_dh[k, ia] += dh
            if dim > 1:
                out_g[k, ia, 1] += g1
                out_s[k, ia, 1] += s1
            if dim > 2:
                out_g[k, ia, 2] += g2
                out_s[k, ia, 2] += s2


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


def stack_tables(kernels, dim, dtype):
    """The piecewise tables of ``kernels`` in dimension ``dim``, padded to one shape and
    stacked per kernel, in the order the run-time-table passes take them (and
    :func:`kernel_f_df` reads them): ``(kinds, kappas, npieces, edges, centres, coef,
    dcoef, norms)``, floats in ``dtype``.  A shorter table's edges past its last piece are
    its κ, and its coefficients zero."""
    tables = [k.table(dim, dtype) for k in kernels]
    nk = len(tables)
    max_p = max(t.coef.shape[0] for t in tables)
    max_c = max(t.coef.shape[1] for t in tables)
    kinds = np.array([t.kind for t in tables], dtype=np.int64)
    kappas = np.array([t.kappa for t in tables], dtype=dtype)
    npieces = np.array([t.coef.shape[0] for t in tables], dtype=np.int64)
    edges = np.zeros((nk, max_p + 1), dtype=dtype)
    centres = np.zeros((nk, max_p), dtype=dtype)
    coef = np.zeros((nk, max_p, max_c), dtype=dtype)
    dcoef = np.zeros((nk, max_p, max_c), dtype=dtype)
    for i, t in enumerate(tables):
        p, c = t.coef.shape
        edges[i, : p + 1] = t.edges
        edges[i, p + 1 :] = t.kappa
        centres[i, :p] = t.centres
        coef[i, :p, :c] = t.coef
        dcoef[i, :p, :c] = t.dcoef
    norms = np.array([t.norm for t in tables], dtype=dtype)
    return kinds, kappas, npieces, edges, centres, coef, dcoef, norms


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
    # only Σ V A ∇W and Σ V ∇W are needed (and, where h varies in the gather form, the
    # grad-h sum): the pair-symmetric pass
    if flags == 0 or (flags == NEED_DWDH and h_all is not None and h_form == "gather"):
        return _basic_estimates(positions, order, vol_s, field_s, target_sorted,
                                target_original, cells,
                                h if h_all is None else h_all[order], kernels, gradients, dim,
                                dtype, _FORM_CODES[h_form], grad_h[target_original],
                                disorder)  # fmt: skip
    return _full_estimates(positions, order, vol_s, field_s, target_sorted, target_original,
                           cells, h, h_all, _FORM_CODES[h_form], grad_h, kernels, gradients,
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
    if h_form not in _FORM_CODES:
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


def _full_estimates(positions, order, vol_s, field_s, target_sorted, target_original, cells,
                    h, h_all, form, grad_h, kernels, gradients, laplacians, flags, dim,
                    dtype):  # fmt: skip
    """The Estimates of a pass that needs more than the basic sums (``flags``): at one h
    (and no grad-h sum) from the pass specialised for it, else from :func:`_fused_pass`.

    Arguments as :func:`evaluate` has them after sorting the particles into cell order;
    ``form`` is the h form's code.
    """
    n = positions.shape[0]
    n_targets = target_sorted.shape[0]
    want_grad = np.array([e in gradients for e in GRADIENT_ESTIMATORS])
    want_lap = np.array([e in laplacians for e in LAPLACIAN_ESTIMATORS])
    nk = len(kernels)
    out_grad = np.zeros((nk, len(GRADIENT_ESTIMATORS), n_targets, dim), dtype=dtype)
    out_lap = np.zeros((nk, len(LAPLACIAN_ESTIMATORS), n_targets), dtype=dtype)
    out_flag = np.zeros((nk, n_targets), dtype=np.int64)
    out_density = np.zeros((nk, n_targets), dtype=dtype)
    out_cond = np.full((nk, len(CONDITIONED), n_targets), np.nan)
    out_count = np.zeros(n_targets, dtype=np.int64)
    specialised = h_all is None and not flags & NEED_DWDH
    if specialised:  # one h: the pass specialised for it, writing each target in its row
        pk, pl = sym_pairs(dim)
        full_pass(kernels, dim, flags, dtype)(
            *sorted_columns(positions, order, dtype), vol_s, field_s,
            target_sorted, target_original, cells.origin, float(cells.cell_size),
            cells.shape, cells.start, cells.reach, dtype.type(h),
            np.ascontiguousarray(grad_h, dtype=dtype), flags, want_grad, want_lap,
            condition_limit(dtype), pk, pl, out_grad, out_lap, out_flag, out_cond,
            out_density, out_count)  # fmt: skip
    else:
        _fused_pass(
            np.ascontiguousarray(positions[order], dtype=dtype), vol_s, field_s, target_sorted,
            cells.origin, float(cells.cell_size), cells.shape, cells.start, cells.reach,
            np.full(n, h, dtype=dtype) if h_all is None else h_all[order],
            form, np.ascontiguousarray(grad_h[target_original], dtype=dtype),
            *stack_tables(kernels, dim, dtype), want_grad, want_lap, flags,
            condition_limit(dtype), out_grad, out_lap, out_flag, out_cond, out_density,
            out_count,
        )  # fmt: skip

    # the general pass wrote sorted rows; the specialised one, each target's own
    def in_order(values):
        return _in_target_order(values, None if specialised else target_original)

    requested = [GRADIENTS[e] for e in gradients] + [LAPLACIANS[e] for e in laplacians]
    inverted = {name: any(name in e.inverts for e in requested) for name in CONDITIONED}
    result = Estimates(neighbour_count=in_order(out_count))
    for ki, kernel in enumerate(kernels):
        label = kernel.label
        result.gradients[label] = {name: in_order(out_grad[ki, ei])
                                   for ei, name in enumerate(GRADIENT_ESTIMATORS)
                                   if name in gradients}  # fmt: skip
        result.laplacians[label] = {name: in_order(out_lap[ki, ei])
                                    for ei, name in enumerate(LAPLACIAN_ESTIMATORS)
                                    if name in laplacians}  # fmt: skip
        result.fallback_flags[label] = in_order(out_flag[ki])
        result.shepard_sum[label] = in_order(out_density[ki])
        result.condition[label] = {name: in_order(out_cond[ki, ci])
                                   for ci, name in enumerate(CONDITIONED) if inverted[name]}
    return result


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


def _basic_estimates(positions, order, vol_s, field_s, target_sorted, target_original, cells,
                     h, kernels, gradients, dim, dtype, form, grad_h, disorder=False):  # fmt: skip
    """Standard, difference, symmetric (and grad-h) gradients: at one h from the pass
    specialised for it, else from the pair-symmetric pass.

    ``h`` is one smoothing length (every form is the same), or one per (cell-sorted)
    particle for the pass that evaluates each pair in the h form coded ``form``;
    ``grad_h`` is ∇h per target in sorted-target order (read by ``standard_gradh``).
    """
    if np.ndim(h) == 0:
        return _constant_h_estimates(sorted_columns(positions, order, dtype), vol_s, field_s,
                                     target_sorted, target_original, cells, h, kernels,
                                     gradients, dim, dtype, disorder)  # fmt: skip
    pos_s = np.ascontiguousarray(positions[order], dtype=dtype)
    n = pos_s.shape[0]
    nk = len(kernels)
    is_target = np.zeros(n, dtype=np.bool_)
    is_target[target_sorted] = True
    out_g = np.zeros((nk, n, dim), dtype=dtype)
    out_s = np.zeros((nk, n, dim), dtype=dtype)
    out_count = np.zeros(n, dtype=np.int64)
    common = (pos_s, vol_s, field_s, target_sorted, is_target, cells.origin,
              float(cells.cell_size), cells.shape, cells.start, cells.reach)  # fmt: skip
    want_dh = "standard_gradh" in gradients  # (routed here with a varying h only)
    out_dh = np.zeros((nk, n if want_dh else 0), dtype=dtype)
    _basic_pass_varied(*common, h, form, *stack_tables(kernels, dim, dtype), want_dh,
                       out_g, out_s, out_count, out_dh)  # fmt: skip
    dh = out_dh[:, target_sorted] if want_dh else None
    return _gradient_forms(out_g[:, target_sorted], out_s[:, target_sorted],
                           out_count[target_sorted], field_s[target_sorted], dh, grad_h,
                           target_original, kernels, gradients, dim, dtype)  # fmt: skip


def _constant_h_estimates(columns, vol_s, field_s, target_sorted, target_original, cells, h,
                          kernels, gradients, dim, dtype, disorder=False):  # fmt: skip
    """Standard, difference and symmetric gradients at one h from the specialised pass
    (:mod:`sphstudy.core.passes`): one walk for every kernel, Σ V ∇W only when asked for (or
    for ``disorder``, with the correction matrix: ``Estimates.disorder``)."""
    n_targets = target_sorted.shape[0]
    nk = len(kernels)
    want_forms = any(name in gradients for name in ("difference", "symmetric"))
    want_s = disorder or want_forms
    out_g = np.zeros((nk, n_targets, dim), dtype=dtype)
    out_s = np.zeros((nk, n_targets if want_s else 0, dim), dtype=dtype)
    out_count = np.zeros(n_targets, dtype=np.int64)
    out_m = (np.zeros((nk, n_targets, dim, dim), dtype=dtype),) if disorder else ()
    gradient_pass(kernels, dim, want_s, dtype, disorder)(
        *columns, vol_s, field_s, target_sorted, target_original, cells.origin,
        float(cells.cell_size), cells.shape, cells.start, cells.reach, dtype.type(h), out_g,
        out_s, out_count, *out_m)  # fmt: skip
    a_val = np.empty(n_targets, dtype=dtype)
    a_val[target_original] = field_s[target_sorted]
    result = _gradient_forms(out_g, out_s if want_forms else None, out_count, a_val, None,
                             None, None, kernels, gradients, dim, dtype)  # fmt: skip
    if disorder:
        result.disorder = (out_s, out_m[0])
    return result


def _gradient_forms(g_all, s_all, count, a_values, dh, grad_h, target_original, kernels,
                    gradients, dim, dtype):  # fmt: skip
    """The Estimates of the basic forms from Σ V A ∇W (``g_all``), Σ V ∇W (``s_all``, or
    None when neither difference nor symmetric is asked) and the grad-h sum (``dh``), all
    in sorted-target order, put back in the targets' order by ``target_original`` (or
    already in it, and used as they are, where that is None)."""
    n_targets = count.shape[0]

    def in_order(values):
        return _in_target_order(values, target_original)

    result = Estimates(neighbour_count=in_order(count))
    a_val = a_values[:, None]
    for ki, kernel in enumerate(kernels):
        g = g_all[ki]
        forms = {"standard": g}
        if s_all is not None:
            s = s_all[ki]
            forms.update(difference=g - a_val * s, symmetric=g + a_val * s)
        if dh is not None:
            forms["standard_gradh"] = g + dh[ki][:, None] * grad_h
        result.gradients[kernel.label] = {name: in_order(forms[name])
                                          for name in GRADIENT_ESTIMATORS if name in gradients}
        result.laplacians[kernel.label] = {}
        result.fallback_flags[kernel.label] = np.zeros(n_targets, dtype=np.int64)
        result.shepard_sum[kernel.label] = np.zeros(n_targets, dtype=dtype)
        result.condition[kernel.label] = {}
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
        r2max, inv_h = _target_scales(kappas, norms, hs[ia], dim, wscale, gscale)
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
        sums, _ = disorder_pass(kernels, dim, dtype)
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
    """The nearest-distance walk of the specialised disorder pass, targets in ``grid``."""
    _, closest = disorder_pass(kernels, dim, dtype)
    walk, slots, origin, cell_size, shape, start, reach, h = grid
    n = columns[0].shape[0]
    nearest = np.empty(walk.shape[0])
    radius = max(k.kappa for k in kernels) * float(h)
    # the nearest particle is searched first within 1.5 mean spacings (a few rows of
    # cells), and within the whole support only for targets with none that close
    spacing = (np.prod(np.asarray(shape[:dim]) * cell_size) / max(n, 1)) ** (1 / dim)
    small = min(1.0, 1.5 * spacing / radius)
    closest(*columns, *grid[:-1], dtype.type(h * small), nearest)
    far = np.flatnonzero(~np.isfinite(nearest))  # original indices, which are the slots
    if small < 1.0 and far.size:
        closest(*columns, rank[far], far, *grid[2:], nearest)
    return nearest
