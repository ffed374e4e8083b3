r"""Source text from the registry's declarations: the per-pair sums and the finishing step.

Each sum (:class:`sphstudy.core.estimators.Sum`) is declared once, as a product of pair
symbols; every pass is generated as Python source (:mod:`sphstudy.core.passes` at one h,
:mod:`sphstudy.core.general` for the general pass and the pass for an h per particle),
and this module writes the parts they share:

* :func:`term_parts` reads a term: its sign, its product, the symbols it reads;
* :func:`render` writes a term for one pass, given what each symbol is called there
  and the value (a literal or a loop variable) of each free index;
* :func:`shared_products` writes a pass's per-pair updates with each product that two or
  more of them share computed once (the compile time of a pass grows with its count of
  operations, not its count of sums);
* :func:`entries` lists a sum's entries (index values, flat offset), and with
  ``symmetric`` only the independent ones, each with the offsets it fills;
* :func:`finishing_source` writes ``finish_target``, which calls each estimator's
  finishing function (:mod:`sphstudy.core.finishing`) where the pass holds its sums, and
  :func:`declarations_digest` names every source the generated text depends on without
  showing it (the finishing functions, the contract, the registry), so that a change
  there is a new module rather than a stale cached one.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import inspect
import itertools
import re

from sphstudy.core import contract, estimators, finishing
from sphstudy.core.contract import finishing_entries, slot_size

__all__ = ["AXIS_INDICES", "PAIR_INDICES", "term_parts", "render", "shared_products",
           "entries", "zero_at_self", "finishing_source", "declarations_digest"]

AXIS_INDICES = "ijg"
PAIR_INDICES = "mn"
_TOKEN = re.compile(r"\b(x|kv|mu)\[([ijgmn])\]|\b([A-Za-z_]\w*)\b|(\d+\.\d*(?:e[-+]?\d+)?)")
_SCALAR_SYMBOLS = {name for name in estimators.PAIR_SYMBOLS if "[" not in name}
_INDEXED_SYMBOLS = {name.split("[")[0] for name in estimators.PAIR_SYMBOLS if "[" in name}


def _check_product(node, term):
    """Only products of symbols, indexed symbols and constants (and one leading sign)."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        _check_product(node.left, term)
        _check_product(node.right, term)
    elif isinstance(node, ast.Name):
        if node.id not in _SCALAR_SYMBOLS:
            raise ValueError(f"sum term {term!r}: {node.id!r} is no pair symbol; allowed: "
                             f"{', '.join(estimators.PAIR_SYMBOLS)}")  # fmt: skip
    elif isinstance(node, ast.Subscript):
        if not (isinstance(node.value, ast.Name) and node.value.id in _INDEXED_SYMBOLS
                and isinstance(node.slice, ast.Name)
                and node.slice.id in AXIS_INDICES + PAIR_INDICES):
            raise ValueError(f"sum term {term!r}: {ast.unparse(node)!r} is no indexed pair "
                             "symbol (x[i], kv[m], mu[m])")  # fmt: skip
    elif not (isinstance(node, ast.Constant) and isinstance(node.value, float)):
        raise ValueError(f"sum term {term!r} must be a product of pair symbols and float "
                         f"constants; {ast.unparse(node)!r} is not")  # fmt: skip


@functools.cache
def term_parts(term: str) -> tuple[int, str, frozenset]:
    """``(sign, product, symbols)`` of a declared term: −1 where it starts with ``-``
    (the pass subtracts the product), the product's text, and the pair symbols it reads
    (``x``, ``kv``, ``mu`` for the indexed ones)."""
    text = term.strip()
    sign = -1 if text.startswith("-") else 1
    body = text[1:].strip() if sign < 0 else text
    _check_product(ast.parse(body, mode="eval").body, term)
    symbols = frozenset(m.group(1) or m.group(3) for m in _TOKEN.finditer(body)
                        if m.group(1) or m.group(3))  # fmt: skip
    return sign, body, symbols


def zero_at_self(term: str) -> bool:
    """The term vanishes for a particle paired with itself (x = 0: it has a factor x, sc,
    kv, mu or A_b − A_a)."""
    return bool(term_parts(term)[2] & {"x", "sc", "kv", "mu", "dab"})


def render(term: str, names: dict, index: dict, literal=repr) -> str:
    """The product of ``term`` as one pass writes it: each scalar symbol replaced by
    ``names[symbol]``, each indexed one by ``names[symbol](value)`` with the value that
    ``index`` gives its index letter, and each constant by ``literal(value)``."""

    def swap(m):
        if m.group(1):
            return names[m.group(1)](index[m.group(2)])
        if m.group(3):
            if m.group(3) not in names:
                raise ValueError(f"this pass provides no pair symbol {m.group(3)!r} "
                                 f"(term {term!r}); it has {', '.join(sorted(names))}")
            return names[m.group(3)]
        return literal(float(m.group(4)))

    return _TOKEN.sub(swap, term_parts(term)[1])


def _spine(node) -> tuple:
    """A product as the key of its left spine: ``a * b * c`` is ``((a * b) * c)``, the key
    ``(a, b, c)``, each factor an atom's text or (parenthesised) a product's own key."""
    factors = []
    while isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        factors.append(node.right)
        node = node.left
    factors.append(node)
    return tuple(_spine(f) if isinstance(f, ast.BinOp) else ast.unparse(f)
                 for f in reversed(factors))


def shared_products(updates, temp: str = "pp") -> list[str]:
    r"""Lines ``register op product`` for ``updates`` (``(register, op, product)``), with
    every left part of a product that two or more share (its first factors, or a
    parenthesised factor) bound once to a temporary ``{temp}{n}`` before its first use.

    Each temporary is the value the product it replaces computed in the same order
    (``a * b * c`` is ``(a * b) * c``: a shared ``a * b`` is that product's left operand),
    so the arithmetic is unchanged; the generated function has ~2 operations a sum
    instead of ~5 (``V_b`` read, three products, the add), and numba's typing, SSA
    and lowering, which take most of a pass's compile time, scale with the operations.
    """
    keys = [_spine(ast.parse(product, mode="eval").body) for _, _, product in updates]
    uses: dict = {}

    def count(key):
        for n in range(1, len(key) + 1):
            uses[key[:n]] = uses.get(key[:n], 0) + 1
        for factor in key:
            if isinstance(factor, tuple):
                count(factor)

    for key in keys:
        count(key)
    names: dict = {}
    lines: list[str] = []

    def text(key) -> str:
        """The expression of ``key``, binding shared left parts (the whole included)."""
        if key in names:
            return names[key]
        expr = None
        for n in range(1, len(key) + 1):
            part = key[:n]
            if part in names:
                expr = names[part]
                continue
            factor = key[n - 1]
            factor_text = f"({text(factor)})" if isinstance(factor, tuple) else factor
            expr = factor_text if expr is None else f"{expr} * {factor_text}"
            if uses[part] > 1 and (n > 1 or isinstance(factor, tuple)
                                   or factor.endswith("]")):  # a product, or an array read
                names[part] = f"{temp}{len(names)}"
                lines.append(f"{names[part]} = {expr}")
                expr = names[part]
        return expr

    for (register, op, _), key in zip(updates, keys, strict=True):
        lines.append(f"{register} {op} {text(key)}")
    return lines


def entries(entry, dim: int, symmetric: bool = False) -> list[tuple[dict, list[int]]]:
    """The entries of a sum in dimension ``dim``: ``({letter: value}, [flat offsets])``,
    row-major; with ``symmetric`` (and a sum declared symmetric) one per independent
    entry (axis indices i ≤ j ≤ …), with the offsets of all its permutations."""
    ns = dim * (dim + 1) // 2
    letters = entry.index
    ranges = [range(dim) if c in AXIS_INDICES else range(ns) for c in letters]
    sizes = [len(r) for r in ranges]

    def flat(values):
        at = 0
        for v, size in zip(values, sizes, strict=True):
            at = at * size + v
        return at

    out = []
    for values in itertools.product(*ranges):
        if symmetric and entry.symmetric:
            axis = [v for v, c in zip(values, letters, strict=True) if c in AXIS_INDICES]
            if axis != sorted(axis):
                continue
            where = [i for i, c in enumerate(letters) if c in AXIS_INDICES]
            offsets = set()
            for perm in itertools.permutations(axis):
                moved = list(values)
                for i, v in zip(where, perm, strict=True):
                    moved[i] = v
                offsets.add(flat(moved))
            out.append((dict(zip(letters, values, strict=True)), sorted(offsets)))
        else:
            out.append((dict(zip(letters, values, strict=True)), [flat(values)]))
    assert sum(len(o) for _, o in out) == slot_size(letters, dim)
    return out


def finishing_source(flags: int | None = None) -> list[str]:
    """Source lines of ``finish_target(acc, t, a_val, grad_h, dim, cond_limit, est_off,
    o_density, work, cond, out_grad, out_lap, out_flag, out_cond, out_density)`` (``cond``
    a float64 scratch of 9 for the κ₁ of an estimator's matrices): per kernel k,
    every estimator whose sums the pass holds (its row of ``est_off``,
    :func:`sphstudy.core.contract.finishing_offsets`, starts ≥ 0) finished by its
    function into ``out_grad[k, index, t]`` or ``out_lap[k, index, t]``, the κ₁ of each
    matrix it inverts into ``out_cond[k, row, t]`` and its fallbacks' bits into
    ``out_flag[k, t]``; Σ V W (``acc[k, o_density]``, where held) into ``out_density``.

    With need bits ``flags`` it is one pass's own, inlined into it, and holds only the
    estimators whose groups they include (a skipped estimator's inlined code still costs:
    ~85 ns a target for all of them); without, it holds every estimator and is called (the
    module all specialised passes share, :func:`sphstudy.core.passes.shared_finishing`, and
    the general passes)."""
    held = None if flags is None else set(contract.groups_of(flags))
    lines = []
    calls = []
    for row, (kind, index, entry) in enumerate(finishing_entries()):
        if held is not None and not set(estimators.needs_of(entry)) <= held:
            continue
        module, function = entry.finish.split(":")
        alias = f"finish_{kind}_{entry.name}"
        lines.append(f"from {module} import {function} as {alias}")
        out = (f"out_grad[k, {index}, t]" if kind == "gradient"
               else f"out_lap[k, {index}, t:t + 1]")  # fmt: skip
        call = [f"if est_off[{row}, 0] >= 0:  # {kind} {entry.name}"]
        if entry.inverts:
            call.append(f"    cond[:{len(entry.inverts)}] = np.nan")
        call.append(f"    bits = {alias}(acc[k], est_off[{row}], a_val, grad_h[t], dim, "
                    f"cond_limit, work, {out}, cond)")
        for i, matrix in enumerate(entry.inverts):
            c = estimators.CONDITIONED.index(matrix)
            call.append(f"    if not math.isnan(cond[{i}]):")
            call.append(f"        out_cond[k, {c}, t] = cond[{i}]")
            call.append(f"    if bits & {1 << i}:")
            call.append(f"        fl |= {estimators.FALLBACK_BITS[matrix]}")
        calls += call
    options = ', inline="always"' if held is not None else ""
    lines += ["", "", f"@nb.njit(cache=True, fastmath=False{options})",
              "def finish_target(acc, t, a_val, grad_h, dim, cond_limit, est_off, o_density, "
              "work, cond, out_grad, out_lap, out_flag, out_cond, out_density):",
              '    """Every estimator the pass holds the sums of, for target row t."""',
              "    for k in range(acc.shape[0]):",
              "        fl = 0",
              "        if o_density >= 0:",
              "            out_density[k, t] = acc[k, o_density]"]
    lines += ["        " + line for line in calls]
    lines += ["        out_flag[k, t] = fl", ""]
    return lines


@functools.cache
def declarations_digest() -> str:
    """A digest of what generated text calls or reads without showing it: the finishing
    functions, the contract (their modules' source) and the registry (its entries).  Once
    per process."""
    modules = {finishing, contract}
    modules |= {importlib.import_module(e.finish.split(":")[0]) for _, _, e in finishing_entries()}
    text = "".join(sorted(inspect.getsource(m) for m in modules))
    text += repr(estimators.sum_groups()) + repr(finishing_entries())
    return hashlib.sha256(text.encode()).hexdigest()[:16]
