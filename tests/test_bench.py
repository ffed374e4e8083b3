"""The benchmark reports every issue-7 figure beside its target (numbers are not asserted:
speed is measured in benchmarks, never in timed tests)."""

import math

import numpy as np

from sphstudy.bench import format_table, run_bench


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
    from sphstudy.operators import _basic_pass, _fused_pass
    from sphstudy.runner import warm_up

    warm_up({"dim": 3, "precision": "float32", "operators": ["gradient"], "laplacians": []})
    # then the pair-symmetric pass and the general pass both hold a float32 specialisation,
    # so no case's timing includes loading either
    for dispatcher in (_basic_pass, _fused_pass):
        assert any("float32" in str(sig[0]) for sig in dispatcher.signatures), dispatcher
