"""The reducer on synthetic result files whose errors follow known laws."""

import csv
import io
import json
import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from scipy import stats

from sphstudy.analysis.reduce import (
    ReduceError,
    least_squares_order,
    load_rows,
    pareto_front,
    parse_where,
    recommend,
    reduce,
    resolve_along,
    select,
    work_precision,
)
from sphstudy.analysis.tables import render_recommendation, render_reduction, render_work_precision
from sphstudy.campaign.spec import parse_spec
from sphstudy.campaign.store import Journal, write_hdf5
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box

SPEC = """
[campaign]
name = "synthetic"
timing = "separate"
[grid]
kernel = ["cubic"]
estimator = ["standard", "corrected"]
dx_over_h = [0.5]
h_over_lambda = [0.2, 0.11, 0.05, 0.026, 0.013]
sigma_over_dx = [0.0, 0.2]
seed = [0, 1, 2, 3, 4, 5, 6, 7]
"""


def _geometry(p):
    kernel = get_kernel(p["kernel"])
    geom = size_box(p["dim"], p["dx_over_h"], p["h_over_lambda"], kernel.kappa, p["direction"])
    return geom.as_dict() | {"ranks": 1, "rank_grid": [1, 1, 1]}


def write_synthetic(path, spec, law, status=lambda p: "ok"):
    """A result file through the real store: metrics from ``law(params, realised h/λ)``."""
    campaign = parse_spec(spec)
    journal = Journal(path, campaign.fixed_settings)
    journal.start({"campaign": campaign.name, "cases": len(campaign.cases)})
    for case in campaign.cases:
        p = case.params
        geom = _geometry(p)
        l2 = law(p, geom["h_over_lambda"])
        journal.add({
            "case_id": case.case_id, "name": case.name, "status": status(p), "params": p,
            "geometry": geom,
            "metrics": {"l2": l2, "l2_relative": l2 * math.sqrt(2), "linf": 1.5 * l2,
                        "l2_smoothing": math.nan, "l2_discretisation": math.nan,
                        "fallbacks": 0},
            "timings": {"estimators": 1e-6 * geom["n_particles"] * (2 if p["estimator"] ==
                                                                    "corrected" else 1),
                        "mode": "separate", "cases_sharing": 1},
            "neighbours": {"mean": 34.0, "min": 34, "max": 34, "pairs": 33 *
                           geom["n_particles"]},
        })  # fmt: skip
    write_hdf5(path, campaign, journal, 1)
    return path


def _noise(p):
    """A deterministic, seed-dependent multiplicative factor, mean ≈ 1, spread ≈ 5%."""
    rng = np.random.default_rng([p["seed"], int(p["h_over_lambda"] * 1e4)])
    return math.exp(0.05 * rng.standard_normal())


def _law(p, h):
    # the standard estimate converges as h² without disorder and as h^1.5 (noisy) with it
    if p["sigma_over_dx"] == 0:
        return 3.0 * h**2
    return 0.7 * h**1.5 * _noise(p)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return load_rows(write_synthetic(tmp_path_factory.mktemp("syn") / "s.h5", SPEC, _law))


def _line(red, **keys):
    for block in red.blocks:
        for line in block.lines:
            if all((block.key | line.series).get(k) == v for k, v in keys.items()):
                return line
    raise AssertionError(f"no line {keys}")


def test_exact_power_law_gives_its_order_at_every_level(synthetic):
    # given errors exactly 3·h² in the realised h/λ
    red = reduce(synthetic, along="h_over_lambda", by=["estimator"])
    line = _line(red, estimator="standard", sigma_over_dx=0.0)
    # then every local order and the least-squares order are 2 (far inside 0.01)
    orders = [lv.order for lv in line.levels[1:]]
    assert len(orders) == 4 and max(abs(p - 2.0) for p in orders) < 1e-9
    assert abs(line.fit.order - 2.0) < 1e-9 and line.fit.levels == 5
    # and the levels run coarse to fine, at the realised (not the requested) h/λ
    xs = [lv.x for lv in line.levels]
    assert xs == sorted(xs, reverse=True)
    assert any(lv.x != lv.x_requested for lv in line.levels)
    # and seeds of a perfect lattice agree exactly, so their interval has zero width
    assert all(lv.n_seeds == 8 and lv.ci95 == 0.0 for lv in line.levels)


def test_noisy_power_law_gives_its_order_within_a_tenth(synthetic):
    red = reduce(synthetic, along="h_over_lambda", by=["estimator"])
    line = _line(red, estimator="standard", sigma_over_dx=0.2)
    assert all(lv.n_seeds == 8 for lv in line.levels)
    assert abs(line.fit.order - 1.5) < 0.1
    assert all(abs(lv.order - 1.5) < 0.3 for lv in line.levels[1:])


def test_confidence_interval_is_students_t_over_the_seeds(synthetic):
    # given the 8 seeds of one level
    red = reduce(synthetic, along="h_over_lambda", by=["estimator"])
    level = _line(red, estimator="corrected", sigma_over_dx=0.2).levels[2]
    values = [r["metrics"]["l2"] for r in synthetic if r["estimator"] == "corrected"
              and r["sigma_over_dx"] == 0.2 and r["h_over_lambda"] == 0.05]  # fmt: skip
    # then the mean and interval are scipy's t-interval of those values
    lo, hi = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert level.mean == pytest.approx(np.mean(values), rel=1e-14)
    assert level.ci95 == pytest.approx((hi - lo) / 2, rel=1e-12)


def test_confidence_intervals_cover_the_true_mean_95_percent_of_the_time():
    # given many independent 4-seed samples of normal errors with a known mean
    rng = np.random.default_rng(7)
    true_mean, covered, trials = 1.0, 0, 2000
    for _ in range(trials):
        rows = [_row(seed=s, l2=true_mean + 0.1 * rng.standard_normal()) for s in range(4)]
        level = reduce(rows, by=[], theory=False).blocks[0].lines[0]
        lv = level.levels[0]
        covered += abs(lv.mean - true_mean) <= lv.ci95
    # then the 95% intervals contain it in 95% of the trials (binomial 3σ: ±1.5%)
    assert abs(covered / trials - 0.95) < 0.015


def _row(seed=0, l2=1.0, h=0.1, status="ok", **params):
    base = {"kernel": "cubic", "estimator": "standard", "volume": "nominal", "dx_over_h": 0.5,
            "h_over_lambda": h, "sigma_over_dx": 0.1, "seed": seed, "dim": 3,
            "direction": [1, 0, 0], "test_function": "sine"}  # fmt: skip
    base.update(params)
    return base | {
        "status": status, "case_id": f"c{seed}", "name": "",
        "metrics": {"l2": l2, "linf": l2, "l2_smoothing": math.nan,
                    "l2_discretisation": math.nan},
        "realised": {"h_over_lambda": h, "dx_over_h": base["dx_over_h"],
                     "sigma_over_dx": base["sigma_over_dx"]},
        "geometry": {"dx": 0.05, "n_particles": 8000, "kappa": 2.0}, "n_particles": 8000,
        "core_seconds": 0.01, "timing_mode": "separate", "cases_sharing": 1, "pairs": 8000 * 33,
    }  # fmt: skip


def test_flagged_cases_are_marked_and_never_averaged_in():
    # given three seeds at a level, one of which fell back, and a level where all failed
    rows = [_row(0, 1.0), _row(1, 3.0), _row(2, 100.0, status="fallback"),
            _row(0, math.nan, h=0.05), _row(1, 5.0, h=0.05, status="non-finite")]  # fmt: skip
    red = reduce(rows, along="h_over_lambda", by=[], theory=False)
    coarse, fine = red.blocks[0].lines[0].levels
    # then the mean is over the two good seeds only, and the flag names the seed and reason
    assert coarse.n_seeds == 2 and coarse.mean == 2.0 and coarse.flags == ["seed 2: fallback"]
    # and a level with no good seed keeps its row, flagged, with no value and no order
    assert fine.n_seeds == 0 and math.isnan(fine.mean) and math.isnan(fine.order)
    assert fine.flags == ["seed 0: non-finite", "seed 1: non-finite"]
    md = render_reduction(red, "md")
    assert "⚠ seed 2: fallback" in md and "| — |" in md
    assert "⚠ seed 0: non-finite; seed 1: non-finite" in md


def test_flagged_case_in_a_file_is_shown_as_flagged(tmp_path):
    def status(p):
        return "fallback" if p["seed"] == 3 and p["h_over_lambda"] == 0.05 else "ok"

    rows = load_rows(write_synthetic(tmp_path / "f.h5", SPEC, _law, status))
    md = render_reduction(reduce(rows, along="h_over_lambda"), "md")
    assert md.count("⚠ seed 3: fallback") == 4  # 2 estimators × 2 disorders at h/λ = 0.05


def test_coupled_axis_is_a_column_not_a_line():
    # given Δx/h that changes with h/λ (a coupled refinement path) and two disorders
    rows = [_row(0, h**2, h=h, dx_over_h=0.5 * (h / 0.1) ** 0.1, sigma_over_dx=s)
            for h in (0.1, 0.05, 0.025) for s in (0.0, 0.2)]  # fmt: skip
    red = reduce(rows, along="h_over_lambda", by=[], theory=False)
    # then σ/Δx makes two lines and Δx/h rides along each as a column
    assert red.series_keys == ["sigma_over_dx"] and red.dependent_keys == ["dx_over_h"]
    assert len(red.blocks[0].lines) == 2 and all(len(ln.levels) == 3
                                                 for ln in red.blocks[0].lines)  # fmt: skip
    assert "Δx/h" in render_reduction(red, "md").splitlines()[2]


def test_where_filters_and_explains_bad_keys(synthetic):
    rows = select(synthetic, parse_where("estimator=corrected,sigma_over_dx=0|0.2"))
    assert {r["estimator"] for r in rows} == {"corrected"} and len(rows) == 5 * 8 * 2
    with pytest.raises(ReduceError, match="unknown key 'colour'; allowed: scene, kernel"):
        parse_where("colour=red")
    with pytest.raises(ReduceError, match="no case matches .* values present"):
        select(synthetic, parse_where("kernel=quintic"))
    with pytest.raises(ReduceError, match="--along 'seed' is not a refinement axis"):
        reduce(synthetic, along="seed")
    with pytest.raises(ReduceError, match="--metric 'l3' is not in this file"):
        reduce(synthetic, metric="l3")


def test_an_along_axis_with_one_value_is_refused_naming_the_axes_that_vary(synthetic):
    # given cases at one h/λ that vary in σ/Δx (selected from a file, as --where does)
    rows = select(synthetic, parse_where("h_over_lambda=0.05"))
    # when they are reduced along h/λ, then the refusal says h/λ has one value, which,
    # and names σ/Δx as the axis to refine along instead
    with pytest.raises(ValueError, match=r"--along h_over_lambda has one value .*"
                       r"h_over_lambda = 0\.05.*can be --along: sigma_over_dx$"):
        reduce(rows, along="h_over_lambda")
    # and cases where no refinement axis varies say that none does
    one_level = [_row(seed=s) for s in range(3)]
    with pytest.raises(ValueError, match="none of h_over_lambda, dx_over_h, sigma_over_dx"):
        reduce(one_level, along="sigma_over_dx")
    # while the default axis of a one-level set (one case, `sphstudy case`) still tabulates
    assert len(reduce(one_level, by=[]).blocks[0].lines[0].levels) == 1


def test_fit_range_restricts_the_least_squares_order():
    x = [0.2, 0.1, 0.05, 0.025]
    e = [1.0, 0.25, 0.0625, 0.05]  # h² down to 0.05, then a floor
    assert least_squares_order(x, e, (0.05, 1.0)).order == pytest.approx(2.0, abs=1e-12)
    fit = least_squares_order(x, e)
    assert fit.levels == 4 and fit.order < 1.9 and fit.stderr > 0


def test_csv_and_json_carry_every_number_at_full_precision(synthetic):
    red = reduce(synthetic, along="h_over_lambda")
    table = list(csv.DictReader(io.StringIO(render_reduction(red, "csv"))))
    levels = [lv for b in red.blocks for ln in b.lines for lv in ln.levels]
    assert len(table) == len(levels) == 2 * 2 * 5
    assert [float(r["l2"]) for r in table] == [lv.mean for lv in levels]
    data = json.loads(render_reduction(red, "json"))
    assert data["blocks"][0]["lines"][0]["levels"][0]["mean"] == levels[0].mean
    assert data["blocks"][0]["lines"][0]["levels"][0]["smoothing"] is None  # NaN becomes null


def test_latex_is_well_formed_booktabs_tables(synthetic):
    tex = render_reduction(reduce(synthetic, along="h_over_lambda"), "tex")
    assert tex.count(r"\begin{tabular}") == tex.count(r"\end{tabular}") == 2  # 2 estimators
    assert tex.count(r"\toprule") == tex.count(r"\bottomrule") == 2
    for body in re.findall(r"\\begin\{tabular\}\{(\w+)\}(.*?)\\end\{tabular\}", tex, re.S):
        spec, rows = body
        for row in rows.split(r"\\")[2:-1]:  # header and data rows (after the title row)
            if "rule" not in row.strip() or "&" in row:
                cells = row.replace(r"\midrule", "").strip()
                if cells:
                    assert cells.count("&") == len(spec) - 1, cells
    # no special character outside math or escapes survives (the % of a comment aside)
    text = re.sub(r"\$[^$]*\$", "", "\n".join(line for line in tex.splitlines()
                                             if not line.startswith("%")))  # fmt: skip
    assert not re.search(r"(?<!\\)[_%#]", text)
    assert "±" not in tex and "λ" not in tex and "—" not in tex


def test_latex_by_default_is_a_fragment_to_input_into_a_paper(synthetic):
    # given a reduction rendered as LaTeX with no other choice made
    tex = render_reduction(reduce(synthetic, along="h_over_lambda"), "tex")
    # then it is the tables alone: no preamble, no document of its own to clash with the
    # paper's, and its font size change ends where the fragment ends
    assert r"\documentclass" not in tex and r"\begin{document}" not in tex
    assert r"\end{document}" not in tex and not re.search(r"^\\usepackage", tex, re.M)
    assert tex.count(r"\toprule") == 2
    assert tex.count(r"\begingroup") == tex.count(r"\endgroup") == 1
    assert tex.index(r"\begingroup") < tex.index(r"\small") < tex.index(r"\endgroup")


def test_standalone_latex_is_the_fragment_inside_a_document(synthetic):
    red = reduce(synthetic, along="h_over_lambda")
    fragment = render_reduction(red, "tex")
    # when a standalone document is asked for
    doc = render_reduction(red, "tex", standalone=True)
    # then it declares a class, loads booktabs and holds the fragment inside its body
    assert doc.startswith(r"\documentclass") and r"\usepackage{booktabs}" in doc
    begin, end = doc.index(r"\begin{document}"), doc.index(r"\end{document}")
    assert doc.index(r"\usepackage{booktabs}") < begin
    assert fragment.strip() in doc[begin:end]
    assert doc.rstrip().endswith(r"\end{document}")


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="no pdflatex on this machine")
def test_standalone_latex_and_an_input_fragment_compile(synthetic, tmp_path):
    red = reduce(synthetic, along="h_over_lambda")
    (tmp_path / "fragment.tex").write_text(render_reduction(red, "tex"))
    (tmp_path / "standalone.tex").write_text(render_reduction(red, "tex", standalone=True))
    (tmp_path / "paper.tex").write_text("\\documentclass{article}\\usepackage{booktabs}"
                                        "\\begin{document}\\input{fragment}\\end{document}\n")
    for name in ("standalone", "paper"):
        proc = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error",
                               f"{name}.tex"], cwd=tmp_path, capture_output=True, text=True,
                              timeout=120)  # fmt: skip
        assert proc.returncode == 0, proc.stdout[-2000:]
        assert (tmp_path / f"{name}.pdf").stat().st_size > 1000


def test_latex_headers_name_the_metric_where_markdown_does(synthetic):
    # given perfect-lattice lines, whose tables have a column of the difference from theory
    red = reduce(synthetic, along="h_over_lambda")
    md_header = render_reduction(red, "md").splitlines()[2]
    tex = render_reduction(red, "tex")
    tex_header = tex.split(r"\midrule")[1].strip().removesuffix(r"\\").strip()
    md_cells = [c.strip() for c in md_header.strip("|").split("|")]
    tex_cells = [c.strip() for c in tex_header.split("&")]
    assert len(md_cells) == len(tex_cells) and "L2 − theory" in md_cells
    # then every header that says L2 in Markdown says $L_2$ in LaTeX
    for md_cell, tex_cell in zip(md_cells, tex_cells, strict=True):
        if "L2" in md_cell:
            assert "$L_2$" in tex_cell, (md_cell, tex_cell)


def test_pareto_front_keeps_exactly_the_undominated_points():
    rng = np.random.default_rng(3)
    points = [tuple(p) for p in rng.uniform(0, 1, (60, 2))]
    front = set(pareto_front(points))
    for i, (c, e) in enumerate(points):
        dominated = any(c2 <= c and e2 <= e and (c2, e2) != (c, e) for c2, e2 in points)
        assert (i in front) == (not dominated)


def test_recommend_names_the_cheapest_configuration_reaching_the_target(synthetic):
    configs = work_precision(synthetic)
    # with the synthetic costs: corrected costs twice standard, smaller h/λ costs more
    answers = recommend(configs, target_error=3.0 * 0.05**2 * 1.01)
    perfect = next(a for a in answers if a["sigma_over_dx"] == 0.0)
    assert perfect["cost_key"] == "core_s_per_lambda"
    b = perfect["best"]
    assert (b["estimator"], round(b["h_over_lambda"], 4)) == ("standard", 0.05)
    assert all(c[perfect["cost_key"]] >= b[perfect["cost_key"]] for c in configs
               if c["sigma_over_dx"] == 0 and c["error"] <= 3.0 * 0.05**2 * 1.01)  # fmt: skip
    # and a disordered level judges by the upper end of the 95% interval
    noisy = next(a for a in answers if a["sigma_over_dx"] == 0.2)
    assert noisy["best"]["error"] + noisy["best"]["error_ci95"] <= 3.0 * 0.05**2 * 1.01
    text = render_recommendation(answers)
    assert "cheapest is kernel = cubic, estimator = standard" in text
    # and an unreachable target says so and names the closest
    none = recommend(configs, target_error=1e-12)
    assert all(a["best"] is None and a["closest"] for a in none)
    assert "no measured configuration reaches it" in render_recommendation(none)


def test_work_precision_normalises_cost_to_a_wavelength_cube(synthetic):
    configs = work_precision(synthetic)
    c = next(c for c in configs if c["estimator"] == "standard")
    geom = size_box(3, c["dx_over_h"], c["h_over_lambda"], 2.0)
    assert c["particles_per_lambda"] == pytest.approx(1.0 / geom.dx**3)
    assert c["core_s_per_particle"] == pytest.approx(1e-6)  # the synthetic timing
    assert c["pairs_per_particle"] == pytest.approx(33.0)
    md = render_work_precision(configs)
    assert "core-s/λ^d" in md and "pairs/λ^d" in md


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "sphstudy.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def _law_levels():
    """Each level of the synthetic campaign by the law itself, not by the reducer:
    ``{(estimator, σ/Δx, realised h/λ): (mean L2 over the seeds, seeds)}``."""
    out = {}
    for case in parse_spec(SPEC).cases:
        p = case.params
        h = _geometry(p)["h_over_lambda"]
        out.setdefault((p["estimator"], p["sigma_over_dx"], h), []).append(_law(p, h))
    return {k: (float(np.mean(v)), len(v)) for k, v in out.items()}


@pytest.mark.slow
def test_command_line_writes_each_format_and_refuses_bad_requests(tmp_path):
    # given a result file whose errors follow a known law
    path = write_synthetic(tmp_path / "s.h5", SPEC, _law)
    law = _law_levels()
    assert len(law) == 2 * 2 * 5
    red = reduce(load_rows(path))
    for fmt in ("md", "csv", "tex", "json"):
        # when each format is written to a file
        proc = _cli("reduce", path, "--format", fmt, "-o", tmp_path / f"t.{fmt}")
        assert proc.returncode == 0, proc.stderr
        text = (tmp_path / f"t.{fmt}").read_text()
        # then the file is what the python API renders for the same reduction
        assert text == render_reduction(red, fmt), fmt
    # and its values are the law's: every level, its seeds, L2 and L∞ = 1.5 L2 (CSV, JSON)
    table = list(csv.DictReader(io.StringIO((tmp_path / "t.csv").read_text())))
    assert len(table) == len(law)
    for row in table:
        mean, seeds = law[(row["estimator"], float(row["sigma_over_dx"]),
                           float(row["h_over_lambda"]))]  # fmt: skip
        assert float(row["l2"]) == pytest.approx(mean, rel=1e-14, abs=0)
        assert int(row["seeds"]) == seeds
        assert float(row["linf"]) == pytest.approx(1.5 * mean, rel=1e-14, abs=0)
        if float(row["sigma_over_dx"]) == 0:  # 3 h²: order 2, theory beside it
            assert float(row["fit_order"]) == pytest.approx(2.0, abs=1e-12)
            assert math.isfinite(float(row["theory"]))
    data = json.loads((tmp_path / "t.json").read_text())
    levels = [(b["key"]["estimator"], ln["series"]["sigma_over_dx"], lv)
              for b in data["blocks"] for ln in b["lines"] for lv in ln["levels"]]  # fmt: skip
    assert len(levels) == len(law)
    for estimator, sigma, lv in levels:
        mean, seeds = law[(estimator, sigma, lv["x"])]
        assert lv["mean"] == pytest.approx(mean, rel=1e-14, abs=0) and lv["n_seeds"] == seeds
    # and the Markdown and LaTeX tables print each perfect-lattice level's law value
    md, tex = (tmp_path / "t.md").read_text(), (tmp_path / "t.tex").read_text()
    for (_, sigma, h), (mean, seeds) in law.items():
        if sigma == 0:
            assert f"| 0 | {h:.4g} | {seeds} | {mean:.4e} |" in md
            assert f"0 & {h:.4g} & {seeds} & {mean:.4e} &" in tex
    proc = _cli("reduce", path, "--where", "estimator=standard", "--recommend",
                "--target-error", "1e-3")  # fmt: skip
    assert proc.returncode == 0 and "cheapest is" in proc.stdout
    refusals = ((["--where", "colour=red"], "--where: unknown key 'colour'"),
                (["--recommend"], "--recommend needs --target-error"),
                (["--along", "kernel"], "--along 'kernel' is not a refinement axis"),
                (["--where", "h_over_lambda=0.05", "--along", "h_over_lambda"],
                 "--along h_over_lambda has one value"))
    for args, message in refusals:
        proc = _cli("reduce", path, *args)
        assert proc.returncode == 2 and f"sphstudy: error: {message}" in proc.stderr
        assert "Traceback" not in proc.stderr
    proc = _cli("reduce", tmp_path / "missing.h5")
    assert proc.returncode == 2 and "cannot read result file" in proc.stderr


def test_command_line_gives_a_fragment_or_with_tex_standalone_a_document(tmp_path, capsys):
    from sphstudy.cli import main

    path = write_synthetic(tmp_path / "s.h5", SPEC, _law)
    # when LaTeX is asked for plainly, then the tables come without a document around them
    assert main(["reduce", str(path), "--format", "tex"]) == 0
    assert r"\documentclass" not in capsys.readouterr().out
    # and --tex-standalone, by itself or with --format tex, gives a whole document
    for extra in ([], ["--format", "tex"]):
        assert main(["reduce", str(path), "--tex-standalone", *extra]) == 0
        out = capsys.readouterr().out
        assert out.startswith(r"\documentclass") and r"\end{document}" in out
    # but beside another format it is refused in one line
    assert main(["reduce", str(path), "--tex-standalone", "--format", "md"]) == 2
    assert "--tex-standalone" in capsys.readouterr().err


@pytest.mark.parametrize(("command", "options"), [
    ("reduce", ["--along", "--by", "--where", "--metric", "--fit-range", "--format", "\\input",
                "--tex-standalone",
                "--work-precision", "--recommend", "--target-error", "confidence"]),
    ("plot", ["--along", "--by", "--panels", "--kind", "--formats", "Pareto"]),
])  # fmt: skip
def test_help_explains_reduce_and_plot(command, options):
    out = " ".join(_cli(command, "--help").stdout.split())
    for option in options:
        assert option in out


def test_levels_count_fallbacks_and_show_the_worst_condition_with_reasons():
    # given corrected cases at one level: two clean seeds and one with 7 fallbacks
    def row(seed, fallbacks, cond_max, status="ok", reason=""):
        r = _row(seed, 1.0 + seed, status=status, estimator="corrected")
        r["metrics"] |= {"fallbacks": fallbacks, "cond_max": cond_max}
        return r | {"reason": reason}

    rows = [row(0, 0, 3.0), row(1, 0, 12.0),
            row(2, 7, math.inf, "fallback", "fallback (7 particles)")]  # fmt: skip
    # when reduced and rendered
    red = reduce(rows, by=[], theory=False)
    (level,) = red.blocks[0].lines[0].levels
    md = render_reduction(red, "md")
    csv_text = render_reduction(red, "csv")
    # then the level sums the fallbacks over its seeds, keeps the worst κ₁ (a singular
    # matrix is ∞), averages only the clean seeds, and the flag gives the reason
    assert level.fallbacks == 7 and level.cond_max == math.inf
    assert level.n_seeds == 2 and level.mean == 1.5
    assert level.flags == ["seed 2: fallback (7 particles)"]
    assert "| max κ₁ | fallbacks |" in md and "| ∞ | 7 |" in md
    header, values = csv_text.splitlines()[:2]
    assert dict(zip(header.split(","), values.split(","), strict=True))["fallbacks"] == "7"


def test_estimators_without_a_matrix_leave_the_condition_columns_out():
    # given standard-form rows, which invert nothing and never fall back
    red = reduce([_row(0, 1.0), _row(1, 2.0)], by=[], theory=False)
    # when rendered, then no κ₁ or fallback column appears
    md = render_reduction(red, "md")
    assert "κ₁" not in md and "fallbacks" not in md


def test_the_observed_order_and_its_standard_error_are_scipys():
    # given a noisy power law (issue 20: only stderr > 0 was checked, so n for n − 2 passed)
    from scipy.stats import linregress

    x = np.array([0.2, 0.1, 0.05, 0.025, 0.0125])
    e = 3.0 * x**2 * np.array([1.05, 0.97, 1.02, 0.99, 1.01])
    fit = least_squares_order(x, e)
    reference = linregress(np.log(x), np.log(e))
    # then the order and its standard error are those of ordinary least squares on the logs
    assert fit.order == pytest.approx(reference.slope, rel=1e-12)
    assert fit.stderr == pytest.approx(reference.stderr, rel=1e-12)
    assert fit.levels == 5


@pytest.mark.parametrize("target", [0.0, -1e-3, float("nan")])
def test_recommend_refuses_a_target_error_that_is_not_positive(target):
    # given a target error of zero, below zero or NaN, which no configuration can be ranked by
    # then it is refused, naming the option
    with pytest.raises(ReduceError, match="--target-error must be a positive number"):
        recommend([], target)


def test_two_levels_give_the_order_of_the_line_through_them_with_no_standard_error():
    # given e = 3 x² at x = 0.1 and 0.2 (two points fix a slope exactly; none is left over)
    fit = least_squares_order([0.1, 0.2], [0.03, 0.12])
    # then the order is 2, its standard error undefined, and one level gives no order
    assert fit.order == pytest.approx(2.0, abs=1e-12) and fit.levels == 2
    assert math.isnan(fit.stderr) and (fit.x_lo, fit.x_hi) == (0.1, 0.2)
    assert math.isnan(least_squares_order([0.1], [0.03]).order)


def test_an_axis_with_one_value_is_named_with_that_value_in_short_form():
    # given cases that refine Δx/h at one h/λ, stored as 0.1 + 0.2 (0.30000000000000004)
    rows = [{"h_over_lambda": 0.1 + 0.2, "dx_over_h": d} for d in (0.5, 1.0)]
    # when h/λ is asked for as the refinement axis, it is refused, showing the value as %g
    with pytest.raises(ReduceError, match=r"\(h_over_lambda = 0\.3\), so every line"):
        resolve_along(rows, "h_over_lambda")


def test_perfect_lattice_levels_carry_the_exact_lattice_value_and_the_difference_from_it(
        synthetic):
    # given the synthetic lines: L2 = 3 (h/λ)² on perfect lattices, disordered ones beside
    from sphstudy.core.theory import predict, predicted_l2

    red = reduce(synthetic, along="h_over_lambda")
    checked = 0
    for block in red.blocks:
        for line in block.lines:
            for lv in line.levels:
                if line.series["sigma_over_dx"] != 0:
                    # then a disordered level has no lattice value to stand beside
                    assert math.isnan(lv.theory) and math.isnan(lv.theory_diff)
                    continue
                # then a lattice level's value is theory.predict's for its own box, and
                # the column beside it is the measured L2 less that value
                geom = size_box(3, 0.5, lv.x_requested, get_kernel("cubic").kappa)
                want = predicted_l2(predict(get_kernel("cubic"), geom), block.key["estimator"])
                assert lv.theory == pytest.approx(want, rel=1e-14, abs=0)
                assert lv.theory_diff == pytest.approx(lv.mean - want, rel=1e-12,
                                                       abs=1e-15 * lv.mean)  # fmt: skip
                assert lv.mean == pytest.approx(3.0 * lv.x**2, rel=1e-14)
                checked += 1
    assert checked == 2 * 5  # standard and corrected, five levels each


def test_a_dataframe_selection_reduces_to_its_own_cases_and_an_unsourced_one_is_refused(
        tmp_path):
    # given a synthetic result file loaded as a DataFrame, and a selection of its rows in
    # an order of its own
    import sphstudy
    from sphstudy.analysis.reduce import as_rows

    path = write_synthetic(tmp_path / "s.h5", SPEC, _law)
    df = sphstudy.load(path)
    chosen = df[df.estimator == "corrected"].iloc[::-3]
    # when its rows are taken, then they are the file's rows of exactly those cases, in order
    by_id = {r["case_id"]: r for r in load_rows(path)}
    rows = as_rows(chosen)
    assert [r["case_id"] for r in rows] == list(chosen["case_id"]) and len(rows) > 3
    for row in rows:  # (repr: the rows hold NaN metrics, which == never matches)
        assert repr(row) == repr(by_id[row["case_id"]]) and row["estimator"] == "corrected"
    # and a DataFrame that does not name its file is refused, saying where it must come from
    bare = chosen.copy()
    bare.attrs = {}
    with pytest.raises(ReduceError, match=r"sphstudy\.load.*attrs\['source'\]"):
        as_rows(bare)
