"""Executing cases over MPI: rank groups side by side, one decomposed box per case.

The campaign layer (specs, planning, HDF5, resume) builds on :func:`run_cases`;
today it serves ``sphstudy case``, which takes its grid from the command line.
All communication goes through :mod:`sphstudy.domain`.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from .case import build_periodic_set, evaluate_set
from .domain import Domain, rank_grid, split_for_cases
from .fields import PlaneWave
from .kernels import get_kernel
from .lattice import size_box

__all__ = ["CaseParams", "expand", "run_cases", "auto_ranks_per_case", "PARTICLES_PER_RANK"]

# Below ~1e5 particles per rank the halo and the reductions outweigh the work.
PARTICLES_PER_RANK = 100_000


@dataclass(frozen=True)
class CaseParams:
    """One particle set and everything evaluated on it."""

    dim: int
    dx_over_h: float
    h_over_lambda: float
    sigma_over_dx: float
    seed: int
    kernels: tuple
    gradients: tuple
    laplacians: tuple = ()
    volume: str = "nominal"
    gaussian_kappa: float | None = None

    def kernel_objects(self):
        return [get_kernel(k, kappa=self.gaussian_kappa) if k == "gaussian" else get_kernel(k)
                for k in self.kernels]  # fmt: skip

    def geometry(self):
        kappa = max(k.kappa for k in self.kernel_objects())
        return size_box(self.dim, self.dx_over_h, self.h_over_lambda, kappa)


def expand(dim, dx_over_h, h_over_lambda, sigma_over_dx, seeds, **common):
    """Cartesian product of the list-valued axes into cases."""
    return [CaseParams(dim, d, hl, s, seed, **common)
            for d, hl, s, seed in itertools.product(dx_over_h, h_over_lambda, sigma_over_dx,
                                                    seeds)]  # fmt: skip


def auto_ranks_per_case(cases, world_size: int) -> int:
    """Enough ranks for the largest case (≥ PARTICLES_PER_RANK each) and no more."""
    largest = max(c.geometry().n_particles for c in cases)
    return max(1, min(world_size, math.ceil(largest / PARTICLES_PER_RANK)))


def run_cases(cases, comm, ranks_per_case="auto", grid=None, dump=False):
    """Run ``cases`` over ``comm``; world rank 0 returns every result, other ranks None.

    Each case is validated (box size, rank grid) on every rank before any work,
    so an impossible case is refused with the same message everywhere.
    """
    size = comm.Get_size()
    if ranks_per_case == "auto":
        ranks_per_case = auto_ranks_per_case(cases, size)
    ranks_per_case = int(ranks_per_case)
    if not 1 <= ranks_per_case <= size:
        raise ValueError(f"ranks_per_case must be auto or an integer in [1, {size}], "
                         f"got {ranks_per_case}")  # fmt: skip
    n_groups = size // ranks_per_case
    group_sizes = {ranks_per_case, size - ranks_per_case * (n_groups - 1)}
    for case in cases:  # the same checks on every rank, before any work
        for group_size in group_sizes:
            rank_grid(group_size, case.dim, case.geometry().n, grid)
    group, color, n_groups = split_for_cases(comm, ranks_per_case)
    mine = []
    for index, case in enumerate(cases):
        if index % n_groups != color:
            continue
        mine.append((index, _run_one(case, group, grid, dump)))
    gathered = comm.gather(mine if group.Get_rank() == 0 else [], root=0)
    group.Free()
    if comm.Get_rank() != 0:
        return None
    results = sorted(itertools.chain.from_iterable(gathered), key=lambda item: item[0])
    return [r for _, r in results]


def _run_one(case, comm, grid, dump):
    t0 = time.perf_counter()
    geom = case.geometry()
    kernels = case.kernel_objects()
    domain = Domain.for_box(comm, geom, grid)
    pset = build_periodic_set(geom, case.sigma_over_dx, case.seed, domain=domain)
    wave = PlaneWave(geom.wave_vector)
    result = evaluate_set(pset, kernels, wave, case.gradients, case.laplacians, case.volume)
    est = result.pop("estimates")
    out = {
        "case": case.__dict__ | {"kernels": list(case.kernels)},
        "geometry": geom.as_dict(),
        "ranks": comm.Get_size(),
        "rank_grid": list(domain.dims),
        "kernels": result["kernels"],
        "neighbours": result["neighbours"],
        "timings": result["timings"],
    }
    if dump:
        owned = slice(0, pset.n_owned)
        local = {
            "gids": pset.gids[owned],
            "ghosts": np.array([pset.positions.shape[0] - pset.n_owned]),
            "owned": np.array([pset.n_owned]),
            "coords": np.asarray(domain.coords)[None, :],
        }
        for label, by_est in est.gradients.items():
            for name, g in by_est.items():
                local[f"gradient/{label}/{name}"] = g
        parts = comm.gather(local, root=0)
        if comm.Get_rank() == 0:
            out["particles"] = {key: np.concatenate([p[key] for p in parts]) for key in local}
    out["timings"]["total"] = time.perf_counter() - t0
    return out
