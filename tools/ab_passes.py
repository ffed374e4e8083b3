"""A/B of the numba passes: this checkout's sphstudy/core/operators.py against another commit's.

Both versions run in one process on the same particle set, alternated, best of N each,
so machine noise hits them alike.  The set is the variable-h bench's: a 48³ lattice
graded along x at a = 0.5 (σ/Δx = 0.1, Δx/h = 0.8, cubic), cells for the largest support.

    .venv/bin/python tools/ab_passes.py COMMIT [--estimator standard|corrected|...] [--repeat 6]

Prints, per h form, the best seconds of each and their ratio (this / COMMIT).
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("commit")
    parser.add_argument("--estimator", default="standard")
    parser.add_argument("--repeat", type=int, default=6)
    args = parser.parse_args()
    base = ROOT / "sphstudy" / "_ab_base_operators.py"  # a sibling, for its relative imports
    base.write_text(subprocess.run(["git", "show", f"{args.commit}:sphstudy/core/operators.py"],
                                   cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    try:
        _compare(args)
    finally:
        base.unlink()


def _compare(args) -> None:
    from mpi4py import MPI

    from sphstudy import _ab_base_operators as before
    from sphstudy.core import operators as now
    from sphstudy.core.estimators import H_FORMS
    from sphstudy.core.kernels import get_kernel
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.parallel.domain import Domain
    from sphstudy.scenes import get_scene

    kernel = get_kernel("cubic")
    params = {"dim": 3, "dx_over_h": 0.8, "h_over_lambda": 1 / (48 * 0.8), "sigma_over_dx": 0.1,
              "seed": 0, "direction": [1, 0, 0], "grading": 0.5, "graded_axes": [0]}
    scene = get_scene("graded")(params)
    geom = scene.geometry(kernel.kappa, 10**9)
    domain = Domain.for_box(MPI.COMM_SELF.Dup(), geom)
    pset = scene.build(geom, domain, np.float64)
    n = pset.positions.shape[0]
    volumes = np.ascontiguousarray(np.broadcast_to(np.asarray(pset.nominal_volume, float), (n,)))
    values = np.sin(pset.positions[:, 0])
    cells = build_cell_list(pset.positions, kernel.kappa * float(np.max(pset.h)))
    grad_h = np.zeros((pset.n_targets, 3))  # (read by standard_gradh only)
    print(f"# tools/ab_passes.py {args.commit} --estimator {args.estimator} --repeat "
          f"{args.repeat}: {pset.n_targets:,} particles")
    for form in H_FORMS if args.estimator != "standard_gradh" else ("gather",):
        def run(module, form=form):
            return module.evaluate(pset.positions, pset.n_targets, volumes, values, [kernel],
                                   pset.h, (args.estimator,), cells=cells, h_form=form,
                                   grad_h=grad_h)  # fmt: skip

        best = {"now": np.inf, args.commit: np.inf}
        run(before), run(now)  # compile or load, untimed
        for _ in range(args.repeat):
            for label, module in ((args.commit, before), ("now", now)):
                t0 = time.perf_counter()
                run(module)
                best[label] = min(best[label], time.perf_counter() - t0)
        print(f"{form:12s} {args.commit} {best[args.commit]:.3f} s  now {best['now']:.3f} s  "
              f"now/{args.commit} {best['now'] / best[args.commit]:.3f}")
    domain.free()


if __name__ == "__main__":
    main()
