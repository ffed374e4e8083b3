"""The quick seed report, run for real under mpiexec -n 2, and its verdicts checked.

The quick report (its campaigns take ~3 min of both cores) and every test that reads it or
its rows run in `make test-all` (marked slow); `make test` keeps the tests that need no
report: the studies' campaigns, the PySPH cross-check entry and the tension rules.
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sphstudy.campaign.spec import parse_spec
from sphstudy.report.build import QUICK, STUDIES, campaign_text

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"
NAMES = [name for names, _ in STUDIES for name in names]
pytestmark = pytest.mark.mpi


def test_every_seed_campaign_is_a_study_and_its_quick_variant_is_smaller():
    patterns = ("seed*.toml", "stability*.toml", "scenes.toml", "variable_h.toml",
                "dynamics*.toml", "shocks*.toml", "viscous*.toml")
    shipped = {p.stem for pattern in patterns for p in (ROOT / "campaigns").glob(pattern)}
    assert shipped == set(NAMES) and set(QUICK) <= shipped
    for name in NAMES:
        full, quick = parse_spec(campaign_text(name, False)), parse_spec(campaign_text(name, True))
        assert quick.name == f"{name}_quick" and len(quick.cases) <= len(full.cases)
        assert quick.fixed_settings == full.fixed_settings  # same physics, fewer points


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    proc = subprocess.run(
        [str(MPIEXEC), "-n", "2", sys.executable, "-m", "sphstudy.cli", "report", "--quick",
         "-o", str(out / "report"), "--results", str(out / "results")],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    verdicts = json.loads((out / "report" / "verdicts.json").read_text())
    return out / "report", {v["key"]: v for v in verdicts}, proc.stdout


@pytest.mark.slow
def test_report_has_every_study_its_figures_and_the_verdicts_it_computed(quick_report):
    report, verdicts, stdout = quick_report
    text = (report / "REPORT.md").read_text()
    for n in range(1, 8):
        assert f"## Study {n} — " in text
    figures = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    assert len(figures) >= 10
    for fig in figures:
        path = report / fig
        assert path.suffix == ".png" and path.stat().st_size > 10_000, fig
    # every entry is a claim or a verification, with a verdict of its kind's vocabulary,
    # and the printed verdict is the computed one
    for v in verdicts.values():
        allowed = (("passed", "failed", "untested") if v["kind"] == "verification" else
                   ("confirmed", "contradicted", "inconclusive", "untested"))
        assert v["verdict"] in allowed, v
        assert f"**Verdict: {v['verdict']}** — {v['evidence']}." in text
        assert f"{v['verdict']:>13}  {v['key']}: " in stdout
    # the checks of the code are kept apart from the claims they would otherwise pad out
    kinds = {k: v["kind"] for k, v in verdicts.items()}
    for key in ("lattice_matches_theory", "symmetric_conserves", "fallback_rule",
                "nonfinite_flagged", "slab_interior_is_lattice", "tension_linear_theory",
                "pysph_crosscheck"):
        assert kinds[key] == "verification", key
    assert "### Claims" in text and "### Verifications" in text


# verdicts that rest on a timing of this machine, not on the numbers: left out of the check
TIMED = {"gradh_terms_cost_10_percent"}


@pytest.mark.slow
def test_the_quick_reports_verdicts_are_the_committed_ones(quick_report):
    # given the quick report's verdicts as committed (report/quick_verdicts.json, written by
    # `sphstudy report --quick` at the commit it names)
    committed = json.loads((ROOT / "report" / "quick_verdicts.json").read_text())
    _, verdicts, _ = quick_report
    # then every claim and verification computed now has the committed verdict: a change of
    # code that flips one is seen here, and the file is regenerated with the change, on
    # purpose (timing verdicts aside: they measure this machine)
    now = {k: v["verdict"] for k, v in verdicts.items() if k not in TIMED}
    want = {k: v for k, v in committed["verdicts"].items() if k not in TIMED}
    flipped = {k: (want.get(k), now.get(k)) for k in set(now) | set(want)
               if now.get(k) != want.get(k)}  # fmt: skip
    assert not flipped, (f"verdicts (committed, now) that changed: {flipped}; regenerate "
                         "report/quick_verdicts.json with tools/quick_verdicts.py if meant")


@pytest.mark.slow
def test_lattice_computation_matches_theory_to_1e_10(quick_report):
    _, verdicts, _ = quick_report
    claim = verdicts["lattice_matches_theory"]
    assert claim["verdict"] == "passed"
    assert claim["numbers"]["levels_compared"] > 100
    assert claim["numbers"]["max_difference"] <= 1e-10


@pytest.mark.slow
def test_standard_grows_under_disorder_while_corrected_converges_at_second_order(quick_report):
    _, verdicts, _ = quick_report
    grows = verdicts["disorder_standard_stops_converging"]
    # in 1D, 3D and 3D with the oblique wave vector every such line was fitted; in 1D and
    # along x in 3D the interval says the error grows, so the claim is not contradicted
    lines = grows["numbers"]
    assert {tag.split(" standard")[0] for tag in lines} == {"1D", "3D", "3D oblique"}
    for tag, line in lines.items():
        assert line["value"] is not None and line["value"] < 0, tag
        if not tag.startswith("3D oblique"):
            assert line["verdict"] == "confirmed" and line["hi"] < 0, tag
    assert grows["verdict"] in ("confirmed", "inconclusive")
    # the corrected forms keep converging where the standard one grows
    keeps = verdicts["disorder_corrected_keeps_converging"]
    assert keeps["verdict"] == "confirmed"
    assert all(line["lo"] > 0 for line in keeps["numbers"].values())
    # the slides' h/10 coupling does not restore convergence: the one real disagreement
    tenth = verdicts["coupled_p010_restores_convergence"]
    assert tenth["verdict"] == "contradicted"
    assert all(line["hi"] < 0 for line in tenth["numbers"].values())


@pytest.mark.slow
def test_discretisation_slopes_are_ordered_by_beta(quick_report):
    from sphstudy.core.kernels import get_kernel

    _, verdicts, _ = quick_report
    for which in ("generic", "aligned"):
        claim = verdicts[f"slopes_ordered_by_beta_{which}"]
        # the quick grid's few kernels are in β order; an interval wide enough to overlap
        # its neighbour's makes a pair inconclusive, never contradicted
        assert claim["verdict"] in ("confirmed", "inconclusive")
        for slopes in claim["numbers"].values():
            ranked = sorted((get_kernel(k).beta, s) for k, s in slopes.items() if k != "gaussian")
            assert len(ranked) >= 2
            assert [s for _, s in ranked] == sorted(s for _, s in ranked)


@pytest.mark.slow
def test_symmetric_form_conserves_to_round_off_and_consistent_forms_do_not(quick_report):
    _, verdicts, _ = quick_report
    assert verdicts["symmetric_conserves"]["verdict"] == "passed"


@pytest.mark.slow
def test_stability_section_confirms_the_rules_floors_and_instabilities(quick_report):
    report, verdicts, _ = quick_report
    assert "## Stability — " in (report / "REPORT.md").read_text()
    # fallbacks happened, each where κ₁ exceeded the limit, and nothing non-finite hid
    fallback = verdicts["fallback_rule"]
    assert fallback["verdict"] == "passed" and fallback["numbers"]["fallbacks"] > 0
    assert fallback["numbers"]["mismatches"] == 0
    # a check that saw no non-finite case is untested, never passed
    nonfinite = verdicts["nonfinite_flagged"]
    assert nonfinite["verdict"] == ("untested" if nonfinite["numbers"]["nonfinite"] == 0
                                    else "passed")
    # float32's round-off floor is float64's times 2^29 for the difference form (within 3×);
    # the corrected form's float32 floor fell below the model with the specialised passes
    # (issue 17: float32 sums in 8 vector lanes, float64 in 4, M kept exactly symmetric),
    # to 0.29–0.61 × 2^29 from 0.44–0.88, so that claim's rule (within 3×) no longer holds
    # for it, and the verdict says so; nowhere is float32 worse than the model by 3×
    floor = verdicts["float32_floor"]
    assert all(1 / 3 <= v <= 3 for v in floor["numbers"]["difference"])
    assert all(v <= 3 for vs in floor["numbers"].values() for v in vs)
    assert floor["verdict"] == ("confirmed" if all(1 / 3 <= v for v in floor["numbers"][
        "corrected"]) else "contradicted")  # fmt: skip
    # the round-off floors' slopes sit on the model's; five noisy levels leave intervals that
    # may reach past its ±0.4 band, so the verdict is confirmed or inconclusive, not contradicted
    roundoff = verdicts["roundoff_model"]
    assert all(abs(line["value"] - line["model"]) <= 0.4 for line in roundoff["numbers"].values())
    assert roundoff["verdict"] in ("confirmed", "inconclusive")
    # the dynamic check grows at the linear rate and finds Swegle's tensile instability
    assert verdicts["dynamic_rate"]["verdict"] == "passed"
    assert verdicts["swegle_cubic"]["verdict"] == "confirmed"


@pytest.mark.slow
def test_scenes_section_decides_the_boundary_claim(quick_report):
    report, verdicts, _ = quick_report
    assert "## Scenes — " in (report / "REPORT.md").read_text()
    # the slab's interior is the periodic lattice (a check of the scene, not a claim)
    assert verdicts["slab_interior_is_lattice"]["verdict"] == "passed"
    # a cut support makes the standard error grow as 1/(kh)
    truncation = verdicts["standard_diverges_at_surface"]
    assert truncation["verdict"] == "confirmed"
    assert all(-1.3 < order < -0.7 for order in truncation["numbers"].values())
    # the corrected forms are better at the surface; by more than 2× once kh is small
    boundary = verdicts["corrected_better_at_surface"]
    assert boundary["numbers"]["largest_ratio"] < 1.0
    assert boundary["numbers"]["largest_at_finest"] < 0.5


@pytest.mark.slow
def test_dynamics_sections_decide_order_glasses_tension_and_pairing(quick_report):
    report, verdicts, _ = quick_report
    text = (report / "REPORT.md").read_text()
    for n in range(1, 5):
        assert f"## Dynamics {n} — " in text
    # every dynamics claim was decided from its numbers (none left untested)
    keys = ("order_plus_form", "glass_matched_statistic", "tension_linear_theory",
            "tension_swegle_3d", "tension_artificial_stress", "tension_stress_cost",
            "pairing_dehnen_aly", "pairing_glass_wendland")
    assert all(verdicts[k]["verdict"] not in ("untested", "inconclusive") for k in keys)
    # the verification: seeded modes grow at the 3D linear theory's rate
    assert verdicts["tension_linear_theory"]["verdict"] == "passed"
    # the two forms were compared on the same starts, and the glasses were matched
    assert verdicts["order_plus_form"]["numbers"]["sets"] == 1
    assert verdicts["glass_matched_statistic"]["numbers"]["cases"] > 0
    assert verdicts["pairing_dehnen_aly"]["numbers"]["cases"] == 2



@pytest.mark.slow
def test_shocks_section_decides_both_lax_wendroff_claims_from_the_tubes(quick_report):
    report, verdicts, _ = quick_report
    text = (report / "REPORT.md").read_text()
    assert "## Conservation and shocks — " in text
    # given four levels of Sod's and the blast tube: the conservative form converges to the
    # exact shock, and the consistent one's blast shock runs ahead by an offset that does
    # not shrink (+0.031 to +0.038 from n = 32 to 256)
    assert verdicts["shocks_conservative_converges"]["verdict"] == "confirmed"
    assert verdicts["shocks_nonconservative_wrong_shock"]["verdict"] == "confirmed"
    blast = verdicts["shocks_nonconservative_wrong_shock"]["numbers"]["shocks_blast"]
    assert blast["shock_limit"]["lo"] > 0
    assert verdicts["shocks_conservation"]["kind"] == "verification"

# ------------------------------------------------------------------ each rule, fed a false claim
# The quick report's own rows, changed so that one claim becomes false (or, for the claim
# the numbers contradict, true), then the study is decided again: its rule must say so.
@pytest.fixture(scope="module")
def quick_rows(quick_report):
    from sphstudy.analysis.reduce import load_rows

    results = quick_report[0].parent / "results"
    return {name: load_rows(results / f"{name}_quick.h5") for name in set(NAMES)}


def _decide(study, rows, names, tmp_path):
    section = study({n: rows[n] for n in names}, tmp_path, tmp_path)
    return {c.key: c.verdict for c in section.claims}


def _scale(rows, metric, factor, **where):
    """Copies of ``rows`` with ``metric`` multiplied by factor(row) where ``where`` matches."""
    import copy

    out = []
    for r in rows:
        r = copy.deepcopy(r)
        if all(r[k] == v for k, v in where.items()):
            r["metrics"][metric] *= factor(r)
        out.append(r)
    return out


def _relabel(rows, key, swap):
    import copy

    out = []
    for r in rows:
        r = copy.deepcopy(r)
        r[key] = swap.get(r[key], r[key])
        out.append(r)
    return out


@pytest.mark.slow
def test_study_3_rules_contradict_a_converging_standard_and_a_diverging_corrected(
        quick_rows, tmp_path):
    from sphstudy.report import build as report

    names = [n for n, _ in report.DISORDER_CAMPAIGNS]
    rows = dict(quick_rows)
    # given the standard error made to fall as h² at σ/Δx = 0.2, and the corrected one to
    # grow as h⁻³ there
    for n in names:
        rows[n] = _scale(rows[n], "l2", lambda r: r["h_over_lambda"] ** 2, estimator="standard",
                         sigma_over_dx=0.2)
        rows[n] = _scale(rows[n], "l2", lambda r: r["h_over_lambda"] ** -3,
                         estimator="corrected", sigma_over_dx=0.2)
    verdicts = _decide(report._study_disorder, rows, names, tmp_path)
    # then "standard stops converging" and "corrected keeps converging" are contradicted
    assert verdicts["disorder_standard_stops_converging"] == "contradicted"
    assert verdicts["disorder_corrected_keeps_converging"] == "contradicted"


@pytest.mark.slow
def test_study_3_second_order_rule_contradicts_a_first_order_line(quick_rows, tmp_path):
    from sphstudy.report import build as report

    names = [n for n, _ in report.DISORDER_CAMPAIGNS]
    # given the corrected error made one order slower everywhere
    rows = dict(quick_rows)
    for n in names:
        rows[n] = _scale(rows[n], "l2", lambda r: 1 / r["h_over_lambda"], estimator="corrected")
    verdicts = _decide(report._study_disorder, rows, names, tmp_path)
    assert verdicts["disorder_corrected_second_order_smoothing_limited"] == "contradicted"


@pytest.mark.slow
def test_study_1_rules_contradict_kernels_out_of_order_and_a_wrong_aligned_slope(
        quick_rows, tmp_path):
    from sphstudy.report import build as report

    names = ("seed1_dx_1d", "seed1_dx_3d")
    # given the cubic spline's and Wendland C4's errors swapped, and poly5's slowed by two
    rows = {n: _relabel(quick_rows[n], "kernel", {"cubic": "wendland_c4",
                                                  "wendland_c4": "cubic"}) for n in names}
    rows["seed1_dx_1d"] = _scale(rows["seed1_dx_1d"], "l2_discretisation",
                                 lambda r: r["dx_over_h"] ** -2, kernel="poly5")
    verdicts = _decide(report._study_uniform_dx, rows, names, tmp_path)
    assert verdicts["slopes_ordered_by_beta_aligned"] == "contradicted"
    assert verdicts["slopes_ordered_by_beta_generic"] == "contradicted"
    assert verdicts["aligned_slope_smooth_kernel"] == "contradicted"
    assert verdicts["aligned_slope_breakpoints"] == "contradicted"


@pytest.mark.slow
def test_study_2_rules_contradict_a_third_order_line_and_a_sloping_floor(quick_rows, tmp_path):
    from sphstudy.report import build as report

    # given every error multiplied by h/λ: smoothing-limited order 3, the floor falling as h
    rows = {"seed2_h_1d": _scale(quick_rows["seed2_h_1d"], "l2", lambda r: r["h_over_lambda"])}
    verdicts = _decide(report._study_uniform_h, rows, ["seed2_h_1d"], tmp_path)
    assert verdicts["smoothing_regime_h2"] == "contradicted"
    assert verdicts["discretisation_floor"] == "contradicted"


@pytest.mark.slow
def test_study_4_rules_contradict_a_map_where_standard_wins(quick_rows, tmp_path):
    from sphstudy.report import build as report

    rows = {"seed4_maps_3d": _relabel(quick_rows["seed4_maps_3d"], "estimator",
                                      {"standard": "corrected", "corrected": "standard"})}
    verdicts = _decide(report._study_maps, rows, ["seed4_maps_3d"], tmp_path)
    assert verdicts["maps_corrected_below_standard"] == "contradicted"
    assert verdicts["maps_trends"] == "contradicted"


@pytest.mark.slow
def test_study_5_rules_confirm_convergence_where_it_is_made_true(quick_rows, tmp_path):
    from sphstudy.report import build as report

    names = list(report.COUPLED)
    # given the p = 0.1 lines made to converge as h² and the fixed ones as h
    rows = dict(quick_rows)
    rows["seed5_coupled_p010"] = _scale(rows["seed5_coupled_p010"], "l2",
                                        lambda r: r["h_over_lambda"] ** 2.5)
    rows["seed5_coupled_3d_p010"] = _scale(rows["seed5_coupled_3d_p010"], "l2",
                                           lambda r: r["h_over_lambda"] ** 2.5)
    rows["seed5_coupled_fixed"] = _scale(rows["seed5_coupled_fixed"], "l2",
                                         lambda r: r["h_over_lambda"] ** 2)
    verdicts = _decide(report._study_coupled, rows, names, tmp_path)
    # then the slides' claim, contradicted by the real numbers, is confirmed, and the fixed
    # coupling's "does not converge" is contradicted
    assert verdicts["coupled_p010_restores_convergence"] == "confirmed"
    assert verdicts["coupled_fixed_does_not_converge"] == "contradicted"


@pytest.mark.slow
def test_study_6_brookshaw_rule_does_not_call_the_lattice_floor_divergence(quick_rows, tmp_path):
    import copy

    from sphstudy.report import build as report

    # given the disordered Brookshaw lines replaced by the perfect lattice's own values
    # (its finest-levels order is negative: a cancellation dip rising to its floor)
    rows = quick_rows["seed6_laplacian_3d"]
    lattice = {(r["dx_over_h"], r["h_over_lambda"]): r["metrics"]["laplacian_brookshaw_l2"]
               for r in rows if r["sigma_over_dx"] == 0}
    faked = []
    for r in rows:
        r = copy.deepcopy(r)
        if r["sigma_over_dx"] > 0:
            r["metrics"]["laplacian_brookshaw_l2"] = lattice[(r["dx_over_h"], r["h_over_lambda"])]
        faked.append(r)
    verdicts = _decide(report._study_laplacian, {"seed6_laplacian_3d": faked},
                       ["seed6_laplacian_3d"], tmp_path)
    assert verdicts["brookshaw_fails_under_disorder"] == "contradicted"


@pytest.mark.slow
def test_study_7_rule_contradicts_a_converging_symmetric_form(quick_rows, tmp_path):
    from sphstudy.report import build as report

    rows = {"seed7_conservation_3d": _scale(quick_rows["seed7_conservation_3d"], "l2",
                                            lambda r: r["h_over_lambda"] ** 3,
                                            estimator="symmetric")}
    verdicts = _decide(report._study_conservation, rows, ["seed7_conservation_3d"], tmp_path)
    assert verdicts["symmetric_is_a_bad_derivative"] == "contradicted"


@pytest.mark.slow
def test_scenes_rules_contradict_a_converging_surface_error_and_a_worse_correction(
        quick_rows, tmp_path):
    from sphstudy.report.study_scenes import study_scenes

    rows = _relabel(quick_rows["scenes"], "estimator", {"standard": "corrected",
                                                        "corrected": "standard"})
    rows = _scale(rows, "l2_surface", lambda r: r["h_over_lambda"] ** 4, estimator="standard",
                  scene="free_surface")
    verdicts = _decide(study_scenes, {"scenes": rows}, ["scenes"], tmp_path)
    assert verdicts["corrected_better_at_surface"] == "contradicted"
    assert verdicts["standard_diverges_at_surface"] == "contradicted"


@pytest.mark.slow
def test_stability_rules_contradict_a_steeper_floor_and_a_float32_floor_off_the_model(
        quick_rows, tmp_path):
    from sphstudy.report.study_stability import CAMPAIGNS, study_stability

    rows = dict(quick_rows)
    # given float64's standard residual made two powers of h/λ steeper, float32's 100× larger
    rows["stability_roundoff_float64"] = _scale(rows["stability_roundoff_float64"],
                                                "lattice_residual",
                                                lambda r: r["h_over_lambda"] ** -2,
                                                estimator="standard")
    rows["stability_roundoff_float32"] = _scale(rows["stability_roundoff_float32"],
                                                "lattice_residual", lambda r: 100.0)
    verdicts = _decide(study_stability, rows, CAMPAIGNS, tmp_path)
    assert verdicts["roundoff_model"] == "contradicted"
    assert verdicts["float32_floor"] == "contradicted"


@pytest.mark.slow
def test_variable_h_rule_contradicts_grad_h_terms_far_from_ten_percent(quick_rows, tmp_path):
    from sphstudy.report.study_variable_h import CAMPAIGNS, study_variable_h

    # given the grad-h corrected error made 3× the uncorrected one (a 67% effect)
    rows = {"variable_h": _scale(quick_rows["variable_h"], "l2", lambda r: 3.0,
                                 estimator="standard_gradh")}
    verdicts = _decide(study_variable_h, rows, CAMPAIGNS, tmp_path)
    assert verdicts["gradh_terms_order_10_percent"] == "contradicted"


def test_the_pysph_crosscheck_entry_fails_on_a_disagreement_and_is_untested_without_its_file(
        tmp_path):
    from sphstudy.report.build import CROSSCHECK, _crosscheck_claim

    # given the shipped cross-check, and a copy with one estimator 1000× past the tolerance
    data = json.loads(CROSSCHECK.read_text())
    assert _crosscheck_claim(CROSSCHECK).settle().verdict == "passed"
    data["estimators"]["corrected"]["max_rel_diff"] = 1000 * data["tolerance_rel"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    # then the verification fails on the copy, and is untested where no file was written
    assert _crosscheck_claim(tmp_path / "bad.json").settle().verdict == "failed"
    assert _crosscheck_claim(tmp_path / "none.json").settle().verdict == "untested"


def _tension_runs(**changes):
    """A two-case tension table shaped like tension_table's: stable at h/Δx = 1/0.6 (W'' < 0),
    unstable at 1/1.2 (W'' > 0), the noise start agreeing with Swegle, the stress
    suppressing the growth at a small cost; ``changes`` overrides the unstable case."""
    stable = {"n": 8, "swegle": -0.3, "rate_theory": -1.0, "rate_mode": math.nan,
              "noise_growth": 1.0, "noise_unstable": False, "rate_theory_stress": -1.0,
              "stress_growth": 1.0, "stress_unstable": False, "cost": None}
    unstable = {"n": 8, "swegle": 0.4, "rate_theory": 0.5, "rate_mode": 0.5,
                "noise_growth": 1e5, "noise_unstable": True, "rate_theory_stress": -0.1,
                "stress_growth": 2.0, "stress_unstable": False,
                "cost": {"lattice": {"standard": 0.01}, "relaxed": {"standard": 0.012,
                                                                   "corrected": 0.002}}}
    return {("cubic", 0.6): stable, ("cubic", 1.2): unstable | changes}


def test_tension_rules_confirm_agreeing_runs_and_contradict_disagreeing_ones(tmp_path):
    from sphstudy.report.study_dynamics import study_tension

    def decide(runs):
        section = study_tension({}, tmp_path, tmp_path, ("cubic",), (0.6, 1.2), runs=runs)
        return {c.key: c.settle().verdict for c in section.claims}

    # given runs that do what the literature says: every claim holds
    assert set(decide(_tension_runs()).values()) == {"passed", "confirmed"}
    # given a lattice W'' > 0 calls unstable that does not grow, one the stress leaves
    # growing, a remedy that spoils the set 5×, and a seeded mode 10% off its theory
    assert decide(_tension_runs(noise_unstable=False))["tension_swegle_3d"] == "contradicted"
    assert decide(_tension_runs(stress_unstable=True))["tension_artificial_stress"] == \
        "contradicted"
    spoilt = {"lattice": {"standard": 0.01}, "relaxed": {"standard": 0.05, "corrected": 0.01}}
    assert decide(_tension_runs(cost=spoilt))["tension_stress_cost"] == "contradicted"
    assert decide(_tension_runs(rate_mode=0.55))["tension_linear_theory"] == "failed"


@pytest.mark.slow
def test_pairing_and_order_rules_contradict_relabelled_glasses(quick_rows, tmp_path):
    from sphstudy.report.study_dynamics import study_order, study_pairing

    # given the B-spline's and the Wendland's pairing glasses swapped: Wendland glasses pair
    rows = {"dynamics_pairing": _relabel(quick_rows["dynamics_pairing"], "kernel",
                                         {"cubic": "wendland_c4", "wendland_c4": "cubic"})}
    verdicts = _decide(study_pairing, rows, ["dynamics_pairing"], tmp_path)
    assert verdicts["pairing_glass_wendland"] == "contradicted"
    assert verdicts["pairing_dehnen_aly"] == "contradicted"
    # given the difference form's glasses passed off as the "+" form's and the reverse
    swapped = {"dynamics_glass_symmetric": quick_rows["dynamics_glass_difference"],
               "dynamics_glass_difference": quick_rows["dynamics_glass_symmetric"]}
    verdicts = _decide(study_order, swapped, list(swapped), tmp_path)
    assert verdicts["order_plus_form"] == "contradicted"


@pytest.mark.slow
def test_stability_kernel_rules_contradict_a_stable_swegle_case_and_a_pairing_wendland(
        quick_rows, tmp_path):
    import dataclasses

    from sphstudy.report.study_stability import CAMPAIGNS, kernel_table, study_stability

    table = kernel_table(kernels=("cubic", "wendland_c4", "poly5"))

    def decide(ktable):
        section = study_stability({n: quick_rows[n] for n in CAMPAIGNS}, tmp_path, tmp_path,
                                  ktable=ktable)
        return {c.key: c.verdict for c in section.claims}

    # given the real runs, both criteria hold
    verdicts = decide(table)
    assert verdicts["swegle_cubic"] == verdicts["pairing_wendland"] == "confirmed"
    # given a cubic lattice with W''(Δx) > 0 that stays put in tension, and a Wendland
    # lattice that pairs under compression
    faked = []
    for row in table:
        row = dict(row)
        if row["kernel"] == "cubic" and row["swegle"] >= 0.15:
            row["tension_symmetric"] = dataclasses.replace(row["tension_symmetric"],
                                                           unstable=False)
        if row["kernel"] == "wendland_c4":
            row["compression_symmetric"] = dataclasses.replace(row["compression_symmetric"],
                                                               unstable=True)
        faked.append(row)
    verdicts = decide(faked)
    assert verdicts["swegle_cubic"] == verdicts["pairing_wendland"] == "contradicted"


@pytest.mark.slow
def test_grad_h_cost_rule_contradicts_a_correction_costing_half_again(quick_rows):
    from sphstudy.report.study_variable_h import _gradh_cost_claim, _lines

    lines = _lines(quick_rows["variable_h"])

    def timing(gradh_seconds):
        return {"command": "test", "adaptive": {"standard_seconds": 1.0, "solve_seconds": 1.0,
                                                 "gradh_seconds": gradh_seconds}}

    # given the grad-h pass 0.2 s (10% of pass + solve) dearer, then 1 s (50%)
    assert _gradh_cost_claim(lines, timing(1.2)).verdict == "confirmed"
    assert _gradh_cost_claim(lines, timing(2.0)).verdict == "contradicted"


@pytest.mark.slow
def test_glass_rule_contradicts_the_real_glasses_it_cannot_predict(quick_report):
    # the real glasses are the false case: their best statistic's median factor is past
    # the rule's 2× (or its worst past 3×), and the rule says contradicted
    _, verdicts, _ = quick_report
    glass = verdicts["glass_matched_statistic"]
    off = glass["numbers"]["median_factor"] > 2 or glass["numbers"]["worst_factor"] > 3
    assert off and glass["verdict"] == "contradicted"
