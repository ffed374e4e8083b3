"""Decomposition arithmetic (pure functions, no MPI), the single-rank Domain, the launch check."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphstudy.parallel.domain import (
    block_range,
    coords_to_rank,
    launch_problem,
    owner_coords,
    rank_grid,
)

DEMO = Path(__file__).resolve().parents[1] / "campaigns" / "demo.toml"


@pytest.mark.parametrize(("n", "parts"), [(12, 1), (12, 5), (7, 3), (10, 4)])
def test_block_ranges_tile_the_planes(n, parts):
    ranges = [block_range(n, parts, c) for c in range(parts)]
    assert ranges[0][0] == 0 and ranges[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(ranges[:-1], ranges[1:], strict=True))
    # each plane's lattice point (i + ½)/n lies in its slab
    for c, (lo, hi) in enumerate(ranges):
        centres = (np.arange(lo, hi) + 0.5) / n
        assert np.all((centres >= c / parts) & (centres < (c + 1) / parts))


def test_rank_grid_is_balanced_and_checked():
    assert rank_grid(4, 3, 10) == (2, 2, 1)
    assert rank_grid(3, 3, 10) == (3, 1, 1)
    assert rank_grid(6, 2, 10, given=(3, 2)) == (3, 2)
    with pytest.raises(ValueError, match="must multiply to 4"):
        rank_grid(4, 3, 10, given=(2, 1, 1))
    with pytest.raises(ValueError, match="at most 2 ranks per axis"):
        rank_grid(4, 1, 2)


def test_owner_and_rank_arithmetic_is_row_major():
    dims = (2, 3)
    coords = owner_coords(np.array([[0.1, 0.1], [0.9, 0.5], [0.999999, 0.999999]]), 1.0, dims)
    assert coords.tolist() == [[0, 0], [1, 1], [1, 2]]
    assert coords_to_rank(coords, dims).tolist() == [0, 4, 5]


def test_reductions_are_safe_on_an_empty_rank():
    from mpi4py import MPI

    from sphstudy.core import metrics
    from sphstudy.parallel.domain import Domain

    # given a rank holding no particles at all
    empty = metrics.partial_sums(np.empty((0, 3)), np.empty((0, 3)), np.empty(0), 0.9)
    assert empty["volume"] == 0.0 and empty["max_error"] == 0.0
    # when its sums are reduced, they contribute zeros and no NaN
    domain = Domain(MPI.COMM_SELF, 3, 4, 1.0)
    total = domain.reduce_sums(empty, metrics.SUM_KEYS, metrics.MAX_KEYS)
    assert all(total[k] == 0.0 for k in metrics.SUM_KEYS + metrics.MAX_KEYS)


def test_auto_ranks_per_case_gives_enough_and_no_more():
    from sphstudy.campaign.runner import PARTICLES_PER_RANK, resolve_ranks_per_case
    from sphstudy.core.lattice import size_box

    small = size_box(3, 0.7, 0.1, 2.0)  # 14³ particles: one rank
    assert resolve_ranks_per_case(4, "auto", [small]) == 1
    large = size_box(3, 0.5, 0.02, 2.0)
    enough = -(-large.n_particles // PARTICLES_PER_RANK)
    assert resolve_ranks_per_case(64, "auto", [large]) == enough
    assert resolve_ranks_per_case(4, "auto", [large]) == 4  # never more than there are
    with pytest.raises(ValueError, match=r"auto or an integer in \[1, 4\]"):
        resolve_ranks_per_case(4, "many", [small])
    with pytest.raises(ValueError, match="more ranks along an axis"):
        resolve_ranks_per_case(4, 4, [size_box(1, 4.0, 0.2, 2.0)])


# ------------------------------------------------------------------ launch under Slurm
@pytest.mark.parametrize(("env", "size", "refused"), [
    ({}, 1, None),                                                    # no Slurm
    ({"SLURM_NTASKS": "1"}, 1, None),                                 # a 1-task job
    ({"SLURM_NTASKS": "4", "SLURM_STEP_NUM_TASKS": "4"}, 4, None),    # srun --mpi=pmi2
    ({"SLURM_NTASKS": "1", "SLURM_STEP_NUM_TASKS": "1"}, 4, None),    # mpiexec's ranks
    ({"SLURM_NTASKS": "4", "SLURM_STEP_NUM_TASKS": "4"}, 1, "one of 4 tasks"),  # --mpi=none
    ({"SLURM_NTASKS": "4"}, 1, "this job has 4 Slurm tasks"),         # no launcher at all
    ({"SLURM_NPROCS": "3"}, 1, "this job has 3 Slurm tasks"),         # old Slurm's name
    ({"SLURM_NTASKS": "x"}, 1, None),                                 # nothing to judge by
])  # fmt: skip
def test_launch_problem_refuses_unconnected_slurm_tasks(env, size, refused):
    problem = launch_problem(env, size)
    if refused is None:
        assert problem is None
    else:
        assert refused in problem and "srun --mpi=pmi2" in problem and "mpiexec" in problem


def test_run_in_a_multi_task_job_without_launcher_exits_with_the_reason(tmp_path):
    # given `sphstudy run` started once in a 2-task allocation (no mpiexec, no srun)
    env = dict(os.environ, SLURM_NTASKS="2")
    env.pop("SLURM_STEP_NUM_TASKS", None)
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "run", str(DEMO), "-o",
                           str(tmp_path / "x.h5")], capture_output=True, text=True, env=env,
                          timeout=120)  # fmt: skip
    # then it refuses in one line, before writing anything
    assert proc.returncode == 2
    assert proc.stderr.startswith("sphstudy: error: this job has 2 Slurm tasks")
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "x.h5.journal").exists()
