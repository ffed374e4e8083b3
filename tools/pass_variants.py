"""A/B of the generated passes: this checkout's sphstudy/core/passes.py against a commit's.

Both generated passes run in one process on the same set, alternated, best of N each, so
machine noise hits them alike: the bench's periodic lattice (cubic, Δx/h = 0.5, σ = 0,
one h), the field sin 2πx, nominal volumes.  First the standard pass alone, then, with
``--estimators``, ``operators.evaluate`` of all six gradients (cubic) and of 4 kernels ×
5 estimators (the bench's), with the commit's passes swapped into the operators.  With
``--parts`` this checkout's pass is also timed with parts of its candidate loop removed by
editing its source (no sqrt and division, no kernel, an empty pair sum, the rows alone),
which says where a pass's time goes.

    .venv/bin/python tools/pass_variants.py COMMIT [--n 96] [--dtype float64,float32] [--parts]
                                                   [--estimators]

Prints, per dtype, the best seconds of each, their ratio (this / COMMIT), ns per candidate,
and how far apart the two passes' gradients are (relative to the largest).  COMMIT's
passes.py is imported against this checkout's contract and finishing, so it must be one
whose passes are generated from the registry's declarations (from the commit that
introduced sphstudy/core/sum_source.py on); for older ones, tools/compare_with.sh times
two whole checkouts.
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# source edits of the candidate loop; each names a part whose cost the difference measures
PARTS = {
    "no sqrt or division": [("r = math.sqrt(r2)", "r = r2"), ("inv_r = F(1.0) / r", "inv_r = r2")],
    "no kernel": [("df0 = d0_0 if q < F(1.0) else df0", "df0 = q")],
    "empty pair": [("s_G_0_0 += vol0[i] * sc0 * b * d0", "s_G_0_0 += d0"),
                   ("s_G_0_1 += vol0[i] * sc0 * b * d1", "s_G_0_1 += d1"),
                   ("s_G_0_2 += vol0[i] * sc0 * b * d2", "s_G_0_2 += r2")],
    "rows only": [("for i in range(n_read):", "for i in range(0):")],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("commit")
    parser.add_argument("--n", type=int, default=96)
    parser.add_argument("--dtype", default="float64,float32")
    parser.add_argument("--repeat", type=int, default=4)
    parser.add_argument("--parts", action="store_true")
    parser.add_argument("--estimators", action="store_true")
    args = parser.parse_args()
    base = ROOT / "sphstudy" / "_ab_base_passes.py"  # a sibling, for its relative imports
    base.write_text(subprocess.run(["git", "show", f"{args.commit}:sphstudy/core/passes.py"],
                                   cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    try:
        for name in args.dtype.split(","):
            _compare(args, np.dtype(name))
    finally:
        base.unlink()


def _compare(args, dtype) -> None:
    from sphstudy import _ab_base_passes as before
    from sphstudy.core import passes as now
    from sphstudy.core.boxes import BoxGeometry
    from sphstudy.core.kernels import get_kernel
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.core.operators import sorted_columns
    from sphstudy.particles.case import build_periodic_set

    kernel = get_kernel("cubic")
    dx = 1.0 / args.n
    h = 2.0 * dx
    geom = BoxGeometry(3, args.n, 1.0, dx, h, 0.5, h, h, 1, (1, 0, 0), kernel.kappa)
    pset = build_periodic_set(geom, dtype=dtype)
    n_all, n_targets = pset.positions.shape[0], pset.n_targets
    cells = build_cell_list(pset.positions, kernel.kappa * h)
    order = cells.order
    rank = np.empty_like(order)
    rank[order] = np.arange(n_all)
    walk = np.sort(rank[:n_targets])
    columns = sorted_columns(pset.positions, order, dtype)
    grid = (walk, order[walk], cells.origin, float(cells.cell_size), cells.shape, cells.start,
            cells.reach, dtype.type(h))  # fmt: skip
    vol = np.full((1, n_all), dx**3, dtype=dtype)
    field = np.sin(2 * np.pi * pset.positions[order, 0]).astype(dtype)
    table = [kernel.table(3, dtype)]
    source = now.gradient_source(table, 3, False, dtype)
    passes = {args.commit: _loader(before)(before.gradient_source(table, 3, False, dtype)),
              "this": now.load_pass(source)}
    if args.parts:
        for label, edits in PARTS.items():
            edited = source
            for old, new in edits:
                if old not in edited:
                    raise SystemExit(f"--parts: {old!r} is not in the generated pass")
                edited = edited.replace(old, new)
            passes[label] = now.load_pass(edited)
    best = dict.fromkeys(passes, np.inf)
    grads, candidates = {}, {}
    for _ in range(args.repeat):
        for label, fn in passes.items():
            grad = np.zeros((1, n_targets, 3), dtype)
            count = np.zeros(n_targets, np.int64)
            t0 = time.perf_counter()
            candidates[label] = fn(*columns, vol, field, *grid, grad, grad, count)
            best[label] = min(best[label], time.perf_counter() - t0)
            grads[label] = grad
    apart = (np.abs(grads["this"] - grads[args.commit]).max()
             / np.abs(grads[args.commit]).max())  # fmt: skip
    print(f"{dtype.name}, {args.n}³, best of {args.repeat}:")
    for label, seconds in best.items():
        print(f"  {label:>20}: {seconds:.3f} s, {seconds / best[args.commit]:.3f}× "
              f"{args.commit}, {seconds / candidates[label] * 1e9:.2f} ns per candidate")
    print(f"  gradients apart by {apart:.1e} of the largest")
    if args.estimators:
        _compare_estimators(args, pset, dtype, cells, before, now)


def _loader(passes):
    """A passes module's function that writes and imports a generated source (``load_pass``;
    ``_load`` before the pass contract had a module of its own)."""
    return getattr(passes, "load_pass", None) or passes._load


def _compare_estimators(args, pset, dtype, cells, before, now) -> None:
    """operators.evaluate of the bench's fused sets with either version's passes."""
    from sphstudy.core import operators

    _time_estimators(args, pset, dtype, cells, before, now, operators)


def _time_estimators(args, pset, dtype, cells, before, now, operators) -> None:
    """Each fused set timed with each version's passes swapped into ``operators``, alternated."""
    from sphstudy.core.kernels import get_kernel

    family = [get_kernel(k) for k in ("cubic", "wendland_c2", "wendland_c4", "wendland_c6")]
    sets = {"all six (cubic)": ([family[0]], operators.FIXED_H_GRADIENTS),
            "4 kernels × 5": (family, ("standard", "difference", "symmetric", "shepard",
                                       "corrected"))}  # fmt: skip
    n_all = pset.positions.shape[0]
    volumes = np.full(n_all, pset.nominal_volume)
    values = np.sin(2 * np.pi * pset.positions[:, 0])
    names = ("gradient_pass", "full_pass", "disorder_pass")
    versions = {args.commit: before, "this": now}
    for label, (kernels, gradients) in sets.items():
        best = dict.fromkeys(versions, np.inf)
        for _ in range(args.repeat):
            for version, module in versions.items():
                for name in names:  # the operators call the passes by these names
                    setattr(operators, name, getattr(module, name))
                t0 = time.perf_counter()
                operators.evaluate(pset.positions, pset.n_targets, volumes, values, kernels,
                                   pset.geom.h, gradients=gradients, cells=cells, dtype=dtype)
                best[version] = min(best[version], time.perf_counter() - t0)
        for name in names:
            setattr(operators, name, getattr(now, name))
        print(f"  {label}: {args.commit} {best[args.commit]:.3f} s, this {best['this']:.3f} s, "
              f"{best['this'] / best[args.commit]:.3f}×")


if __name__ == "__main__":
    main()
