r"""The passes that take any kernels, h and dimension at run time, generated from the registry.

Two passes, each written as Python source from the declared sums
(:mod:`sphstudy.core.sum_source`) and compiled once per dtype:

* the **general pass** (:func:`general_pass`) walks every target's neighbours, kernel by
  kernel, in any h form, and sums every declared group its need bits ask for; it is
  the reference the specialised passes of :mod:`sphstudy.core.passes` are tested
  against, and the pass for what no other one takes;
* the **pair-symmetric pass** (:func:`pair_symmetric_pass`), for an h per particle:
  each pair is visited once and added to both sides (seen from b, the same term with
  a and b exchanged: x → −x, V_b → V_a, A_b ↔ A_a, the kernel at b's side).  A side's
  kernel is the form's (``gather``: its own h; ``scatter``: the other's; ``mean_h``:
  h_ab; ``mean_kernel``: ½[W(h_a) + W(h_b)]), and a candidate counts for a side within
  that side's support.  It evaluates ∂W/∂r (and ∂W/∂h) on each side, not W, so it takes
  the groups whose terms read only :data:`PAIR_SYMMETRIC_SYMBOLS`
  (:func:`pair_symmetric_groups`); its per-particle sums are finished per target once
  the walk is over.

Both finish each target through the generated ``finish_target``
(:func:`sphstudy.core.sum_source.finishing_source`).  Kernels come as the stacked tables
of :mod:`sphstudy.core.tables`; the scratch row is the contract's compact layout for the
pass's need bits (:func:`sphstudy.core.contract.layout`), passed as ``offs`` (each
declared slot's offset, −1 where the pass does not hold it).
"""

from __future__ import annotations

import functools

from sphstudy.core import estimators
from sphstudy.core.contract import NEED_BITS, WORK_SHAPE
from sphstudy.core.passes import load_pass
from sphstudy.core.sum_source import (
    AXIS_INDICES,
    declarations_digest,
    render,
    term_parts,
    zero_at_self,
)
from sphstudy.core.tables import GATHER, MEAN_H, MEAN_KERNEL, SCATTER

__all__ = ["PAIR_SYMMETRIC_SYMBOLS", "all_slots", "pair_symmetric_groups", "general_source",
           "general_pass", "pair_symmetric_source", "pair_symmetric_pass"]

PAIR_SYMMETRIC_SYMBOLS = frozenset({"v", "b", "a", "dab", "sc", "x", "dwdh"})


def all_slots() -> list:
    """``(group, Sum)`` of every declared sum, in scratch-row order (the rows of ``offs``)."""
    return [(g, s) for g, sums in estimators.sum_groups().items() for s in sums]


def pair_symmetric_groups() -> tuple:
    """The groups the pair-symmetric pass can sum: their terms read no W, K or μ."""
    return tuple(g for g, sums in estimators.sum_groups().items()
                 if all(term_parts(s.term)[2] <= PAIR_SYMMETRIC_SYMBOLS for s in sums))


def _flat(index: str) -> str:
    """The flat offset of entry ``index`` of a slot, with loop variables for its letters."""
    expr = ""
    for letter in index:
        size = "dim" if letter in AXIS_INDICES else "ns"
        expr = letter if not expr else f"({expr}) * {size} + {letter}"
    return expr or "0"


def _loops(index: str, body: list[str]) -> list[str]:
    """``body`` inside one loop per index letter (``range(dim)`` or ``range(ns)``)."""
    lines = []
    indent = ""
    for letter in index:
        size = "dim" if letter in AXIS_INDICES else "ns"
        lines.append(f"{indent}for {letter} in range({size}):")
        indent += "    "
    return lines + [indent + line for line in body]


def _dim_guard(axis: int, line: str) -> list[str]:
    return [line] if axis == 0 else [f"if dim > {axis}:", "    " + line]


def _accumulate(entry, names, row, registers) -> list[str]:
    """Lines adding the term of ``entry`` for one pair: scalar and vector slots into
    registers ``r_{name}[_axis]`` where ``registers``, else into the scratch row ``row``
    (the leading indices of an array, e.g. ``acc[k, ``) at the slot's offset."""
    sign, _, _ = term_parts(entry.term)
    op = "-=" if sign < 0 else "+="
    if registers and entry.index == "":
        return [f"r_{entry.name} {op} {render(entry.term, names, {})}"]
    if registers and entry.index == "i":
        lines = []
        for axis in range(3):
            lines += _dim_guard(axis, f"r_{entry.name}_{axis} {op} "
                                      f"{render(entry.term, names, {'i': str(axis)})}")
        return lines
    index = {letter: letter for letter in entry.index}
    return _loops(entry.index, [f"{row}o_{entry.name} + {_flat(entry.index)}] {op} "
                                f"{render(entry.term, names, index)}"])


def _register_lines(groups, to_row) -> tuple[list, list]:
    """(init, store) lines of the registers of the scalar and vector slots of ``groups``:
    zeroed per target and kernel, and written (added, with ``to_row`` '+=') to the row."""
    init, store = [], []
    sums = estimators.sum_groups()
    for g in groups:
        guard = [] if g == "basic" else [f"if need_{g}:"]
        pad = "" if g == "basic" else "    "
        for s in sums[g]:
            if s.index == "":
                init.append(f"r_{s.name} = zero")
                store += guard + [f"{pad}{to_row(f'o_{s.name}')} r_{s.name}"]
            elif s.index == "i":
                init += [f"r_{s.name}_{axis} = zero" for axis in range(3)]
                lines = []
                for axis in range(3):
                    lines += _dim_guard(axis, f"{to_row(f'o_{s.name} + {axis}')} "
                                              f"r_{s.name}_{axis}")
                store += guard + [pad + line for line in lines]
    return init, store


def _group_blocks(groups, names, row, registers=True) -> list[str]:
    """Each group's per-pair lines under its need guard (``basic`` unguarded)."""
    sums = estimators.sum_groups()
    lines = []
    for g in groups:
        block = [line for s in sums[g] for line in _accumulate(s, names, row, registers)]
        lines += block if g == "basic" else [f"if need_{g}:"] + ["    " + ln for ln in block]
    return lines


def _uses(groups, symbol) -> str:
    """A condition true where a needed group's terms read ``symbol`` (``False`` if none)."""
    sums = estimators.sum_groups()
    using = [g for g in groups if any(symbol in term_parts(s.term)[2] for s in sums[g])]
    if not using:
        return "False"
    return " or ".join("True" if g == "basic" else f"need_{g}" for g in using)


def _prologue(groups) -> list[str]:
    """Need flags and slot offsets, read once per call."""
    lines = [f"need_{g} = (flags & {NEED_BITS[g]}) != 0" for g in groups if g != "basic"]
    lines += [f"o_{s.name} = offs[{row}]" for row, (_, s) in enumerate(all_slots())]
    return lines


def _module(title: str, body: list[str]) -> str:
    return "\n".join([
        f'"""Generated by sphstudy.core.general: {title} (declarations '
        f'{declarations_digest()})."""',
        "import math",
        "",
        "import numba as nb",
        "import numpy as np",
        "",
        "from sphstudy.core.contract import sym_pairs",
        "from sphstudy.core.neighbours import candidate_ranges",
        "from sphstudy.core.tables import kernel_f_df, power, support_h, target_scales",
        # the finishing every specialised pass that inverts a matrix calls too: compiled
        # once per dtype for all of them (9 s each from an empty cache), not again here
        "from sphstudy.core.passes import shared_finishing",
        "",
        "finish_target = shared_finishing()",
        *body,
        "",
    ])  # fmt: skip


_GENERAL_NAMES = {"v": "v", "b": "b_val", "a": "a_val", "dab": "dab", "w": "w", "sc": "sc",
                  "dwdh": "dwdh", "x": lambda i: f"x[{i}]", "kv": lambda m: f"kv[{m}]",
                  "mu": lambda m: f"mu[{m}]"}  # fmt: skip

_KERNEL_TABLES = "kinds, kappas, npieces, edges, centres, coef, dcoef, norms"
_FINISHING_ARGS = ("est_off, o_density, cond_limit, out_grad, out_lap, out_flag, out_cond, "
                   "out_density")


# a candidate's x = x_a − x_b and r², as scalars (the unused axes zero): most candidates are
# rejected by the distance test that follows
_DISTANCE = """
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
""".strip("\n").split("\n")


def _general_pair_kernel() -> list[str]:
    """The general walk's kernel value ``w`` and ∂W/∂r ``dwdr`` of kernel k for one
    candidate in the pass's h form (``continue`` where it is outside every side's support)."""
    return f"""
if form == {GATHER}:
    if q >= kappa_k:
        continue
    f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
    w = wscale[k] * f
    dwdr = gscale[k] * df
elif form == {MEAN_KERNEL}:  # ½[W(h_a) + W(h_b)], each side where it reaches
    w = zero
    dwdr = zero
    qb = r * inv_hs[jb]
    if q >= kappa_k and qb >= kappa_k:
        continue
    if q < kappa_k:
        f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
        w += wscale[k] * f
        dwdr += gscale[k] * df
    if qb < kappa_k:
        f, df = kernel_f_df(qb, k, kinds, npieces, edges, centres, coef, dcoef)
        w += pws[k, jb] * f
        dwdr += pgs[k, jb] * df
    w *= 0.5
    dwdr *= 0.5
else:  # one kernel at h_b (scatter) or at h_ab = (h_a + h_b)/2
    if form == {SCATTER}:
        ih = inv_hs[jb]
        ws = pws[k, jb]
        gs = pgs[k, jb]
    elif hs[jb] == ha:  # the target's own scales: gather's bits
        ih = inv_h
        ws = wscale[k]
        gs = gscale[k]
    else:
        ih = 1.0 / (0.5 * (ha + hs[jb]))
        ws = norms[k] * power(ih, dim)
        gs = ws * ih
    qp = r * ih
    if qp >= kappa_k:
        continue
    f, df = kernel_f_df(qp, k, kinds, npieces, edges, centres, coef, dcoef)
    w = ws * f
    dwdr = gs * df""".strip("\n").split("\n")


def general_source() -> str:
    """The Python source of the general pass (see :func:`general_pass`)."""
    groups = tuple(estimators.sum_groups())
    init, store = _register_lines(groups, lambda at: f"acc[k, {at}] =")
    per_pair = [
        "v = vol[k, jb]",
        "b_val = field[jb]",
        "dab = b_val - a_val",
        "inv_r = 1.0 / r if r > 0.0 else 0.0",
        "sc = dwdr * inv_r",
        f"if {_uses(groups, 'dwdh')}:  # ∂W/∂h_a (the gather form)",
        "    dwdh = -inv_h * (dim * w + q * wscale[k] * df)",
        f"if {_uses(groups, 'kv')} or {_uses(groups, 'mu')}:",
        "    ir2 = inv_r * inv_r",
        "    for m in range(ns):",
        "        kv[m] = x[pk[m]] * x[pl[m]] * ir2",
        "        mu[m] = x[pk[m]] * x[pl[m]] * (0.5 if pk[m] == pl[m] else 1.0)",
        *_group_blocks(groups, _GENERAL_NAMES, "acc[k, "),
    ]
    walk = [
        "for run in range(n_runs):",
        "    for jb in range(ranges[run, 0], ranges[run, 1]):",
        *("        " + line for line in _DISTANCE),
        "        if r2 >= r2max:",
        "            continue",
        f"        if form != {GATHER}:  # the pair's own support (largest kernel)",
        "            if r2 >= (kappa_max * support_h(form, ha, hs[jb])) ** 2:",
        "                continue",
        "        x[0] = x0",
        "        x[1] = x1",
        "        x[2] = x2",
        "        if k == 0:",
        "            count += 1",
        "        r = math.sqrt(r2)",
        "        q = r * inv_h",
        *("        " + line for line in _general_pair_kernel()),
        *("        " + line for line in per_pair),
    ]
    body = [
        "", "",
        "@nb.njit(cache=True)",
        f"def general_pass(pos, vol, field, targets, origin, cell_size, shape, start, reach, "
        f"hs, form, grad_h, {_KERNEL_TABLES}, flags, offs, n_row, {_FINISHING_ARGS}, "
        "out_count):",
        '    """The general pass (sphstudy.core.general)."""',
        *("    " + line for line in _prologue(groups)),
        "    n_targets = targets.shape[0]",
        "    dim = pos.shape[1]",
        "    nk = kinds.shape[0]",
        "    ns = dim * (dim + 1) // 2",
        "    pk, pl = sym_pairs(dim)",
        "    acc = np.zeros((nk, max(n_row, 1)), dtype=pos.dtype)",
        "    zero = acc[0, 0]  # 0 in the working dtype",
        "    kappa_max = 0.0",
        "    h_max = 0.0",
        "    for k in range(nk):",
        "        kappa_max = max(kappa_max, kappas[k])",
        "    # per-particle scales for the forms that evaluate a kernel at the neighbour's h,",
        "    # written as target_scales writes the target's (one h for all: gather's bits)",
        f"    n_pp = pos.shape[0] if form != {GATHER} else 0",
        "    inv_hs = np.empty(n_pp, dtype=np.float64)",
        "    pws = np.empty((nk, n_pp), dtype=pos.dtype)",
        "    pgs = np.empty((nk, n_pp), dtype=pos.dtype)",
        "    for i in range(n_pp):",
        "        h_max = max(h_max, hs[i])",
        "        inv_hs[i] = 1.0 / hs[i]",
        "        for k in range(nk):",
        "            pws[k, i] = norms[k] * inv_hs[i] ** dim",
        "            pgs[k, i] = norms[k] * inv_hs[i] ** (dim + 1)",
        "    wscale = np.empty(nk, dtype=pos.dtype)",
        "    gscale = np.empty(nk, dtype=pos.dtype)",
        "    x = np.zeros(3, dtype=pos.dtype)",
        "    kv = np.zeros(6, dtype=pos.dtype)",
        "    mu = np.zeros(6, dtype=pos.dtype)",
        "    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)",
        f"    work = np.zeros({WORK_SHAPE}, dtype=pos.dtype)",
        "    cond = np.empty(9)  # the κ₁ of an estimator's matrices, in float64",
        "    for t in range(n_targets):",
        "        ia = targets[t]",
        "        acc[:, :] = zero",
        "        a_val = field[ia]",
        "        ha = hs[ia]",
        "        r2max, inv_h = target_scales(kappas, norms, ha, dim, wscale, gscale)",
        f"        if form != {GATHER}:  # a neighbour's h may widen the pair's support",
        "            r2max = max(r2max, (kappa_max * h_max) ** 2)",
        "        count = 0",
        "        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, "
        "ranges)",
        "        xa0 = pos[ia, 0]",
        "        xa1 = pos[ia, 1] if dim > 1 else pos[ia, 0]",
        "        xa2 = pos[ia, 2] if dim > 2 else pos[ia, 0]",
        "        for k in range(nk):  # a walk per kernel, its vector and scalar sums in registers",
        "            kappa_k = kappas[k]",
        "            dwdh = zero",
        *("            " + line for line in init),
        *("            " + line for line in walk),
        *("            " + line for line in store),
        "        out_count[t] = count",
        "        finish_target(acc, t, a_val, grad_h, dim, cond_limit, est_off, o_density, "
        "work, cond, out_grad, out_lap, out_flag, out_cond, out_density)",
    ]  # fmt: skip
    return _module("the general pass", body)


_A_SIDE = {"v": "vol[k, jb]", "b": "b_val", "a": "a_val", "dab": "dab", "sc": "scale_a",
           "dwdh": "dwdh_a", "x": lambda i: f"x[{i}]"}
_B_SIDE = {"v": "va", "b": "a_val", "a": "b_val", "dab": "dba", "sc": "scale_b",
           "dwdh": "dwdh_b", "x": lambda i: f"(-x[{i}])"}
_SELF = {"v": "va", "b": "a_val", "a": "a_val", "dwdh": "dwdh_self"}


def _side_scales() -> list[str]:
    """Lines setting ``scale_a`` (and ``dwdh_a``) of a pair seen from a in the pass's form."""
    tables = "kinds, npieces, edges, centres, coef, dcoef"
    return f"""
if form == {MEAN_H} and hb != ha:
    ih = 1.0 / h_a_side
    scale_a = side_scale(r, h_a_side, ih, norms[k] * power(ih, dim + 1), kappa_k, k, {tables})
elif form == {MEAN_KERNEL}:
    scale_a = 0.5 * (side_scale(r, ha, inv_h[ia], gscale[k, ia], kappa_k, k, {tables})
                     + side_scale(r, hb, inv_h[jb], gscale[k, jb], kappa_k, k, {tables}))
elif want_dh:  # (gather only) the grad-h term from the same kernel value
    scale_a, dwdh_a = side_terms(r, ha, inv_h[ia], gscale[k, ia], wscale[k, ia], kappa_k, k,
                                 dim, {tables})
else:  # the kernel at the h of a's side: a's own (gather, or h_ab = h_a) or b's
    ja = jb if form == {SCATTER} else ia
    scale_a = side_scale(r, hs[ja], inv_h[ja], gscale[k, ja], kappa_k, k, {tables})
""".strip("\n").split("\n")


def _b_side_scales() -> list[str]:
    """Lines setting ``scale_b`` (and ``dwdh_b``) of the pair seen from b."""
    tables = "kinds, npieces, edges, centres, coef, dcoef"
    return f"""
scale_b = scale_a
dwdh_b = dwdh_a
if want_dh:  # (gather only) b's own h, its kernel value once
    if hb != ha:
        scale_b, dwdh_b = side_terms(r, hb, inv_h[jb], gscale[k, jb], wscale[k, jb], kappa_k,
                                     k, dim, {tables})
elif not symmetric_form and hb != ha:  # equal h: a's side serves b
    jo = jb if form == {GATHER} else ia
    scale_b = side_scale(r, hs[jo], inv_h[jo], gscale[k, jo], kappa_k, k, {tables})
""".strip("\n").split("\n")


_SIDE_HELPERS = '''

@nb.njit(cache=True, inline="always")
def side_scale(r, h, inv_h, gscale, kappa_k, k, kinds, npieces, edges, centres, coef, dcoef):
    """∂W/∂r / r of kernel k at smoothing length h (0 beyond its support), in r's dtype."""
    if r >= kappa_k * h:
        return r - r
    f, df = kernel_f_df(r * inv_h, k, kinds, npieces, edges, centres, coef, dcoef)
    return gscale * df / r if r > 0 else r - r  # coincident: ∇W(0) = 0 by symmetry


@nb.njit(cache=True, inline="always")
def side_terms(r, h, inv_h, gscale, wscale, kappa_k, k, dim, kinds, npieces, edges, centres,
               coef, dcoef):
    """side_scale and ∂W/∂h = −(d W + q σ h^-d w'(q)) / h from one kernel value (apart from
    side_scale on purpose: one helper for both measured 3–5% slower where ∂W/∂h is unused)."""
    if r >= kappa_k * h:
        return r - r, r - r
    q = r * inv_h
    f, df = kernel_f_df(q, k, kinds, npieces, edges, centres, coef, dcoef)
    return (gscale * df / r if r > 0 else r - r), -wscale * inv_h * (dim * f + q * df)
'''.split("\n")


def _self_terms(groups) -> list[str]:
    """Lines setting the registers of the self pair's terms: only those without a factor
    that vanishes at x = 0 (scalars: the pass adds every other entry pair by pair)."""
    sums = estimators.sum_groups()
    self_terms = []
    for g in groups:
        block = []
        for s in sums[g]:
            if zero_at_self(s.term):
                continue
            if s.index:
                raise ValueError(f"sum {s.name}: a term that does not vanish at x = 0 must "
                                 "be a scalar for the pair-symmetric pass")  # fmt: skip
            sign = "-" if term_parts(s.term)[0] < 0 else ""
            block.append(f"r_{s.name} = {sign}({render(s.term, _SELF, {})})")
        if block:
            self_terms += (block if g == "basic"
                           else [f"if need_{g}:"] + ["    " + b for b in block])  # fmt: skip
    return self_terms


def _pair_symmetric_walk(pair) -> list[str]:
    """The pair-symmetric walk of one target and kernel: each candidate not taken from its
    own side, within either side's support, counted, then ``pair`` (the sums' lines)."""
    return [
        "for run in range(n_runs):",
        "    for jb in range(ranges[run, 0], ranges[run, 1]):",
        "        both = is_target[jb]",
        "        if both and jb <= ia:",
        "            continue  # self, or a pair already taken from jb's side",
        *("        " + line for line in _DISTANCE),
        "        if r2 >= r2_any:",
        "            continue",
        "        hb = hs[jb]",
        "        # the h that sets each side's support (the same for the symmetric forms)",
        "        h_a_side = support_h(form, ha, hb)",
        "        h_b_side = support_h(form, hb, ha)",
        "        reach_a = r2 < (kappa_max * h_a_side) ** 2",
        "        reach_b = both and r2 < (kappa_max * h_b_side) ** 2",
        "        if not (reach_a or reach_b):",
        "            continue",
        "        if k == 0:",
        "            if reach_a:",
        "                count += 1",
        "            if reach_b:",
        "                out_count[jb] += 1",
        "        r = math.sqrt(r2)",
        "        x[0] = x0",
        "        x[1] = x1",
        "        x[2] = x2",
        "        dwdh_a = zero",
        *("        " + line for line in pair),
    ]


def pair_symmetric_source() -> str:
    """The Python source of the pair-symmetric pass (see :func:`pair_symmetric_pass`)."""
    groups = pair_symmetric_groups()
    init, store = _register_lines(groups, lambda at: f"acc_p[k, ia, {at}] +=")
    self_terms = _self_terms(groups)
    pair = [
        *_side_scales(),
        "b_val = field[jb]",
        "dab = b_val - a_val",
        *_group_blocks(groups, _A_SIDE, "acc_p[k, ia, "),
        "if both:",
        *("    " + line for line in _b_side_scales()),
        "    dba = a_val - b_val",
        *("    " + line for line in _group_blocks(groups, _B_SIDE, "acc_p[k, jb, ",
                                                  registers=False)),
    ]
    walk = _pair_symmetric_walk(pair)
    body = _SIDE_HELPERS + [
        "", "",
        "@nb.njit(cache=True)",
        "def pair_symmetric_pass(pos, vol, field, targets, is_target, origin, cell_size, shape, "
        f"start, reach, hs, form, grad_h, {_KERNEL_TABLES}, flags, offs, acc_p, "
        f"{_FINISHING_ARGS}, out_count):",
        '    """The pair-symmetric pass (sphstudy.core.general)."""',
        *("    " + line for line in _prologue(groups)),
        "    n_targets = targets.shape[0]",
        "    n, dim = pos.shape",
        "    nk = kinds.shape[0]",
        f"    want_dh = {_uses(groups, 'dwdh')}",
        "    kappa_max = 0.0",
        "    for k in range(nk):",
        "        kappa_max = max(kappa_max, kappas[k])",
        "    inv_h = np.empty(n, dtype=pos.dtype)",
        "    gscale = np.empty((nk, n), dtype=pos.dtype)",
        "    wscale = np.empty((nk, n), dtype=pos.dtype)",
        "    h_max = 0.0",
        "    for i in range(n):",
        "        h_max = max(h_max, hs[i])",
        "        inv_h[i] = 1.0 / hs[i]",
        "        for k in range(nk):",
        "            gscale[k, i] = norms[k] * inv_h[i] ** (dim + 1)",
        "            wscale[k, i] = norms[k] * inv_h[i] ** dim",
        "    ranges = np.zeros(((2 * reach + 1) ** 2, 2), dtype=np.int64)",
        "    x = np.zeros(3, dtype=pos.dtype)",
        f"    symmetric_form = form == {MEAN_H} or form == {MEAN_KERNEL}",
        "    for t in range(n_targets):",
        "        ia = targets[t]",
        "        ha = hs[ia]",
        "        a_val = field[ia]",
        "        n_runs = candidate_ranges(pos, ia, origin, cell_size, shape, start, reach, "
        "ranges)",
        "        xa0 = pos[ia, 0]",
        "        xa1 = pos[ia, 1] if dim > 1 else pos[ia, 0]",
        "        xa2 = pos[ia, 2] if dim > 2 else pos[ia, 0]",
        "        zero = xa0 * 0.0",
        "        # no pair's support exceeds κ max(h_a, h_b): a bound that rejects the far",
        "        # candidates before their h is loaded",
        "        r2_any = (kappa_max * max(ha, h_max)) ** 2",
        "        for k in range(nk):",
        "            kappa_k = kappas[k]",
        "            va = vol[k, ia]",
        *("            " + line for line in init),
        "            dwdh_self = zero",
        "            if want_dh:  # the self pair's ∂W(0, h_a)/∂h_a = −d W(0)/h_a",
        "                f0, _ = kernel_f_df(0.0, k, kinds, npieces, edges, centres, coef, "
        "dcoef)",
        "                dwdh_self = -wscale[k, ia] * inv_h[ia] * dim * f0",
        *("            " + line for line in self_terms),
        "            count = 1  # self",
        *("            " + line for line in walk),
        "            if k == 0:",
        "                out_count[ia] += count",
        *("            " + line for line in store),
        f"    work = np.zeros({WORK_SHAPE}, dtype=pos.dtype)",
        "    cond = np.empty(9)  # the κ₁ of an estimator's matrices, in float64",
        "    # a target's row, C-contiguous as every other caller's of finish_target (a view",
        "    # of acc_p would compile it again for its layout)",
        "    acc = np.empty((acc_p.shape[0], acc_p.shape[2]), dtype=acc_p.dtype)",
        "    for t in range(n_targets):  # every pair is in: finish the targets",
        "        ia = targets[t]",
        "        for k in range(acc.shape[0]):",
        "            for m in range(acc.shape[1]):",
        "                acc[k, m] = acc_p[k, ia, m]",
        "        finish_target(acc, t, field[ia], grad_h, dim, cond_limit, est_off, "
        "o_density, work, cond, out_grad, out_lap, out_flag, out_cond, out_density)",
    ]  # fmt: skip
    return _module("the pair-symmetric pass", body)


@functools.cache
def general_pass():
    r"""The compiled general pass.

    Takes the cell-sorted positions (n, d), volumes (n_kernels, n), field (n,), the
    cell-sorted targets, the cell list's ``origin``, ``cell_size``, ``shape``, ``start``,
    ``reach``, the per-particle ``hs``, the h form's code
    (:data:`~sphstudy.core.tables.FORM_CODES`),
    ∇h per target (read by sums of ∂W/∂h), the kernels' stacked tables
    (:func:`~sphstudy.core.tables.stack_tables`), the need bits, ``offs`` (each declared
    slot's offset, :func:`all_slots` order, −1 where not held) and the row's length, the
    finishing offsets (:func:`~sphstudy.core.contract.finishing_offsets`) and Σ V W's
    offset (−1 where not held), the condition limit, and writes per target row (sorted
    order) ``out_grad`` (nk, n_gradients, n_targets, d), ``out_lap`` (nk,
    n_laplacians, n_targets), ``out_flag`` (nk, n_targets), ``out_cond`` (nk,
    n_conditioned, n_targets), ``out_density`` (nk, n_targets) and ``out_count``.
    """
    return load_pass(general_source(), "general_pass")


@functools.cache
def pair_symmetric_pass():
    """The compiled pair-symmetric pass: the arguments of :func:`general_pass` with the
    per-particle ``is_target`` mask after the targets, and the per-particle sums
    ``acc_p`` (nk, n, row length), zeroed, before the finishing arguments; ``out_count``
    is per particle (n,)."""
    return load_pass(pair_symmetric_source(), "pair_symmetric_pass")
