r"""Kernels as run-time tables: the form the general passes and the dynamics read them in.

The passes specialised at one h (:mod:`sphstudy.core.passes`) write each kernel's pieces
into their source; the passes that take any kernels at run time (the general pass and
the pass for an h per particle, :mod:`sphstudy.core.general`, and the dynamics, the
smoothing-length solve and the stability analysis) read them from the stacked tables of
:func:`stack_tables` through :func:`kernel_f_df`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sphstudy.core.estimators import H_FORMS
from sphstudy.core.kernels import KIND_GAUSSIAN

__all__ = ["FORM_CODES", "GATHER", "SCATTER", "MEAN_H", "MEAN_KERNEL", "kernel_f_df",
           "target_scales", "support_h", "power", "stack_tables"]

# the passes' code of each h_form (its index in the registry)
FORM_CODES = {name: code for code, name in enumerate(H_FORMS)}
GATHER, SCATTER, MEAN_H, MEAN_KERNEL = (FORM_CODES[f] for f in
                                        ("gather", "scatter", "mean_h", "mean_kernel"))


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
def target_scales(kappas, norms, h, dim, wscale, gscale):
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
def support_h(form, h_own, h_other):
    """The h whose κh bounds a pair's support seen from the particle with ``h_own``."""
    if form == GATHER:
        return h_own
    if form == SCATTER:
        return h_other
    if form == MEAN_H:
        return 0.5 * (h_own + h_other)
    return max(h_own, h_other)  # mean_kernel: either side's kernel may reach


@nb.njit(cache=True, inline="always")
def power(x, p):
    """x**p for a small integer p by repeated multiplication (no call to pow)."""
    out = x
    for _ in range(p - 1):
        out = out * x
    return out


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
