"""The quick seed report, run for real under mpiexec -n 2, and its verdicts checked."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sphstudy.report import QUICK, STUDIES, campaign_text
from sphstudy.spec import parse_spec

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"
NAMES = [name for names, _ in STUDIES for name in names]
pytestmark = pytest.mark.mpi


def test_every_seed_campaign_is_a_study_and_its_quick_variant_is_smaller():
    patterns = ("seed*.toml", "stability*.toml", "scenes.toml", "variable_h.toml",
                "dynamics*.toml")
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
                "nonfinite_flagged", "slab_interior_is_lattice", "tension_linear_theory"):
        assert kinds[key] == "verification", key
    assert "### Claims" in text and "### Verifications" in text


def test_lattice_computation_matches_theory_to_1e_10(quick_report):
    _, verdicts, _ = quick_report
    claim = verdicts["lattice_matches_theory"]
    assert claim["verdict"] == "passed"
    assert claim["numbers"]["levels_compared"] > 100
    assert claim["numbers"]["max_difference"] <= 1e-10


def test_standard_grows_under_disorder_while_corrected_converges_at_second_order(quick_report):
    _, verdicts, _ = quick_report
    grows = verdicts["disorder_standard_stops_converging"]
    assert grows["verdict"] == "confirmed"
    # in 1D, 3D and 3D with the oblique wave vector, every such line was fitted and grows
    places = {tag.split(" standard")[0] for tag in grows["numbers"]}
    assert places == {"1D", "3D", "3D oblique"}
    assert all(v is not None and v < 0 for v in grows["numbers"].values())
    # the corrected forms keep converging where the standard one grows
    keeps = verdicts["disorder_corrected_keeps_converging"]
    assert keeps["verdict"] == "confirmed"
    assert all(v > 0 for v in keeps["numbers"].values())


def test_discretisation_slopes_are_ordered_by_beta(quick_report):
    from sphstudy.kernels import get_kernel

    _, verdicts, _ = quick_report
    for which in ("generic", "aligned"):
        claim = verdicts[f"slopes_ordered_by_beta_{which}"]
        assert claim["verdict"] == "confirmed"
        for slopes in claim["numbers"].values():
            ranked = sorted((get_kernel(k).beta, s) for k, s in slopes.items() if k != "gaussian")
            assert len(ranked) >= 2
            assert [s for _, s in ranked] == sorted(s for _, s in ranked)


def test_symmetric_form_conserves_to_round_off_and_consistent_forms_do_not(quick_report):
    _, verdicts, _ = quick_report
    assert verdicts["symmetric_conserves"]["verdict"] == "passed"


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
    assert verdicts["roundoff_model"]["verdict"] == "confirmed"
    # the dynamic check grows at the linear rate and finds Swegle's tensile instability
    assert verdicts["dynamic_rate"]["verdict"] == "passed"
    assert verdicts["swegle_cubic"]["verdict"] == "confirmed"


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
