"""A/B in one process: a specialised pass with its finishing step as packaged or called.

The packaged pass inlines its finishing step unless an estimator it serves inverts a matrix
(:func:`sphstudy.core.passes._with_finishing`); the other calls it.  Both versions of the
full pass for one request run on the bench's periodic lattice (cubic,
Δx/h = 0.5, one h, sin 2πx, nominal volumes), alternated, best of ``--repeat`` each, so
machine noise hits them alike; prints their seconds and ratio, and how far apart their
gradients are.

    .venv/bin/python tools/finishing_ab.py [--n 64] [--estimators rk1] [--repeat 5]
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--estimators", default="rk1")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    from sphstudy.core import operators, passes
    from sphstudy.core.kernels import get_kernel
    from sphstudy.core.lattice import size_box
    from sphstudy.core.neighbours import build_cell_list
    from sphstudy.particles.case import build_periodic_set

    kernel = get_kernel("cubic")
    geom = size_box(3, 0.5, 1.0 / (args.n * 0.5), kernel.kappa)
    pset = build_periodic_set(geom, 0.0)
    values = np.sin(2 * np.pi * pset.positions[:, 0])
    volumes = np.full(pset.positions.shape[0], geom.dx**3)
    cells = build_cell_list(pset.positions, kernel.kappa * geom.h)
    gradients = tuple(args.estimators.split(","))

    packaged = passes._with_finishing
    best, grads = {}, {}
    for _ in range(args.repeat):
        called = functools.partial(packaged, inline=False)
        for label, writer in (("packaged", packaged), ("called", called)):
            passes._with_finishing = writer
            t0 = time.perf_counter()
            est = operators.evaluate(pset.positions, pset.n_targets, volumes, values, [kernel],
                                     geom.h, gradients, cells=cells)  # fmt: skip
            seconds = time.perf_counter() - t0
            if label in grads:  # the first call of each compiles or loads its pass
                best[label] = min(best.get(label, np.inf), seconds)
            grads[label] = est.gradients[kernel.label][gradients[-1]]
    passes._with_finishing = packaged
    apart = np.max(np.abs(grads["packaged"] - grads["called"])) / np.max(np.abs(grads["called"]))
    print(f"{'+'.join(gradients)} at {args.n}³: packaged {best['packaged']:.3f} s, called "
          f"{best['called']:.3f} s, packaged / called {best['packaged'] / best['called']:.3f}; "
          f"gradients apart by {apart:.1e} of the largest")


if __name__ == "__main__":
    main()
