r"""Gradient passes specialised at compile time: one numba function per (d, kernels, sums, dtype).

The general passes of :mod:`sphstudy.operators` take the dimension, the number of
kernels and each kernel's piecewise table as run-time data, so numba cannot unroll
their loops nor keep the kernels' coefficients in registers.  For the constant-h
``standard``, ``difference`` and ``symmetric`` gradients (the sums
:math:`\sum_b V_b A_b \nabla W_{ab}` and :math:`\sum_b V_b \nabla W_{ab}`) this module
writes the pass out as Python source with all of that fixed:

* the dimension's coordinates are separate scalars and separate (structure of
  arrays) position columns, so LLVM vectorises the candidate loop;
* each kernel's pieces are literal Horner polynomials (the same Taylor
  coefficients about each piece's midpoint as :class:`~sphstudy.kernels.KernelTable`),
  selected without a branch, so a candidate outside the support costs a
  comparison and a masked lane, not a misprediction;
* every kernel is evaluated on the one distance of each candidate (one walk,
  whatever the number of kernels; the walk covers the largest support);
* each (y, z) row of cells around a target is clipped to the x-range that the
  sphere of the largest support can reach through it
  (:math:`|x_b - x_a| < \sqrt{R^2 - \delta_y^2 - \delta_z^2}`, δ the target's distance
  to the row), which removes about a third of the candidates of a 5³ block;
* ``fastmath`` with reassociation only (no ``nnan``/``ninf``: a non-finite
  value must still be seen), which lets the per-target sums be vector reductions.
  The sums therefore differ from the general pass's in the order of their
  additions: by round-off, which the tests bound.

The source is written once per key into the pass cache (``$SPHSTUDY_PASS_CACHE``,
else ``$XDG_CACHE_HOME/sphstudy/passes``, else ``~/.cache/sphstudy/passes``) under
a name that is the digest of its text, and imported from there, so numba's own
on-disk cache (``cache=True``) keeps the machine code between processes as it does
for the rest of the package.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["pass_cache_dir", "gradient_source", "gradient_pass"]

_LOADED: dict = {}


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


def _horner(coefficients, u: str, literal) -> str:
    """Σ c_i u^i as nested products, highest degree first (as ``_kernel_f_df`` does)."""
    coefficients = list(coefficients)
    while len(coefficients) > 1 and coefficients[-1] == 0.0:
        coefficients.pop()  # zero padding of the table: no work, same value
    expr = literal(coefficients[-1])
    for c in reversed(coefficients[:-1]):
        expr = f"({expr} * {u} + {literal(c)})"
    return expr


def _kernel_lines(k: int, table, literal) -> list[str]:
    """Source lines that set ``df{k}``, w'(q) of kernel k, with no branch on the piece."""
    if table.kind == 1:  # the truncated Gaussian, f = exp(−q²)
        return [f"df{k} = {literal(-2.0)} * q * math.exp(-q * q)"]
    n = table.coef.shape[0]
    lines = []
    for p in range(n):
        lines.append(f"u{k}_{p} = q - {literal(table.centres[p])}")
        lines.append(f"d{k}_{p} = {_horner(table.dcoef[p], f'u{k}_{p}', literal)}")
    lines.append(f"df{k} = d{k}_{n - 1}")
    for p in range(n - 2, -1, -1):  # the piece whose [edge_p, edge_p+1) holds q
        lines.append(f"df{k} = d{k}_{p} if q < {literal(table.edges[p + 1])} else df{k}")
    return lines


def gradient_source(tables, dim: int, want_s: bool, dtype) -> str:
    """The Python source of one specialised pass (see :func:`gradient_pass`)."""
    dtype = np.dtype(dtype)
    name = {"float64": "np.float64", "float32": "np.float32"}[dtype.name]

    def literal(value) -> str:
        return f"F({float(value)!r})"

    nk = len(tables)
    axes = range(dim)
    pos_args = ", ".join(f"p{a}" for a in axes)
    body = []
    emit = body.append
    kappa_max = max(float(t.kappa) for t in tables)
    emit(f"r_max = F({kappa_max!r}) * h")
    emit("r2max = r_max * r_max")
    for k, t in enumerate(tables):
        emit(f"r2k{k} = (F({float(t.kappa)!r}) * h) * (F({float(t.kappa)!r}) * h)")
        emit(f"gs{k} = F({float(t.norm)!r}) * inv_h ** {dim + 1}")
    # the clipped rows, in float64: a relative margin far above the rounding of the working
    # dtype (whose r² decides a pair) keeps every pair that rounding could move inside
    margin = 1e-9 if dtype == np.float64 else 1e-5
    emit(f"margin = {margin!r}")
    emit("inv_cell = 1.0 / cell_size  # the margins cover its rounding")
    emit("candidates = 0")
    emit("for t in range(targets.shape[0]):")
    emit("    ia = targets[t]")
    for a in axes:
        emit(f"    xa{a} = p{a}[ia]")
        emit(f"    rel{a} = float(xa{a}) - origin[{a}]")
        emit(f"    c{a} = min(max(int(rel{a} / cell_size), 0), shape[{a}] - 1)")
    for k in range(nk):
        for a in axes:
            emit(f"    g{k}_{a} = zero")
            if want_s:
                emit(f"    s{k}_{a} = zero")
    emit("    count = zero")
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
    if dim == 1:
        emit(f"{indent}row = 0")
    elif dim == 2:
        emit(f"{indent}row = shape[0] * b1")
    else:
        emit(f"{indent}row = shape[0] * (b1 + shape[1] * b2)")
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
    emit(f"{indent}for jb in range(j_lo, j_hi):")
    indent += "    "
    for a in axes:
        emit(f"{indent}d{a} = xa{a} - p{a}[jb]")
    emit(f"{indent}r2 = " + " + ".join(f"d{a} * d{a}" for a in axes))
    # counted in the working dtype, exact (< 2^24), so that no int64 lane narrows the vectors
    emit(f"{indent}count += F(1.0) if r2 < r2max else zero")
    emit(f"{indent}r = math.sqrt(r2)")
    emit(f"{indent}q = r * inv_h")
    emit(f"{indent}inv_r = F(1.0) / r")
    emit(f"{indent}ab = field[jb]")
    for k, t in enumerate(tables):
        for line in _kernel_lines(k, t, literal):
            emit(f"{indent}{line}")
        # a coincident neighbour (r = 0) adds no gradient: ∇W(0) = 0 by symmetry
        emit(f"{indent}sc{k} = gs{k} * df{k} * inv_r if (r2 < r2k{k} and r2 > zero) else zero")
        emit(f"{indent}vs{k} = vol[{k}, jb] * sc{k}")
        emit(f"{indent}vas{k} = vs{k} * ab")
        for a in axes:
            emit(f"{indent}g{k}_{a} += vas{k} * d{a}")
            if want_s:
                emit(f"{indent}s{k}_{a} += vs{k} * d{a}")
    for k in range(nk):
        for a in axes:
            emit(f"    out_g[{k}, t, {a}] = g{k}_{a}")
            if want_s:
                emit(f"    out_s[{k}, t, {a}] = s{k}_{a}")
    emit("    out_count[t] = int(count)")
    emit("return candidates")
    labels = ", ".join(f"{t.kind}:{t.coef.shape[0]} pieces, κ = {t.kappa}" for t in tables)
    return "\n".join([
        f'"""Generated by sphstudy.passes: d = {dim}, kernels ({labels}), '
        f'{"Σ V A ∇W and Σ V ∇W" if want_s else "Σ V A ∇W"}, {dtype.name}."""',
        "import math",
        "",
        "import numba as nb",
        "import numpy as np",
        "",
        f"F = {name}",
        "",
        "",
        '@nb.njit(cache=True, error_model="numpy", fastmath={"reassoc", "nsz"})',
        f"def gradient_pass({pos_args}, vol, field, targets, origin, cell_size, shape, start, "
        "reach, h, out_g, out_s, out_count):",
        "    zero = F(0.0)",
        "    inv_h = F(1.0) / h",
        *("    " + line for line in body),
        "",
    ])  # fmt: skip


def _load(source: str):
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    if digest in _LOADED:
        return _LOADED[digest]
    path = pass_cache_dir() / f"gradient_{digest}.py"
    if not path.exists() or path.read_text() != source:
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(source)
        os.replace(partial, path)  # ranks writing the same text at once: any one wins, whole
    name = f"sphstudy_generated_gradient_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _LOADED[digest] = module.gradient_pass
    return module.gradient_pass


def gradient_pass(kernels, dim: int, want_s: bool, dtype):
    r"""The compiled pass for these kernels (in order), dimension, sums and dtype.

    The returned function takes the cell-sorted position columns ``p0..p{d-1}``, the
    volumes (n_kernels, n), the field (n,), the cell-sorted target indices, the cell
    list's ``origin``, ``cell_size``, ``shape``, ``start`` and ``reach``, one ``h``, and
    writes, for target t and kernel k, :math:`\sum_b V_b A_b \nabla W_{ab}` to
    ``out_g[k, t]``, :math:`\sum_b V_b \nabla W_{ab}` to ``out_s[k, t]`` (when
    ``want_s``) and the number of particles within the largest support (self
    included) to ``out_count[t]``.
    """
    dtype = np.dtype(dtype)
    tables = [k.table(dim, dtype) for k in kernels]
    return _load(gradient_source(tables, dim, bool(want_s), dtype))
