"""The benchmark reports every issue-7 figure beside its target (numbers are not asserted:
speed is measured in benchmarks, never in timed tests)."""

import math

import numpy as np
import pytest

from sphstudy.bench.measure import format_table, format_varied_h, run_bench, run_varied_h
from sphstudy.core.kernels import get_kernel


@pytest.mark.slow
def test_bench_reports_each_figure_beside_its_target():
    result = run_bench(n=12, dx_over_h=0.7, repeat=1)
    figures = {t["figure"]: t for t in result["targets"]}
    assert len(figures) == 7
    for t in figures.values():
        assert math.isfinite(t["measured"]) and t["measured"] > 0
        assert t["target"].split()[0] in (">=", "<=", "<") and isinstance(t["met"], bool)
    table = format_table(result)
    assert "| figure (issue 7) | measured | target | met |" in table
    assert all(name in table for name in figures)
    # and the pairs counted are the lattice's: every particle of the perfect 12³ lattice has
    # the lattice vectors j ≠ 0 with |j| Δx/h < κ = 2 as neighbours
    reach = np.arange(-3, 4)
    j = np.stack(np.meshgrid(reach, reach, reach), -1).reshape(-1, 3)
    r = np.sqrt((j**2).sum(axis=1)) * 0.7
    per_particle = int(np.count_nonzero((r > 0) & (r < 2.0)))
    assert result["pairs"] == 12**3 * per_particle


@pytest.mark.slow
def test_warm_up_loads_every_compiled_pass_for_the_campaigns_precision_and_kernels():
    # given a fresh view of the dispatchers, when a float32 campaign of two kernels, the
    # standard and corrected gradients and both volumes warms up
    from sphstudy.campaign.runner import warm_up
    from sphstudy.core.contract import NEED_BITS
    from sphstudy.core.general import general_pass, pair_symmetric_pass
    from sphstudy.core.passes import disorder_pass, full_pass, nearest_pass

    kernels = [get_kernel("cubic"), get_kernel("wendland_c2")]
    warm_up({"dim": 3, "precision": "float32", "operators": ["gradient"], "laplacians": []},
            [(kernels, ("standard", "corrected"), ["nominal", "summation"])])  # fmt: skip
    # then the passes specialised for those kernels and sums (the corrected gradient's, each
    # kernel's Shepard sum for its summation volumes, the disorder statistics'), the
    # pair-symmetric pass of an h per particle and the general pass hold a float32
    # specialisation, so no case's timing includes loading any of them
    specialised = [full_pass(kernels, 3, NEED_BITS["matrix"], np.float32)]
    specialised += [full_pass([k], 3, NEED_BITS["shepard"], np.float32) for k in kernels]
    specialised += [disorder_pass(kernels, 3, np.float32), nearest_pass(3, np.float32)]
    for dispatcher in (*specialised, pair_symmetric_pass(), general_pass()):
        assert any("float32" in str(sig[0]) for sig in dispatcher.signatures), dispatcher


@pytest.mark.slow
def test_bench_measures_what_an_h_per_particle_costs():
    # given a small box measured with one h and with h varying by 10% below it
    result = run_varied_h(n=10, dx_over_h=0.7, repeat=1)
    # then both passes have a throughput for each, and the table says the command
    assert [r["estimators"] for r in result["rows"]] == ["standard", "all six fused"]
    for r in result["rows"]:
        assert r["constant_pairs_per_second"] > 0 and r["varying_pairs_per_second"] > 0
    assert format_varied_h(result).startswith("# sphstudy bench --h-spread 0.1 --n 10")


@pytest.mark.slow
@pytest.mark.mpi
def test_bench_times_a_relaxation_step_against_a_gradient_pass_on_two_ranks():
    import subprocess
    import sys
    from pathlib import Path

    # given the benchmark started as a user starts it, under mpiexec on 2 ranks
    mpiexec = Path(sys.executable).parent / "mpiexec"
    proc = subprocess.run([str(mpiexec), "-n", "2", sys.executable, "-m", "sphstudy.cli", "bench",
                           "--dynamics", "--n", "12", "--dx-over-h", "0.7", "--repeat", "1"],
                          capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).parent.parent)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    # then one table (rank 0 alone prints), with the pairs of the 12³ lattice, both timings
    # and the figure beside its target
    out = proc.stdout
    assert out.count("# mpiexec -n 2 sphstudy bench --dynamics --n 12") == 1
    reach = np.arange(-3, 4)
    j = np.stack(np.meshgrid(reach, reach, reach), -1).reshape(-1, 3)
    pairs = 12**3 * int(np.count_nonzero((lambda r: (r > 0) & (r < 2.0))(
        np.sqrt((j**2).sum(axis=1)) * 0.7)))
    assert f"1,728 particles on 2 ranks, {pairs:,} pairs" in out
    assert "| relaxation step / standard-gradient pass |" in out and "| <= 3 |" in out


@pytest.mark.slow
def test_vs_c_checks_the_c_reference_and_reports_the_ratios_and_the_walk():
    # given a small box, when sphstudy's standard gradient is timed against the C loop
    from sphstudy.bench.c_reference import compiler
    from sphstudy.bench.measure import format_vs_c, run_vs_c

    if compiler() is None:
        pytest.skip("no C compiler on this machine")
    # (Δx/h = 0.7: no lattice neighbour sits at r = 2h, where round-off alone would decide)
    result = run_vs_c(n=12, dx_over_h=0.7, repeat=1)
    # then the C gradient agreed with sphstudy's to round-off before any time was used, both
    # counted every pair of the lattice, and the walk's anatomy adds up
    assert result["max_relative_difference"]["float64"] <= 1e-12
    r = np.sqrt(np.sum(np.stack(np.meshgrid(*[np.arange(-3, 4)] * 3), -1).reshape(-1, 3) ** 2,
                       axis=1)) * 0.7  # fmt: skip
    assert result["pairs"] == 12**3 * int(np.count_nonzero((r > 0) & (r < 2.0)))
    a = result["anatomy"]
    assert a["pairs"] == result["pairs"] and a["candidates"] >= a["pairs"]
    # the rows clipped to the sphere and trimmed in x walk at most 3/4 of the candidates of
    # the 5³ block of cells of side h (125 (h/Δx)³ particles per target on the lattice)
    assert a["candidates"] < 0.75 * 125 * (1 / 0.7) ** 3 * 12**3
    # (a difference of two timings: on a box this small noise can put it either side of 0)
    assert np.isfinite(a["kernel_share"])
    assert [t["target"] for t in result["targets"]] == ["<= 0.6", "<= 0.35"]
    assert format_vs_c(result).startswith("# sphstudy bench --vs-c --n 12 --dx-over-h 0.7")


@pytest.mark.slow
def test_whole_run_and_memory_benches_time_and_weigh_a_real_run():
    # given one small case, when a whole run is timed from outside and weighed on 2 ranks
    from sphstudy.bench.measure import format_memory, format_whole, run_memory, run_whole

    whole = run_whole(n=16, repeat=1)
    memory = run_memory(n=12, ranks=2)
    # then the run's own steps fit inside its wall time, and each rank reports a peak
    # above its start-up
    steps = sum(v for k, v in whole["timings"].items() if k != "total")
    assert 0 < steps < whole["wall_seconds"]
    assert whole["timings"]["estimators"] > 0 and "disorder" in whole["timings"]
    assert len(memory["per_rank"]) == 2
    assert all(r["peak_bytes"] > r["startup_bytes"] > 0 for r in memory["per_rank"])
    assert "whole warm run / pass alone" in format_whole(whole)
    assert "B per particle" in format_memory(memory)
    # and where a C compiler is found, the same case as one C process gives sphstudy's L2
    # to round-off (run_whole refuses its time otherwise) and its speed figure is printed
    from sphstudy.bench.c_reference import compiler

    if compiler() is not None:
        c = whole["c_whole"]
        assert c["l2"] == pytest.approx(c["l2_sphstudy"], rel=1e-9) and c["pairs"] > 0
        assert "whole run speed / a whole C process's" in format_whole(whole)
