r"""Each estimator's finishing function: a target's sums in, its estimate out.

The registry names one per estimator (``Estimator.finish``); the passes, generated from
the registry, call it per target and kernel once the walk has summed what it needs.
Every finishing function has one signature::

    finish(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond) -> int

``ak``
    the kernel's scratch row of the target (:func:`sphstudy.core.contract.layout`);
``off``
    the offsets in ``ak`` of the sums its groups declare, in their declared order
    (``basic``'s G, G1 first: :func:`sphstudy.core.contract.finishing_offsets`);
``a_val``, ``grad_h``
    the field A_a and ∇h_a (d,) at the target;
``dim``, ``cond_limit``
    the dimension and the κ₁ above which a correction falls back
    (:func:`sphstudy.core.contract.condition_limit`);
``work``
    :data:`sphstudy.core.contract.WORK_SHAPE` scratch in the working dtype;
``out``
    where the estimate goes: the gradient (d,), or the Laplacian as a (1,) view;
``cond``
    the κ₁ of each matrix it inverts, in the order of its ``inverts`` (float64; left NaN
    for one it did not reach);

and returns the fallback bits over its ``inverts`` (bit i: matrix i was ill-conditioned
and the estimate fell back).  Every one is compiled with ``fastmath=False`` (and inlined
into the generated ``finish_target``, which is too): numba
otherwise gives a callee its caller's fast-math flags, and a generated pass's
reassociation would then change the finishing arithmetic with where LLVM optimised it
(rk1 results came out 1 ulp apart between a cold and a warm run, issue 33, finding 7).
The formulas are those of :mod:`sphstudy.core.operators` (module notes).
"""

from __future__ import annotations

import numba as nb

from sphstudy.core.contract import invert

__all__ = ["standard", "difference", "symmetric", "standard_gradh", "shepard", "corrected",
           "rk1", "brookshaw", "laplacian_corrected"]

# inlined into the generated finish_target (itself compiled without fast-math): a call per
# estimator and target measured ~90 ns, the whole finishing of the standard form ~8 ns inlined
_finishing = nb.njit(cache=True, fastmath=False, inline="always")


@_finishing
def standard(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r""":math:`\sum_b V_b A_b \nabla W_{ab}` (Monaghan 1992)."""
    for a in range(dim):
        out[a] = ak[off[0] + a]
    return 0


@_finishing
def difference(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r""":math:`\sum_b V_b (A_b - A_a)\nabla W_{ab}` (Monaghan 1992, eq. 2.10)."""
    for a in range(dim):
        out[a] = ak[off[0] + a] - a_val * ak[off[1] + a]
    return 0


@_finishing
def symmetric(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r""":math:`\sum_b V_b (A_a + A_b)\nabla W_{ab}` (the momentum equation's "+" form)."""
    for a in range(dim):
        out[a] = ak[off[0] + a] + a_val * ak[off[1] + a]
    return 0


@_finishing
def standard_gradh(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r"""The standard interpolant's gradient along h(x):
    :math:`\sum_b V_b A_b \nabla W_{ab} + (\sum_b V_b A_b\,\partial W_{ab}/\partial h_a)
    \nabla h_a` (Price 2012, eqs. 29–30); ``off``: G, G1, DH."""
    for a in range(dim):
        out[a] = ak[off[0] + a] + ak[off[2]] * grad_h[a]
    return 0


@nb.njit(cache=True, fastmath=False, inline="always")
def _shepard_into(ak, oG, oG1, oS0, oF0, dim, shep):
    """∇(Σ V A W / Σ V W) from the basic and Shepard sums, into ``shep`` (d,)."""
    interp = ak[oF0] / ak[oS0]
    for a in range(dim):
        shep[a] = (ak[oG + a] - interp * ak[oG1 + a]) / ak[oS0]


@_finishing
def shepard(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r"""The gradient of the Shepard interpolant :math:`\sum_b V_b A_b W_{ab}/\sum_c V_c
    W_{ac}` (Shepard 1968); ``off``: G, G1, S0, F0.  Its normalisation holds the
    particle's own :math:`V_a W(0) > 0`, so it never falls back."""
    _shepard_into(ak, off[0], off[1], off[2], off[3], dim, out)
    return 0


@nb.njit(cache=True, fastmath=False, inline="always")
def _corrected_into(ak, oG, oG1, oM, a_val, dim, cond_limit, work, gcorr):
    """:math:`L_a \\sum_b V_b (A_b - A_a)\\nabla W_{ab}` into ``gcorr`` (d,), the inverse
    of the correction matrix in ``work[2]``; returns ``(κ₁, ok)``, the difference form
    where not ok."""
    wa = work[0]
    minv = work[2, :3, :3]
    diff = work[5, 0, :3]
    for a in range(dim):
        diff[a] = ak[oG + a] - a_val * ak[oG1 + a]
    for i in range(dim):
        for j in range(dim):
            wa[i, j] = ak[oM + i * dim + j]
    kappa = invert(wa, minv, dim)
    ok = kappa <= cond_limit  # False for NaN
    for a in range(dim):
        value = diff[a]
        if ok:
            value = ak.dtype.type(0)  # 0 in the working dtype
            for j in range(dim):
                value += minv[a, j] * diff[j]
        gcorr[a] = value
    return kappa, ok


@_finishing
def corrected(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r""":math:`L_a \sum_b V_b (A_b - A_a)\nabla W_{ab}`, :math:`L_a = M_a^{-1}` (Bonet &
    Lok 1999); ``off``: G, G1, M.  Falls back to ``difference``."""
    kappa, ok = _corrected_into(ak, off[0], off[1], off[2], a_val, dim, cond_limit, work, out)
    cond[0] = kappa
    return 0 if ok else 1


@_finishing
def rk1(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r"""The gradient of the linear reproducing-kernel interpolant
    :math:`W^R_{ab} = A_a(1 + \mathbf B_a\cdot\mathbf x)W_{ab}` with its correction
    gradients (Liu et al. 1995; Frontiere, Raskin & Owen 2017); ``off``: G, G1, S0, F0,
    M, m1, m2, T, F1, H.  Falls back to ``shepard``."""
    oG, oG1, oS0, oF0, oM, om1, om2, oT, oF1, oH = (off[0], off[1], off[2], off[3], off[4],
                                                    off[5], off[6], off[7], off[8], off[9])
    wa = work[0]
    wb = work[1]
    m2inv = work[3, :3, :3]
    dbm = work[4, :3, :3]
    bvec = work[5, 3, :3]
    m0 = ak[oS0]
    zero = ak.dtype.type(0)
    for i in range(dim):
        for j in range(dim):
            wa[i, j] = ak[om2 + i * dim + j]
    kappa = invert(wa, m2inv, dim)
    cond[0] = kappa
    if not kappa <= cond_limit:
        _shepard_into(ak, oG, oG1, oS0, oF0, dim, out)
        return 1
    for i in range(dim):  # B = -m2^-1 m1
        value = zero
        for j in range(dim):
            value -= m2inv[i, j] * ak[om1 + j]
        bvec[i] = value
    corr = m0
    for i in range(dim):
        corr += bvec[i] * ak[om1 + i]
    amp = 1.0 / corr
    for g in range(dim):
        for i in range(dim):
            # d_g m1_i = delta_ig m0 + sum V x_i d_g W ;  sum V x_i d_g W = -M[g, i]
            rhs = -ak[oM + g * dim + i]
            if i == g:
                rhs += m0
            for j in range(dim):
                dm2 = ak[oT + (i * dim + j) * dim + g]
                if i == g:
                    dm2 += ak[om1 + j]
                if j == g:
                    dm2 += ak[om1 + i]
                rhs += dm2 * bvec[j]
            wb[i, g] = rhs
    for i in range(dim):  # d_g B = -m2^-1 (d_g m1 + d_g m2 B)
        for g in range(dim):
            value = zero
            for j in range(dim):
                value -= m2inv[i, j] * wb[j, g]
            dbm[i, g] = value
    f0b = ak[oF0]
    for i in range(dim):
        f0b += bvec[i] * ak[oF1 + i]
    for g in range(dim):
        dm1b = 0.0  # B . d_g m1
        for i in range(dim):
            d_m1 = -ak[oM + g * dim + i] + (m0 if i == g else 0.0)
            dm1b += bvec[i] * d_m1
        dbm1 = 0.0
        dbf1 = 0.0
        for i in range(dim):
            dbm1 += dbm[i, g] * ak[om1 + i]
            dbf1 += dbm[i, g] * ak[oF1 + i]
        damp = -amp * amp * (ak[oG1 + g] + dbm1 + dm1b)
        hb = 0.0
        for i in range(dim):
            hb += bvec[i] * ak[oH + i * dim + g]
        value = damp * f0b + amp * (dbf1 + bvec[g] * ak[oF0])
        value += amp * (ak[oG + g] + hb)
        out[g] = value
    return 0


@_finishing
def brookshaw(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r""":math:`2\sum_b V_b (A_a - A_b)\,\mathbf x\cdot\nabla W_{ab}/r^2` (Brookshaw 1985);
    ``off``: G, G1, B."""
    out[0] = ak[off[2]]
    return 0


@_finishing
def laplacian_corrected(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    r"""The trace of the Hessian :math:`H_a` that makes
    :math:`\sum_b V_b (A_b - A_a - \tilde\nabla A_a\cdot\mathbf y) K_{ab} = \mathcal T_a
    : H_a` exact for quadratics, through the corrected gradient :math:`\tilde\nabla A_a`
    (after Fatehi & Manzari 2011); ``off``: G, G1, M, B, EK, PK, RK, Q.  Falls back to
    ``brookshaw`` where either matrix is ill-conditioned (bit 0: the correction matrix,
    bit 1: the fallback)."""
    oG, oG1, oM, oB, oEK, oPK, oRK, oQ = (off[0], off[1], off[2], off[3], off[4], off[5],
                                          off[6], off[7])  # fmt: skip
    ns = dim * (dim + 1) // 2
    wa = work[0]
    wb = work[1]
    minv = work[2, :3, :3]
    gcorr = work[5, 1, :3]
    evec = work[5, 4, :6]
    kappa, ok = _corrected_into(ak, oG, oG1, oM, a_val, dim, cond_limit, work, gcorr)
    cond[0] = kappa
    if not ok:
        out[0] = ak[oB]
        return 3
    zero = ak.dtype.type(0)
    # Z = M^-1 Q^T  (dim x ns), then T = RK - PK Z, E = EK - PK gcorr
    for i in range(dim):
        for m in range(ns):
            value = zero
            for j in range(dim):
                value += minv[i, j] * ak[oQ + m * dim + j]
            wb[i, m] = value
    for m in range(ns):
        for n2 in range(ns):
            value = ak[oRK + m * ns + n2]
            for i in range(dim):
                value -= ak[oPK + m * dim + i] * wb[i, n2]
            wa[m, n2] = value
    for m in range(ns):
        value = ak[oEK + m]
        for i in range(dim):
            value -= ak[oPK + m * dim + i] * gcorr[i]
        evec[m] = value
    kappa = invert(wa, wb, ns)
    cond[1] = kappa
    if not kappa <= cond_limit:
        out[0] = ak[oB]
        return 2
    trace = zero
    m = 0
    for p in range(dim):  # the diagonal entries (p, p) of the pairs of sym_pairs
        for n2 in range(ns):
            trace += wb[m, n2] * evec[n2]
        m += dim - p
    out[0] = trace
    return 0
