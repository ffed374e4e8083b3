"""The 2D Taylor–Green vortex (Re = 100) by each viscous operator: docs/dynamics.md.

    .venv/bin/python tools/tgv_table.py [N ...] [--transport P_B] [--t-end T] [--fit-from T0]
                                        [--windows W] [--operators morris,...]

(default 32 64, no transport velocity, t = 0.5, fit from 0.1).  The decay rate is the
least-squares slope of ln of the RMS speed over t ∈ [T0, T] (exact: 8π²/Re); the velocity
error is the RMS of |v − v_exact| over the exact amplitude.  ``--transport`` is the
transport velocity's p_b over ρ₀c₀² (Adami, Hu & Adams 2013: 1); with it P₀ = 0.
``--windows W`` also prints each run's rate over successive windows of W from t = 0 (over
the exact rate): where a start's transient ends.
"""

import argparse
import math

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
from sphstudy.scenes.vortex import decay_rate

REYNOLDS = 100.0


def main(sizes, transport=0.0, t_end=0.5, fit_from=0.1, windows=0.0, operators=OPERATORS):
    exact = 8 * math.pi**2 / REYNOLDS
    print(f"| n | operator | decay rate (exact {exact:.4f}) | velocity error | "
          "density range | steps |")
    print("|---:|---|---:|---:|---:|---:|")
    for operator in operators:
        for n in sizes:
            domain = Domain(MPI.COMM_SELF, 2, n, 1.0)
            state, law = taylor_green(domain, n, get_kernel("quintic"), REYNOLDS, operator,
                                      background=0.0 if transport else 1.0,
                                      transport=transport)  # fmt: skip
            times, energies = [0.0], [0.5 * law.mass * (state.velocities**2).sum()]
            while state.time < t_end * (1 - 1e-12):
                fluid_step(state, law, min(fluid_time_step(state, law), t_end - state.time))
                times.append(state.time)
                energies.append(0.5 * law.mass * (state.velocities**2).sum())
            total = law.mass * n**2
            rate = decay_rate(times, energies, total, fit_from)
            error = math.sqrt(np.mean(((state.velocities - taylor_green_exact(
                state.positions, state.time, law.nu)) ** 2).sum(axis=1))) / (
                math.exp(-exact * state.time) / math.sqrt(2))  # fmt: skip
            print(f"| {n} | {operator} | {rate:.4f} | {error:.3f} | "
                  f"{state.rho.min():.4f}–{state.rho.max():.4f} | {state.steps} |", flush=True)
            if windows > 0:
                edges = np.arange(0.0, t_end - 1e-12, windows)
                print(f"  rate over windows of {windows:g} / exact: " + ", ".join(
                    f"{decay_rate(times, energies, total, lo, lo + windows) / exact:.2f}"
                    for lo in edges), flush=True)  # fmt: skip
            domain.free()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sizes", nargs="*", type=int, default=[32, 64])
    parser.add_argument("--transport", type=float, default=0.0)
    parser.add_argument("--t-end", type=float, default=0.5)
    parser.add_argument("--fit-from", type=float, default=0.1)
    parser.add_argument("--windows", type=float, default=0.0)
    parser.add_argument("--operators", default=",".join(OPERATORS))
    args = parser.parse_args()
    main(args.sizes, args.transport, args.t_end, args.fit_from, args.windows,
         args.operators.split(","))
