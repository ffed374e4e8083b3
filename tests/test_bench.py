"""The benchmark reports every issue-7 figure beside its target (numbers are not asserted:
speed is measured in benchmarks, never in timed tests)."""

import math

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
    # the pair count is the physics: 12³ targets × neighbours inside the support
    assert result["pairs"] == round(result["neighbours_per_particle"] * 12**3)
