"""One viscous step against one standard-gradient pass on the same particles (issue 36).

    .venv/bin/python tools/viscous_cost.py [N] [REPEATS]     (default 100, 5)

On the lid-driven cavity of N × N fluid particles (quintic, h = 1.3Δx, its walls included,
one rank, warm): the seconds of one rate evaluation (``fluid_rates``: the halo, the cell
list, the walls' pass and the fluid pass — the whole of one kick–drift–kick step but its
migration, since the step evaluates the rates once) for each viscous operator, against one
pass of the standard gradient (``sphstudy.core.operators.evaluate``) over the same positions,
targets and halo.  The median of REPEATS, every figure from this one run.
"""

import statistics
import sys
import time

import numpy as np
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from sphstudy.dynamics.viscous import (
    OPERATORS,
    cavity_domain,
    fluid_rates,
    lid_driven_cavity,
    wall_layers,
)


def _median(fn, repeats):
    fn()  # warm (compiled, caches loaded)
    seconds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - t0)
    return statistics.median(seconds)


def main(n=100, repeats=5):
    kernel = get_kernel("quintic")
    layers = wall_layers(kernel, 1 / 1.3)
    rows = []
    for operator in OPERATORS:
        domain = cavity_domain(MPI.COMM_SELF, n, layers)
        state, law, _ = lid_driven_cavity(domain, n, kernel, operator=operator)
        rows.append((operator, _median(lambda s=state, lw=law: fluid_rates(s, lw), repeats)))
    # the standard gradient of one field on the same particles: targets the fluid, every
    # particle (walls) a neighbour, the periodic-free cavity needing no images
    fluid = ~state.wall
    positions = np.ascontiguousarray(np.concatenate([state.positions[fluid],
                                                     state.positions[~fluid]]))  # fmt: skip
    volumes = np.full(len(positions), law.mass / law.rho0)
    field = np.sin(2 * np.pi * positions[:, 0])
    standard = _median(lambda: evaluate(positions, int(fluid.sum()), volumes, field, [kernel],
                                        float(law.h), gradients=("standard",)), repeats)
    print(f"cavity {n}² fluid + walls ({len(positions):,} particles), quintic, h = 1.3Δx, "
          f"one rank, median of {repeats}")
    print("| what | seconds | over the standard-gradient pass |")
    print("|---|---:|---:|")
    print(f"| standard-gradient pass | {standard:.4f} | 1.00 |")
    for operator, seconds in rows:
        print(f"| one step's rates, {operator} | {seconds:.4f} | {seconds / standard:.2f} |")


if __name__ == "__main__":
    main(*map(int, sys.argv[1:3]))
