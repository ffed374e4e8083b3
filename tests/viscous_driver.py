"""Run a viscous benchmark for a number of steps under mpiexec and dump every particle by gid:
the jittered Taylor–Green vortex (24², Re = 100), plane Poiseuille flow (16² between walls)
the lid-driven cavity (16², Re = 100) or the jittered vortex with the transport velocity
(``vortex_transport``, p_b = ρ₀c₀²).

Usage: ``mpiexec -n N python -m tests.viscous_driver OPERATOR STEPS FLOWS OUT.npz``, FLOWS
comma-separated of ``vortex``, ``poiseuille``, ``cavity``, ``vortex_transport``.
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


def _flow(comm, flow, operator, kernel):
    if flow == "poiseuille":
        domain = poiseuille_domain(comm, 2, 16, wall_layers(kernel, 1 / 1.3))
        state, law, _ = poiseuille(domain, 16, kernel, operator=operator)
    elif flow == "cavity":
        domain = cavity_domain(comm, 16, wall_layers(kernel, 1 / 1.3))
        state, law, _ = lid_driven_cavity(domain, 16, kernel, operator=operator)
    else:
        domain = Domain(comm, 2, 24, 1.0)
        state, law = taylor_green(domain, 24, kernel, operator=operator, sigma_over_dx=0.1,
                                  seed=7, transport=1.0 if flow == "vortex_transport" else 0.0)
    return domain, state, law


def main(operator, steps, flows, out_path):
    """Each of the comma-separated ``flows`` in turn, their particles in one file (keys
    prefixed ``FLOW_``): one launch serves several flows."""
    comm = MPI.COMM_WORLD
    kernel = get_kernel("quintic")
    local = {}
    for flow in flows.split(","):
        domain, state, law = _flow(comm, flow, operator, kernel)
        for _ in range(int(steps)):
            fluid_step(state, law, fluid_time_step(state, law))
        local |= {f"{flow}_gids": state.gids, f"{flow}_positions": state.positions,
                  f"{flow}_velocities": state.velocities, f"{flow}_rho": state.rho}
        domain.free()
    save_by_gid(comm, local, out_path)


if __name__ == "__main__":
    main(*sys.argv[1:5])
