"""Run a viscous benchmark for a number of steps under mpiexec and dump every particle by gid:
the jittered Taylor–Green vortex (24², Re = 100), plane Poiseuille flow (16² between walls)
or the lid-driven cavity (16², Re = 100).

Usage: ``mpiexec -n N python -m tests.viscous_driver OPERATOR STEPS [FLOW] OUT.npz``, FLOW
``vortex`` (the default), ``poiseuille`` or ``cavity``.
"""

import sys

from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.viscous import (
    cavity_domain,
    fluid_step,
    fluid_time_step,
    lid_driven_cavity,
    poiseuille,
    poiseuille_domain,
    taylor_green,
    wall_layers,
)
from sphstudy.parallel.domain import Domain
from tests.driver_io import save_by_gid


def main(operator, steps, flow, out_path):
    comm = MPI.COMM_WORLD
    kernel = get_kernel("quintic")
    if flow == "poiseuille":
        domain = poiseuille_domain(comm, 2, 16, wall_layers(kernel, 1 / 1.3))
        state, law, _ = poiseuille(domain, 16, kernel, operator=operator)
    elif flow == "cavity":
        domain = cavity_domain(comm, 16, wall_layers(kernel, 1 / 1.3))
        state, law, _ = lid_driven_cavity(domain, 16, kernel, operator=operator)
    else:
        domain = Domain(comm, 2, 24, 1.0)
        state, law = taylor_green(domain, 24, kernel, operator=operator, sigma_over_dx=0.1,
                                  seed=7)  # fmt: skip
    for _ in range(int(steps)):
        fluid_step(state, law, fluid_time_step(state, law))
    local = {"gids": state.gids, "positions": state.positions, "velocities": state.velocities,
             "rho": state.rho}
    save_by_gid(comm, local, out_path)
    domain.free()


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*(args if len(args) == 4 else [*args[:2], "vortex", args[2]]))
