"""Integrate a jittered periodic lattice under mpiexec and dump the final state by global id.

Usage: ``mpiexec -n N python -m tests.dynamics_driver SETTINGS.toml OUT.npz`` (see
:func:`tests.scene_driver.launch`).  The settings name the kernel, n, Δx/h, P₀, the
form, the artificial stress, the h rule, the jitter σ/Δx and the number of CFL steps;
rank 0 writes gids, positions, velocities and h of every particle (sorted by gid), the
time reached, and the total momentum with its scale Σ m|v|.
"""

import sys
import tomllib

import numpy as np
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import gaussian_displacements
from sphstudy.dynamics.motion import Forces, integrate, lattice_density, momentum, start_state
from sphstudy.parallel.domain import Domain


def main(settings_path, out_path):
    comm = MPI.COMM_WORLD
    with open(settings_path, "rb") as f:
        s = tomllib.load(f)
    n, kernel = s["n"], get_kernel(s["kernel"])
    h = 1.0 / s["dx_over_h"]
    domain = Domain(comm, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    positions = sites + s["sigma_over_dx"] * gaussian_displacements(gids, 3, s["seed"])
    forces = Forces(kernel, h, 1.0, lattice_density(kernel, 3, 1.0, h), s["pressure0"],
                    form=s["form"], stress_epsilon=s.get("stress_epsilon", 0.0),
                    h_rule=s.get("h_rule", "constant"))  # fmt: skip
    state = start_state(domain, positions, gids)
    integrate(state, forces, s["steps"], cfl=0.25)
    total, scale = momentum(state, forces)
    h = state.h if state.h is not None else np.full(state.gids.size, forces.h)
    parts = comm.gather((state.gids, state.positions, state.velocities, h), root=0)
    if comm.Get_rank() == 0:
        ids = np.concatenate([p[0] for p in parts])
        order = np.argsort(ids)
        np.savez(out_path, gids=ids[order],
                 positions=np.concatenate([p[1] for p in parts])[order],
                 velocities=np.concatenate([p[2] for p in parts])[order],
                 h=np.concatenate([p[3] for p in parts])[order],
                 momentum=total, scale=scale, time=state.time, steps=state.steps)  # fmt: skip
    domain.free()


if __name__ == "__main__":
    main(*sys.argv[1:3])
