"""The real program under mpiexec at 1, 2, 3 and 4 ranks (MPICH wheel, oversubscribed).

Results are matched by global particle id against the single-rank run.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphstudy.core.lattice import size_box
from sphstudy.core.operators import FIXED_H_GRADIENTS

pytestmark = pytest.mark.mpi

BIN = Path(sys.executable).parent
MPIEXEC = BIN / "mpiexec"
KERNELS = "cubic,wendland_c4"
# Δx/h = 0.7 puts the halo edge (κh = 2.86Δx) between lattice planes, so that
# the analytic ghost count does not hinge on round-off at the edge.
BOX = ["--dim", "3", "--dx-over-h", "0.7", "--h-over-lambda", "0.1"]


def _run(n_ranks, args, tmp_path, timeout=240, check=True):
    dump = tmp_path / f"dump_{n_ranks}_{abs(hash(tuple(args)))}.npz"
    cmd = [str(MPIEXEC), "-n", str(n_ranks), sys.executable, "-m", "sphstudy.cli", "case",
           *args, "--dump", str(dump), "--format", "json"]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, dump


SIGMAS = ("0", "0.3")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(σ/Δx, ranks) → (that σ's particles by gid as ``group0/…``, its records as JSON).

    One launch per rank count runs both σ/Δx, one particle set after the other (a launch
    is ~1 s of start-up per rank on top of the work).  The dump holds each set's particles
    as ``group{i}``, i in the order of the records that first name the set (``_case``)."""
    tmp = tmp_path_factory.mktemp("mpi")
    out = {}
    for n_ranks in (1, 2, 3, 4):
        args = ["--kernels", KERNELS, *BOX, "--sigma-over-dx", ",".join(SIGMAS),
                "--ranks-per-case", str(n_ranks)]  # fmt: skip
        proc, dump = _run(n_ranks, args, tmp)
        records, data = json.loads(proc.stdout), np.load(dump)
        order = list(dict.fromkeys(r["params"]["sigma_over_dx"] for r in records))
        assert sorted(order) == sorted(float(s) for s in SIGMAS), order
        for sigma in SIGMAS:
            group = f"group{order.index(float(sigma))}/"
            mine = {"group0/" + k[len(group):]: data[k] for k in data.files if k.startswith(group)}
            text = json.dumps([r for r in records if r["params"]["sigma_over_dx"] == float(sigma)])
            out[sigma, n_ranks] = (mine, text)
    return out


def _by_gid(data, key):
    order = np.argsort(data["group0/gids"])
    return data[f"group0/{key}"][order]


@pytest.mark.parametrize("sigma", SIGMAS)
@pytest.mark.parametrize("n_ranks", [2, 3, 4])
def test_every_particle_matches_the_single_rank_run(runs, sigma, n_ranks):
    # given the same box on 1 rank and on n ranks
    one, _ = runs[sigma, 1]
    many, _ = runs[sigma, n_ranks]
    # then each particle, matched by global id, has the same gradient to round-off
    for kernel in KERNELS.split(","):
        for name in FIXED_H_GRADIENTS:
            key = f"gradient/{kernel}/{name}"
            want, got = _by_gid(one, key), _by_gid(many, key)
            assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want)), key


@pytest.mark.parametrize("sigma", SIGMAS)
@pytest.mark.parametrize("n_ranks", [2, 3, 4])
def test_l2_norms_match_the_single_rank_run(runs, sigma, n_ranks):
    one, many = _l2(runs[sigma, 1][1]), _l2(runs[sigma, n_ranks][1])
    assert set(one) == {(k, e) for k in KERNELS.split(",") for e in FIXED_H_GRADIENTS}
    for key, l2 in one.items():
        assert many[key] == pytest.approx(l2, rel=1e-12), key


def _l2(stdout):
    """``{(kernel, estimator): L2}`` of the records `sphstudy case --format json` printed."""
    return {(r["params"]["kernel"], r["params"]["estimator"]): r["metrics"]["l2"]
            for r in json.loads(stdout)}


@pytest.mark.parametrize("n_ranks", [3, pytest.param(4, marks=pytest.mark.slow)])
def test_migration_conserves_particles_at_large_disorder(n_ranks, tmp_path):
    # given σ/Δx = 1: many particles move into other ranks' slabs, some across the wrap
    args = ["--kernels", "cubic", *BOX, "--sigma-over-dx", "1.0", "--estimators", "standard",
            "--ranks-per-case", str(n_ranks)]  # fmt: skip
    _, dump = _run(n_ranks, args, tmp_path)
    data = np.load(dump)
    n_total = size_box(3, 0.7, 0.1, 2.0).n_particles
    # then every global id is owned exactly once
    np.testing.assert_array_equal(np.sort(data["group0/gids"]), np.arange(n_total))
    assert data["group0/owned"].sum() == n_total


def _planes(lo, hi, dx):
    """Lattice planes (j + ½)Δx, j ∈ ℤ (periodic images included), in [lo, hi)."""
    return math.ceil(hi / dx - 0.5) - math.ceil(lo / dx - 0.5)


@pytest.mark.parametrize("n_ranks", [1, 2, 3, 4])
def test_ghost_counts_on_a_perfect_lattice_are_the_analytic_ones(runs, n_ranks):
    data, _ = runs["0", n_ranks]
    geom = size_box(3, 0.7, 0.1, 2.0)
    width = geom.support_radius
    dims = {1: (1, 1, 1), 2: (2, 1, 1), 3: (3, 1, 1), 4: (2, 2, 1)}[n_ranks]
    for coords, ghosts in zip(data["group0/coords"], data["group0/ghosts"], strict=True):
        own, ext = 1, 1
        for axis in range(3):
            slab = geom.box_length / dims[axis]
            lo, hi = coords[axis] * slab, (coords[axis] + 1) * slab
            own *= _planes(lo, hi, geom.dx)
            ext *= _planes(lo - width, hi + width, geom.dx)
        assert ghosts == ext - own


@pytest.mark.slow
def test_rank_groups_run_cases_side_by_side(tmp_path):
    # given two cases on 4 ranks in groups of 2
    args = ["--kernels", "cubic", "--dim", "3", "--dx-over-h", "0.8,1.0", "--h-over-lambda",
            "0.1", "--estimators", "standard,corrected", "--ranks-per-case", "2"]  # fmt: skip
    proc, _ = _run(4, args, tmp_path)
    import json

    results = {r["case_id"]: r for r in json.loads(proc.stdout)}
    serial, _ = _run(1, args[:-1] + ["1"], tmp_path)
    serial_results = {r["case_id"]: r for r in json.loads(serial.stdout)}
    # then each particle set ran on its own group of 2 and gives the single-rank norms
    assert {r["geometry"]["ranks"] for r in results.values()} == {2}
    assert len({r["geometry"]["dx_over_h"] for r in results.values()}) == 2
    assert set(results) == set(serial_results) and len(results) == 4
    for case_id, s in serial_results.items():
        assert results[case_id]["metrics"]["l2"] == pytest.approx(s["metrics"]["l2"], rel=1e-12)


def test_impossible_rank_grid_is_refused_before_any_work(tmp_path):
    # given a 1D box of 2 lattice planes and 4 ranks
    args = ["--kernels", "cubic", "--dim", "1", "--dx-over-h", "4", "--h-over-lambda", "0.2",
            "--ranks-per-case", "4"]  # fmt: skip
    proc, dump = _run(4, args, tmp_path, check=False)
    assert proc.returncode == 2
    assert "more ranks along an axis than the box has lattice planes" in proc.stderr
    assert "use at most 2 ranks per axis" in proc.stderr
    assert proc.stderr.count("sphstudy: error:") == 1  # said once, not by every rank
    assert not dump.exists()


@pytest.mark.slow
def test_support_wider_than_a_slab_reaches_further_ranks(tmp_path):
    # given 4 slabs of width L/4 = 0.25 and a support κh ≈ 0.4 that spans two of them
    args = ["--kernels", "cubic", "--dim", "3", "--dx-over-h", "0.7", "--h-over-lambda", "0.2",
            "--sigma-over-dx", "0.3", "--estimators", "standard,corrected,rk1"]  # fmt: skip
    geom = size_box(3, 0.7, 0.2, 2.0)
    assert geom.support_radius > geom.box_length / 4
    _, one = _run(1, [*args, "--ranks-per-case", "1"], tmp_path)
    _, four = _run(4, [*args, "--ranks-per-case", "4", "--rank-grid", "4,1,1"], tmp_path)
    one, four = np.load(one), np.load(four)
    # then the ghosts still hold every neighbour: results match the single rank
    for name in ("standard", "corrected", "rk1"):
        key = f"gradient/cubic/{name}"
        want, got = _by_gid(one, key), _by_gid(four, key)
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want)), name


def test_summation_volumes_reach_the_ghosts_by_the_field_exchange(tmp_path):
    # given summation volumes, computed on owned particles and sent to ghosts
    args = ["--kernels", "cubic", *BOX, "--sigma-over-dx", "0.3", "--volume", "summation",
            "--estimators", "standard,corrected"]  # fmt: skip
    _, one = _run(1, [*args, "--ranks-per-case", "1"], tmp_path)
    _, four = _run(4, [*args, "--ranks-per-case", "4"], tmp_path)
    one, four = np.load(one), np.load(four)
    for name in ("standard", "corrected"):
        key = f"gradient/cubic/{name}"
        want, got = _by_gid(one, key), _by_gid(four, key)
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want)), name


EMPTY_RANK_SCRIPT = """
import json, sys
from mpi4py import MPI
from sphstudy.particles.case import build_periodic_set, evaluate_set
from sphstudy.parallel.domain import Domain
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box

comm = MPI.COMM_WORLD
geom = size_box(1, 1.0, 0.3, 2.0)  # 7 particles over 4 ranks, displaced by up to ~2 Δx
domain = Domain.for_box(comm, geom) if comm.Get_size() > 1 else None
pset = build_periodic_set(geom, 2.0, 3, domain=domain)
owned = comm.allgather(pset.n_owned)
res = evaluate_set(pset, [get_kernel("cubic")], PlaneWave(geom.wave_vector),
                   ("standard", "shepard", "corrected", "rk1"))
norms = {k: v["l2"] for k, v in res["kernels"]["cubic"]["gradient"].items()}
if comm.Get_rank() == 0:
    print(json.dumps({"owned": owned, "l2": norms}))
"""


def test_a_rank_that_owns_no_particle_joins_every_reduction(tmp_path):
    # given a tiny 1D box so disordered that one of 4 ranks owns no particle
    script = tmp_path / "empty_rank.py"
    script.write_text(EMPTY_RANK_SCRIPT)
    out = {}
    for n in (1, 4):
        # when it is evaluated on 1 and on 4 ranks
        proc = subprocess.run([str(MPIEXEC), "-n", str(n), sys.executable, str(script)],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
        out[n] = json.loads(proc.stdout)
    # then the empty rank neither fails nor hangs, and the norms agree with one rank
    assert 0 in out[4]["owned"]
    for name, l2 in out[1]["l2"].items():
        assert out[4]["l2"][name] == pytest.approx(l2, rel=1e-12), name
