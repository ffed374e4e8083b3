r"""Passes specialised at compile time: one numba function per (d, kernels, sums, dtype).

The general passes of :mod:`sphstudy.core.operators` take the dimension, the number of
kernels and each kernel's piecewise table as run-time data, so numba cannot unroll
their loops nor keep the kernels' coefficients in registers.  At one h this module
writes each pass out as Python source with all of that fixed: :func:`gradient_pass`
(the sums :math:`\sum_b V_b A_b \nabla W_{ab}` and :math:`\sum_b V_b \nabla W_{ab}` of
``standard``, ``difference`` and ``symmetric``), :func:`full_pass` (every sum of the
other estimators and the Laplacians, each finished by its function of
:mod:`sphstudy.core.finishing`) and
:func:`disorder_pass` (the disorder statistics' sums) and :func:`nearest_pass` (the
nearest distance, kernel-free).  All
share one walk (:func:`_walk`):

* the dimension's coordinates are separate scalars and separate (structure of
  arrays) position columns, so LLVM vectorises the candidate loop;
* each kernel's pieces are literal Horner polynomials (the same Taylor
  coefficients about each piece's midpoint as :class:`~sphstudy.core.kernels.KernelTable`),
  selected without a branch, so a candidate outside the support costs a
  comparison and a masked lane, not a misprediction;
* every kernel is evaluated on the one distance of each candidate (one walk,
  whatever the number of kernels; the walk covers the largest support);
* each (y, z) row of cells around a target is clipped to the x-range that the
  sphere of the largest support can reach through it
  (:math:`|x_b - x_a| < \sqrt{R^2 - \delta_y^2 - \delta_z^2}`, δ the target's distance
  to the row), and its run, sorted in x within each cell by the cell list, is trimmed
  at both ends to that range: 1.9 candidates per pair against 4.0 for the whole 5³ block
  (125 cells of 8 particles for 253 pairs on the lattice at Δx/h = 0.5);
* every sum is a register, a symmetric tensor's once per independent entry;
* each row's run is read through views indexed from 0, so that its loads are whole
  vectors (numba's wrap-around select on an index LLVM cannot prove non-negative made
  them scalar); in float32 it is read on to whole 8-lane vectors (``READ_TO``);
* ``fastmath`` with reassociation and, but in the general pass's kernels, contraction
  into fused multiply-adds (no ``nnan``/``ninf``: a non-finite value must still be seen), which
  lets the per-target sums be vector reductions (see ``FASTMATH``).  The sums
  therefore differ from the general pass's in the order of their additions and in
  their roundings: by round-off, which the tests bound.  Only the nearest-distance
  walk adds ``nnan`` (see :func:`nearest_source`).

The source is written once per key into the pass cache (``$SPHSTUDY_PASS_CACHE``,
else ``$XDG_CACHE_HOME/sphstudy/passes``, else ``~/.cache/sphstudy/passes``) under
a name that is the digest of its text, and imported from there, so numba's own
on-disk cache (``cache=True``) keeps the machine code between processes as it does
for the rest of the package.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import itertools
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from sphstudy.core import estimators
from sphstudy.core.contract import WORK_SHAPE, finishing_entries, groups_of, layout
from sphstudy.core.kernels import KIND_GAUSSIAN
from sphstudy.core.sum_source import (
    declarations_digest,
    entries,
    finishing_source,
    render,
    shared_products,
    term_parts,
)

__all__ = ["pass_cache_dir", "gradient_source", "gradient_pass", "disorder_source",
           "nearest_source", "disorder_pass", "nearest_pass", "full_source", "full_pass",
           "load_pass", "shared_finishing", "shared_finishing_source", "kernel_module_head"]

_LOADED: dict = {}

# A row's run is read on to a multiple of this many candidates, the lanes past its end masked
# (r² = ∞: no support holds them, though their finite values are multiplied by zero, so the
# inputs must be finite, as the API checks), so that it ends in no scalar remainder loop.
# Measured (tools/pass_variants.py, 96³): float32 (8 lanes in AVX2) 7% faster at 8, for
# ~3.5 scalar iterations a row of ~23 saved; float64 5% slower at 4, where the remainder is
# ~1.5 and the mask costs more, so it reads the run.
READ_TO = {"float64": 1, "float32": 8}


def pass_cache_dir() -> Path:
    """Where generated passes live (see the module notes); created when missing."""
    env = os.environ.get("SPHSTUDY_PASS_CACHE")
    if env:
        root = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "sphstudy" / "passes"
    try:
        root.mkdir(parents=True, exist_ok=True)
        if os.access(root, os.W_OK):
            return root
    except OSError:
        pass
    # a read-only home (some clusters' compute nodes): a per-user temporary directory
    fallback = Path(tempfile.gettempdir()) / f"sphstudy-passes-{os.getuid()}"
    fallback.mkdir(parents=True, exist_ok=True)
    return fallback


def _literal(value) -> str:
    """A constant of the working dtype (F is the generated module's float type)."""
    return f"F({float(value)!r})"


def _horner(coefficients, u: str) -> str:
    """Σ c_i u^i as nested products, highest degree first (as ``operators.kernel_f_df``
    does)."""
    coefficients = list(coefficients)
    while len(coefficients) > 1 and coefficients[-1] == 0.0:
        coefficients.pop()  # zero padding of the table: no work, same value
    expr = _literal(coefficients[-1])
    for c in reversed(coefficients[:-1]):
        expr = f"({expr} * {u} + {_literal(c)})"
    return expr


def _kernel_lines(k: int, table, value=False) -> list[str]:
    """Source lines that set ``df{k}``, w'(q) of kernel k (and ``f{k}``, w(q), with
    ``value``), with no branch on the piece."""
    if table.kind == KIND_GAUSSIAN:  # the truncated Gaussian, f = exp(−q²)
        lines = [f"e{k} = math.exp(-q * q)", f"df{k} = {_literal(-2.0)} * q * e{k}"]
        return lines + ([f"f{k} = e{k}"] if value else [])
    n = table.coef.shape[0]
    lines = []
    names = ("df", "d", table.dcoef), *((("f", "v", table.coef),) if value else ())
    for p in range(n):
        lines.append(f"u{k}_{p} = q - {_literal(table.centres[p])}")
        for _, short, coef in names:
            lines.append(f"{short}{k}_{p} = {_horner(coef[p], f'u{k}_{p}')}")
    for full, short, _ in names:
        lines.append(f"{full}{k} = {short}{k}_{n - 1}")
        for p in range(n - 2, -1, -1):  # the piece whose [edge_p, edge_p+1) holds q
            lines.append(f"{full}{k} = {short}{k}_{p} if q < {_literal(table.edges[p + 1])} "
                         f"else {full}{k}")  # fmt: skip
    return lines


def _kernel_functions(tables, fastmath) -> list[str]:
    """Source of ``kernel{k}(q) -> (w'(q), w(q))`` for each kernel, compiled with
    ``fastmath`` and inlined by LLVM into the pass (whose candidate loop still vectorises,
    as its assembly shows), which then drops an unused w(q).
    Fast-math flags are kept per instruction through inlining, so a pass's own sums
    contract whether its kernels do or not (see ``FASTMATH``)."""
    lines = []
    for k, table in enumerate(tables):
        lines += ["", f'@nb.njit(cache=True, error_model="numpy", fastmath={fastmath})',
                  f"def kernel{k}(q):"]
        lines += ["    " + line for line in _kernel_lines(k, table, value=True)]
        lines += [f"    return df{k}, f{k}", ""]
    return lines


def kernel_module_head(tables, dtype, what: str, fastmath: str = "False") -> list[str]:
    """The first lines of a generated module for a pass of another layer: its imports, ``F``
    (the working float type) and ``kernel{k}(q) -> (w'(q), w(q))`` for each table, compiled
    with ``fastmath`` (none by default: each piece's Horner steps rounded one by one, as
    :func:`sphstudy.core.tables.kernel_f_df` rounds them, so a pass that swaps one for the
    other keeps its bits).  The caller appends its function and loads it with
    :func:`load_pass`."""
    return [f'"""Generated by {what}, {np.dtype(dtype).name}."""', "import math", "",
            "import numba as nb", "import numpy as np", "",
            f"F = {'np.float64' if np.dtype(dtype) == np.float64 else 'np.float32'}",
            *_kernel_functions(tables, fastmath)]  # fmt: skip


def _walk(tables, dim: int, dtype, init, pair, finish, values=False, runs=()) -> list[str]:
    """The body of a pass: per target, the sphere-clipped rows, then ``pair`` per candidate.

    ``init``, ``pair`` and ``finish`` are lists of source lines run once per target before
    its walk, per candidate (with ``i``, the candidate's index in its run, ``d0..``,
    ``r2``, ``inside`` (r² < R², R the largest support), ``q``, ``inv_r`` and every
    kernel's ``sc{k}`` = σ_k h^-(d+1) w_k'(q)/r (0 outside kernel k's support and at
    r = 0) in scope, and with ``values``
    ``w{k}`` = σ_k h^-d w_k(q), 0 outside the support, W(0) at r = 0), and after it.
    ``runs`` names the per-particle arrays the pair lines read: ``"field"`` as ``fld[i]``,
    ``"vol"`` as ``vol{k}[i]`` (kernel k's volumes); the run starts at index ``j_lo``.
    """
    axes = range(dim)
    body = []
    emit = body.append
    # no kernel: a walk within h itself (the nearest distance's, whose h is its radius)
    kappa_max = max((float(t.kappa) for t in tables), default=1.0)
    emit(f"r_max = F({kappa_max!r}) * h")
    emit("r2max = r_max * r_max")
    for k, t in enumerate(tables):
        emit(f"r2k{k} = (F({float(t.kappa)!r}) * h) * (F({float(t.kappa)!r}) * h)")
        emit(f"gs{k} = F({float(t.norm)!r}) * inv_h ** {dim + 1}")
        emit(f"ws{k} = F({float(t.norm)!r}) * inv_h ** {dim}")
    # the clipped rows, in float64: a relative margin far above the rounding of the working
    # dtype (whose r² decides a pair) keeps every pair that rounding could move inside
    margin = 1e-9 if dtype == np.float64 else 1e-5
    emit(f"margin = {margin!r}")
    emit("inv_cell = 1.0 / cell_size  # the margins cover its rounding")
    emit("candidates = 0")
    emit("far = F(np.inf)  # r² of the lanes read past a run's end")
    emit("for t in range(targets.shape[0]):")
    emit("    ia = targets[t]")
    emit("    o = slots[t]  # the target's row in the outputs")
    for a in axes:
        emit(f"    xa{a} = p{a}[ia]")
        emit(f"    rel{a} = float(xa{a}) - origin[{a}]")
        emit(f"    c{a} = min(max(int(rel{a} / cell_size), 0), shape[{a}] - 1)")
    body.extend("    " + line for line in init)
    indent = "    "
    emit(f"{indent}rest = float(r2max) * (1.0 + margin)")
    # rows over the axes above x, outermost last axis
    for a in reversed(range(1, dim)):
        emit(f"{indent}for b{a} in range(max(c{a} - reach, 0), min(c{a} + reach + 1, "
             f"shape[{a}])):")  # fmt: skip
        indent += "    "
        emit(f"{indent}gap{a} = 0.0")
        emit(f"{indent}if b{a} < c{a}:")
        emit(f"{indent}    gap{a} = max(rel{a} - (b{a} + 1) * cell_size, 0.0)")
        emit(f"{indent}elif b{a} > c{a}:")
        emit(f"{indent}    gap{a} = max(b{a} * cell_size - rel{a}, 0.0)")
        emit(f"{indent}rest{a} = rest{'' if a == dim - 1 else a + 1} - gap{a} * gap{a}")
        emit(f"{indent}if rest{a} <= 0.0:")
        emit(f"{indent}    continue")
    last = "" if dim == 1 else "1"
    emit(f"{indent}half = math.sqrt(rest{last}) + margin * cell_size")
    emit(f"{indent}lo = max(int((rel0 - half) * inv_cell), c0 - reach, 0)")
    emit(f"{indent}hi = min(int((rel0 + half) * inv_cell), c0 + reach, shape[0] - 1)")
    row = {1: "0", 2: "shape[0] * b1", 3: "shape[0] * (b1 + shape[1] * b2)"}[dim]
    emit(f"{indent}row = {row}")
    emit(f"{indent}j_lo = start[row + lo]")
    emit(f"{indent}j_hi = start[row + hi + 1]")
    # step in from both ends of the run past particles beyond the x-range: right in any
    # order, and the whole excess when the cells are sorted in x (as build_cell_list does)
    emit(f"{indent}x_lo = float(xa0) - half")
    emit(f"{indent}x_hi = float(xa0) + half")
    emit(f"{indent}while j_lo < j_hi and float(p0[j_lo]) < x_lo:")
    emit(f"{indent}    j_lo += 1")
    emit(f"{indent}while j_hi > j_lo and float(p0[j_hi - 1]) > x_hi:")
    emit(f"{indent}    j_hi -= 1")
    emit(f"{indent}candidates += j_hi - j_lo")
    # the run as views indexed from 0: numba adds a wrap-around select to every index that
    # LLVM cannot prove non-negative, which turned each lane's loads into scalar ones (the
    # loop over range(j_lo, j_hi) did; over range(len) its loads are whole vectors)
    read_to = READ_TO[np.dtype(dtype).name]
    emit(f"{indent}n_run = j_hi - j_lo")
    if read_to == 1:
        emit(f"{indent}n_read = n_run")
    else:  # on to a whole number of vectors, within the arrays (see READ_TO)
        emit(f"{indent}n_read = min((n_run + {read_to - 1}) // {read_to} * {read_to}, "
             "p0.shape[0] - j_lo)")
    for a in axes:
        emit(f"{indent}run{a} = p{a}[j_lo:j_lo + n_read]")
    if "field" in runs:
        emit(f"{indent}fld = field[j_lo:j_lo + n_read]")
    if "vol" in runs:
        for k in range(len(tables)):
            emit(f"{indent}vol{k} = vol[{k}, j_lo:j_lo + n_read]")
    emit(f"{indent}for i in range(n_read):")
    indent += "    "
    for a in axes:
        emit(f"{indent}d{a} = xa{a} - run{a}[i]")
    r2 = " + ".join(f"d{a} * d{a}" for a in axes)
    # the lanes read past the run's end are put beyond every support
    emit(f"{indent}r2 = {r2}" if read_to == 1 else f"{indent}r2 = ({r2}) if i < n_run else far")
    emit(f"{indent}inside = r2 < r2max")
    emit(f"{indent}r = math.sqrt(r2)")
    emit(f"{indent}q = r * inv_h")
    emit(f"{indent}inv_r = F(1.0) / r")
    for k in range(len(tables)):
        emit(f"{indent}df{k}, f{k} = kernel{k}(q)")
        # a coincident neighbour (r = 0) adds no gradient: ∇W(0) = 0 by symmetry
        emit(f"{indent}sc{k} = gs{k} * df{k} * inv_r if (r2 < r2k{k} and r2 > zero) else zero")
        if values:
            emit(f"{indent}w{k} = ws{k} * f{k} if r2 < r2k{k} else zero")
    body.extend(indent + line for line in pair)
    body.extend("    " + line for line in finish)
    emit("return candidates")
    return body


# reassociation lets the per-target sums be vector reductions; contraction into fused
# multiply-adds (one rounding fewer each) made the standard pass 12% faster (float64, 96³,
# tools/pass_variants.py).  The general pass evaluates its kernels without it (their own
# functions, inlined: its candidate loop still vectorises): a correction matrix must be
# exactly zero where the only lattice neighbours sit on the support's edge (so that the
# corrected form falls back), and a fused Horner step leaves the kernel's Taylor polynomial
# ~1e-17 there instead of 0 (tests/test_theory.py's fallback test).  Plain sums take that
# round-off as it is.  Contracting only the general pass's sums: all six estimators 0.92×,
# 4 kernels × 5 1.05× (`tools/pass_variants.py 7ca87a2 --estimators` at 1900089).
FASTMATH = '{"reassoc", "nsz", "contract"}'
FASTMATH_KERNEL_GENERAL = '{"reassoc", "nsz"}'
# A pass's dimension as an int64, not a literal: numba types ``dim = 3`` as Literal[int](3)
# and compiles the shared finish_target (:func:`shared_finishing`) again for each literal,
# 9 s each from an empty cache; as an int64 it compiles once per dtype for every d and the
# general passes.  LLVM still sees the constant in what it inlines.
_DIM = "dim = np.int64({dim})"


def _module(tables, dim, dtype, what, name, args, body, fastmath=FASTMATH,
            kernel_fastmath=FASTMATH) -> str:
    labels = ", ".join(f"{t.kind}:{t.coef.shape[0]} pieces, κ = {t.kappa}" for t in tables)
    labels = labels or "none"
    return "\n".join([
        f'"""Generated by sphstudy.core.passes: d = {dim}, kernels ({labels}), {what}, '
        f'{np.dtype(dtype).name}."""',
        "import math",
        "",
        "import numba as nb",
        "import numpy as np",
        "",
        "from sphstudy.core.contract import store_row",
        "",
        f"F = {'np.float64' if np.dtype(dtype) == np.float64 else 'np.float32'}",
        "",
        *_kernel_functions(tables, kernel_fastmath),
        "",
        f'@nb.njit(cache=True, error_model="numpy", fastmath={fastmath})',
        f"def {name}({', '.join(f'p{a}' for a in range(dim))}, {args}):",
        "    zero = F(0.0)",
        "    inv_h = F(1.0) / h",
        *("    " + line for line in body),
        "",
    ])  # fmt: skip


_GRID = "targets, slots, origin, cell_size, shape, start, reach, h"


def _names(k: int) -> dict:
    """What each pair symbol is called in a specialised pass, for kernel k."""
    return {"v": f"vol{k}[i]", "sc": f"sc{k}", "w": f"w{k}", "b": "b", "a": "a_val",
            "dab": "dab", "x": lambda i: f"d{i}", "kv": lambda m: f"kv{m}",
            "mu": lambda m: f"mu{m}"}  # fmt: skip


def _declared_sums(declared, dim: int, nk: int):
    """Registers of the declared sums ``declared`` (Sum entries), one per kernel and
    independent entry: ``(init, pair, stores)``, with ``stores`` a list of
    ``(kernel, sum, register, flat offsets)``."""
    init, updates, stores = [], [], []
    for k in range(nk):
        for entry in declared:
            sign = term_parts(entry.term)[0]
            for index, flats in entries(entry, dim, symmetric=True):
                register = f"s_{entry.name}_{k}_{flats[0]}"
                init.append(f"{register} = zero")
                text = render(entry.term, _names(k), {c: str(v) for c, v in index.items()},
                              _literal)
                updates.append((register, "-=" if sign < 0 else "+=", text))
                stores.append((k, entry, register, flats))
    return init, shared_products(updates), stores


def _store_rows(stores, offsets, nk: int, n_row: int) -> list[str]:
    """Each kernel's registers written into its scratch row ``acc[k]`` in one call
    (:func:`sphstudy.core.contract.store_row`), 0 in every slot no register fills."""
    if n_row == 0:
        return []
    rows = [["zero"] * n_row for _ in range(nk)]
    for k, entry, register, flats in stores:
        for flat in flats:
            rows[k][offsets[entry.name] + flat] = register
    return [f"store_row(acc[{k}], ({', '.join(row)},))" for k, row in enumerate(rows)]


def _pair_prelude(declared, dim: int) -> tuple[list, bool]:
    """The per-pair values the terms of ``declared`` read beyond the walk's (A_b, A_b − A_a,
    the Laplacian's kv and μ), and whether they read W (the walk then evaluates it)."""
    symbols = set().union(*(term_parts(e.term)[2] for e in declared))
    lines = ["b = fld[i]"] if symbols & {"b", "dab"} else []
    lines += ["dab = b - a_val"] if "dab" in symbols else []
    if symbols & {"kv", "mu"}:  # kv_m = x_p x_l / r² (0 at r = 0), mu_m = x_p x_l (halved
        # on the diagonal)
        lines.append("ir2 = inv_r * inv_r if r2 > zero else zero")
        for m, (p, q) in enumerate(itertools.combinations_with_replacement(range(dim), 2)):
            lines.append(f"kv{m} = d{p} * d{q} * ir2")
            lines.append(f"mu{m} = " + (f"{_literal(0.5)} * d{p} * d{q}" if p == q
                                       else f"d{p} * d{q}"))  # fmt: skip
    return lines, "w" in symbols


def _by_name(group: str, name: str):
    return next(e for e in estimators.SUMS[group] if e.name == name)


def gradient_source(tables, dim: int, want_s: bool, dtype, want_m: bool = False) -> str:
    """The Python source of one specialised gradient pass (see :func:`gradient_pass`)."""
    dtype = np.dtype(dtype)
    nk = len(tables)
    want_s = want_s or want_m
    g, s = _by_name("basic", "G"), _by_name("basic", "G1")
    declared = [g] + ([s] if want_s else []) + ([_by_name("matrix", "M")] if want_m else [])
    offsets, n_row = layout(dim, 0)
    init, pair, stores = _declared_sums(declared, dim, nk)
    prelude, _ = _pair_prelude(declared, dim)
    # counted in the working dtype, exact (< 2^24), so that no int64 lane narrows the vectors
    init = ["a_val = field[ia]", *init, "count = zero"]
    pair = ["count += F(1.0) if inside else zero", *prelude, *pair]
    # Σ V ∇W stays 0 where no finishing reads it
    finish = _store_rows([st for st in stores if st[1].name != "M"], offsets, nk, n_row)
    for k, entry, register, flats in stores:
        for flat in flats:
            if entry.name == "M":
                finish.append(f"out_m[{k}, o, {flat // dim}, {flat % dim}] = {register}")
            elif entry.name == s.name and want_m:  # the disorder statistics' zeroth sums
                finish.append(f"out_s[{k}, o, {flat}] = {register}")
    finish += ["out_count[o] = int(count)",
               "finish_target(acc, o, a_val, grad_h, dim, cond_limit, est_off, o_density, "
               "work, cond, out_grad, out_lap, out_flag, out_cond, out_density)"]
    body = [f"acc = np.zeros(({nk}, {n_row}), dtype=F)",
            f"work = np.zeros({WORK_SHAPE}, dtype=F)", "cond = np.empty(9)",
            _DIM.format(dim=dim)] + _walk(tables, dim, dtype, init, pair, finish,
                                    runs=("field", "vol"))  # fmt: skip
    what = "Σ V A ∇W and Σ V ∇W" if want_s else "Σ V A ∇W"
    what += " and Σ V ∇W ⊗ (x_b − x_a)" if want_m else ""
    outputs = (f"{_FINISHED}, out_count" + (", out_s, out_m" if want_m else ""))
    return _with_finishing(_module(tables, dim, dtype, what, "gradient_pass",
                                   f"vol, field, {_GRID}, {outputs}", body), 0)


def _with_finishing(text: str, flags: int, inline: bool | None = None) -> str:
    """A generated pass's text with the finishing of the estimators its sums serve, under
    the declarations' digest: inlined into the pass unless one of them inverts a matrix,
    and then called from a module of its own (:func:`shared_finishing`).

    Measured in one process (``tools/finishing_ab.py --n 64``, inlined / called): Shepard
    0.89 and the basic forms (a call per target ~100 ns, 5% of the standard form) gain from
    inlining; corrected 1.00 and rk1 0.99–1.04 do not, and all six fused lose (1.08), and
    each inlined inversion also compiles again in every pass (``tools/compile_cost.py``).
    ``inline`` overrides the rule (the tools' A/B)."""
    if inline is None:
        held = set(groups_of(flags))
        inline = not any(entry.inverts for _, _, entry in finishing_entries()
                         if set(estimators.needs_of(entry)) <= held)  # fmt: skip
    if inline:
        finishing = "\n".join(finishing_source(flags))
    else:
        finishing = ("from sphstudy.core.passes import shared_finishing\n"
                     "finish_target = shared_finishing()")
    return text.replace("import numpy as np\n", "import numpy as np\n"
                        f"# declarations {declarations_digest()}\n" + finishing + "\n", 1)


def shared_finishing():
    """The compiled ``finish_target`` of every estimator
    (:func:`sphstudy.core.sum_source.finishing_source`), one module for all the passes
    that call theirs: each finishes the estimators its need bits serve (the rows of
    ``est_off`` that start ≥ 0), and the inverses and fallbacks compile once per argument
    types, not again in each pass of other kernels, dimension, need bits or volume rule
    (4–7 s of the 15 of a 3D pass with every estimator).  An estimator a pass does not
    serve costs it one predicted branch a target."""
    return load_pass(shared_finishing_source(), "finish_target").dispatcher


def shared_finishing_source() -> str:
    """The module of :func:`shared_finishing`."""
    return "\n".join(["import math", "", "import numba as nb", "import numpy as np",
                      f"# declarations {declarations_digest()}",
                      *finishing_source(), ""])


# the arguments after the cell list of a pass that finishes its targets
_FINISHED = ("grad_h, est_off, o_density, cond_limit, out_grad, out_lap, out_flag, out_cond, "
             "out_density")


def disorder_source(tables, dim: int, dtype) -> str:
    """The Python source of one specialised disorder pass (see :func:`disorder_pass`)."""
    dtype = np.dtype(dtype)
    declared = [_by_name("basic", "G1"), _by_name("matrix", "M")]
    init, pair, stores = _declared_sums(declared, dim, len(tables))
    finish = []
    for k, entry, register, flats in stores:
        for flat in flats:
            finish.append(f"out_zeroth[{k}, o, {flat}] = {register}" if entry.name == "G1"
                          else f"out_matrix[{k}, o, {flat // dim}, {flat % dim}] = {register}")
    return _module(tables, dim, dtype, "Σ V ∇W and Σ V ∇W ⊗ (x_b − x_a)", "disorder_pass",
                   f"vol, {_GRID}, out_zeroth, out_matrix",
                   _walk(tables, dim, dtype, init, pair, finish, runs=("vol",)))  # fmt: skip
def nearest_source(dim: int, dtype) -> str:
    """The Python source of the nearest-distance walk (see :func:`nearest_pass`).

    Its own function, because a min reduction vectorises only where NaN is ruled out
    (``nnan``), which the positions' finiteness check (:func:`build_cell_list`) makes
    true here and which the sums' passes must not assume.  It evaluates no kernel: one
    pass per dimension and dtype serves every kernel set.
    """
    # the nearest other particle within the radius (self excluded by index, so a
    # coincident particle gives 0)
    pair = ["nearest = min(nearest, r2 if (inside and j_lo + i != ia) else np.inf)"]
    return _module([], dim, dtype, "the nearest distance", "nearest_pass",
                   f"{_GRID}, out_nearest",
                   _walk([], dim, dtype, ["nearest = np.inf"], pair,
                         ["out_nearest[o] = math.sqrt(nearest)"]),
                   fastmath=FASTMATH[:-1] + ', "nnan"}')  # fmt: skip


def full_source(tables, dim: int, flags: int, dtype) -> str:
    """The Python source of one specialised general pass (see :func:`full_pass`).

    Each declared sum of the groups the need bits ``flags`` ask for
    (:func:`sphstudy.core.contract.groups_of`) is a register per kernel and independent
    entry (a symmetric tensor's once per entry i ≤ j ≤ …); per target they are written
    into the scratch row of :func:`sphstudy.core.contract.layout` and every estimator
    whose sums it holds is finished (:func:`sphstudy.core.sum_source.finishing_source`).
    """
    dtype = np.dtype(dtype)
    nk = len(tables)
    sums = estimators.sum_groups()
    declared = [entry for g in groups_of(flags) for entry in sums[g]]
    offsets, n_row = layout(dim, flags)
    init, pair, stores = _declared_sums(declared, dim, nk)
    prelude, values = _pair_prelude(declared, dim)
    init = ["a_val = field[ia]", "count = zero", *init]
    pair = ["count += F(1.0) if inside else zero", *prelude, *pair]
    finish = _store_rows(stores, offsets, nk, n_row)
    finish += ["out_count[o] = int(count)",
               "finish_target(acc, o, a_val, grad_h, dim, cond_limit, est_off, o_density, "
               "work, cond, out_grad, out_lap, out_flag, out_cond, out_density)"]
    body = [f"acc = np.zeros(({nk}, {max(n_row, 1)}), dtype=F)",
            f"work = np.zeros({WORK_SHAPE}, dtype=F)", "cond = np.empty(9)",
            _DIM.format(dim=dim)] + _walk(tables, dim, dtype, init, pair, finish, values=values,
                                    runs=("field", "vol"))  # fmt: skip
    text = _module(tables, dim, dtype, f"the sums of {', '.join(groups_of(flags))}",
                   "full_pass", f"vol, field, {_GRID}, {_FINISHED}, out_count", body,
                   kernel_fastmath=FASTMATH_KERNEL_GENERAL)
    return _with_finishing(text, flags)


class _CompiledOnce:
    """A generated pass whose first call per argument types compiles under a file lock.

    Ranks of one job (and the workers of a test run) ask for the same passes at the same
    moment; on an empty cache each would compile every one of them, N times the CPU for
    nothing.  The first call with new argument types takes an exclusive ``flock`` on the
    pass's lock file and compiles there (``Dispatcher.compile``, which first looks in
    numba's cache), so the others wait, asleep, and then load what it wrote.  Later calls
    go straight to the dispatcher.  Where the file system has no locks, each compiles.
    """

    def __init__(self, dispatcher, lock_path: Path):
        self.dispatcher = dispatcher
        self._lock_path = lock_path
        self._ready: set = set()

    def __call__(self, *args):
        import numba

        types = tuple(numba.typeof(a) for a in args)
        if types not in self._ready:
            try:
                with open(self._lock_path, "a") as lock:
                    fcntl.flock(lock, fcntl.LOCK_EX)
                    self.dispatcher.compile(types)
            except OSError:
                self.dispatcher.compile(types)
            self._ready.add(types)
        return self.dispatcher(*args)

    def __getattr__(self, name):  # py_func, signatures, inspect_asm … of the dispatcher
        return getattr(self.dispatcher, name)


def load_pass(source: str, name: str = "gradient_pass"):
    """The function ``name`` of the generated module ``source``, written and imported once
    (:class:`_CompiledOnce`: compiled once for all the processes that ask at once)."""
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    if digest in _LOADED:
        return _LOADED[digest]
    path = pass_cache_dir() / f"{name}_{digest}.py"
    if not path.exists() or path.read_text() != source:
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(source)
        os.replace(partial, path)  # ranks writing the same text at once: any one wins, whole
    module_name = f"sphstudy_generated_{name}_{digest}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    _LOADED[digest] = _CompiledOnce(getattr(module, name), path.with_suffix(".lock"))
    return _LOADED[digest]


def gradient_pass(kernels, dim: int, want_s: bool, dtype, want_m: bool = False):
    r"""The compiled pass for these kernels (in order), dimension, sums and dtype.

    The returned function takes the cell-sorted position columns ``p0..p{d-1}``, the
    volumes (n_kernels, n), the field (n,), the cell-sorted target indices, each
    target's row ``o`` in the outputs (``slots``: its index before sorting, so that the
    outputs need no reordering), the cell list's ``origin``, ``cell_size``, ``shape``,
    ``start`` and ``reach``, one ``h``, then ``grad_h`` and the finishing arguments of
    :func:`sphstudy.core.general.general_pass`, and ``out_count``: it sums, for kernel
    k, :math:`\sum_b V_b A_b \nabla W_{ab}` and (when ``want_s`` or ``want_m``)
    :math:`\sum_b V_b \nabla W_{ab}`, finishes each target's estimators of the basic sums
    into row ``o`` and writes the number of particles within the largest support (self
    included) to ``out_count[o]``.  With ``want_m`` it takes ``out_s`` and ``out_m`` last
    and writes :math:`\sum_b V_b \nabla W_{ab}` to ``out_s[k, o]`` and the correction
    matrix :math:`M_a = \sum_b V_b \nabla W_{ab}\otimes(\mathbf x_b - \mathbf x_a)` (d, d)
    to ``out_m[k, o]``: the disorder statistics' sums (:func:`disorder_pass`) in the same
    walk.
    """
    dtype = np.dtype(dtype)
    tables = [k.table(dim, dtype) for k in kernels]
    return load_pass(gradient_source(tables, dim, bool(want_s), dtype, bool(want_m)))


def disorder_pass(kernels, dim: int, dtype):
    r"""The compiled disorder-statistics pass for these kernels, dimension and dtype.

    Takes the position columns, then the volumes (n_kernels, n), then the cell list as
    :func:`gradient_pass` does, and writes :math:`\sum_b V_b \nabla W_{ab}` to
    ``out_zeroth[k, o]`` and
    :math:`\sum_b V_b \nabla W_{ab}\otimes(\mathbf x_b - \mathbf x_a)` to
    ``out_matrix[k, o]``.
    """
    dtype = np.dtype(dtype)
    tables = [k.table(dim, dtype) for k in kernels]
    return load_pass(disorder_source(tables, dim, dtype), "disorder_pass")


def nearest_pass(dim: int, dtype):
    """The compiled nearest-distance walk for this dimension and dtype (of any kernels).

    Takes the position columns and the cell list as :func:`gradient_pass` does, with the
    search radius in place of ``h``, and writes the distance to the nearest other particle
    within it (inf where there is none) to ``out_nearest[o]``.
    """
    return load_pass(nearest_source(dim, np.dtype(dtype)), "nearest_pass")


def full_pass(kernels, dim: int, flags: int, dtype):
    """The compiled general pass at one h for these kernels, dimension, needs and dtype.

    Takes the position columns, volumes, field and cell list as :func:`gradient_pass`
    does, then ``grad_h``, the finishing offsets and the outputs of
    :func:`sphstudy.core.general.general_pass` (the finishing arguments on), every
    per-target array (``grad_h`` included) in slot order.
    """
    dtype = np.dtype(dtype)
    tables = [k.table(dim, dtype) for k in kernels]
    return load_pass(full_source(tables, dim, int(flags), dtype), "full_pass")
