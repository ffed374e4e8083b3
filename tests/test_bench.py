"""The benchmark reports every issue-7 figure beside its target (numbers are not asserted:
speed is measured in benchmarks, never in timed tests)."""

import math

import numpy as np

from sphstudy.bench import format_table, format_varied_h, run_bench, run_varied_h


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


def test_warm_up_loads_both_compiled_passes_for_the_campaigns_precision():
    # given a fresh view of the dispatchers, when a float32 campaign warms up
    from sphstudy.operators import _basic_pass, _basic_pass_varied, _fused_pass
    from sphstudy.runner import warm_up

    warm_up({"dim": 3, "precision": "float32", "operators": ["gradient"], "laplacians": []})
    # then both pair-symmetric passes (one h, an h per particle) and the general pass hold a
    # float32 specialisation, so no case's timing includes loading any of them
    for dispatcher in (_basic_pass, _basic_pass_varied, _fused_pass):
        assert any("float32" in str(sig[0]) for sig in dispatcher.signatures), dispatcher


def test_bench_measures_what_an_h_per_particle_costs():
    # given a small box measured with one h and with h varying by 10% below it
    result = run_varied_h(n=10, dx_over_h=0.7, repeat=1)
    # then both passes have a throughput for each, and the table says the command
    assert [r["estimators"] for r in result["rows"]] == ["standard", "all six fused"]
    for r in result["rows"]:
        assert r["constant_pairs_per_second"] > 0 and r["varying_pairs_per_second"] > 0
    assert format_varied_h(result).startswith("# sphstudy bench --h-spread 0.1 --n 10")
