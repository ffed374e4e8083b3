"""The 2D Taylor–Green vortex (Re = 100, t = 0.5) by each viscous operator: docs/dynamics.md.

    .venv/bin/python tools/tgv_table.py [N ...]     (default 32 64)

The decay rate is the least-squares slope of ln of the RMS speed over t ∈ [0.1, 0.5]
(exact: 8π²/Re); the velocity error is the RMS of |v − v_exact| over the exact amplitude.
"""

import math
import sys

import numpy as np
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.viscous import (
    OPERATORS,
    fluid_step,
    fluid_time_step,
    taylor_green,
    taylor_green_exact,
)
from sphstudy.parallel.domain import Domain

T_END, FIT_FROM, REYNOLDS = 0.5, 0.1, 100.0


def main(sizes):
    exact = 8 * math.pi**2 / REYNOLDS
    print(f"| n | operator | decay rate (exact {exact:.4f}) | velocity error | "
          "density range | steps |")
    print("|---:|---|---:|---:|---:|---:|")
    for operator in OPERATORS:
        for n in sizes:
            domain = Domain(MPI.COMM_SELF, 2, n, 1.0)
            state, law = taylor_green(domain, n, get_kernel("quintic"), REYNOLDS, operator)
            times, speeds = [], []
            while state.time < T_END * (1 - 1e-12):
                fluid_step(state, law, min(fluid_time_step(state, law), T_END - state.time))
                if state.time >= FIT_FROM:
                    times.append(state.time)
                    speeds.append(math.sqrt(law.mass * (state.velocities**2).sum()))
            rate = -np.polyfit(times, np.log(speeds), 1)[0]
            error = math.sqrt(np.mean(((state.velocities - taylor_green_exact(
                state.positions, state.time, law.nu)) ** 2).sum(axis=1))) / (
                math.exp(-exact * state.time) / math.sqrt(2))  # fmt: skip
            print(f"| {n} | {operator} | {rate:.4f} | {error:.3f} | "
                  f"{state.rho.min():.4f}–{state.rho.max():.4f} | {state.steps} |", flush=True)
            domain.free()


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [32, 64])
