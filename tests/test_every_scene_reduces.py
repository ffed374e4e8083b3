"""Every reducer and figure path on a result of every shipped scene (issue 33, finding 8).

A scene that realises no σ/Δx (a snapshot, a glass) or no seed (a snapshot) holds None
for it.  Each test here takes one small result per scene, plus mixed campaigns
(a glass beside the lattice), and runs it through every view: the reduction tables in
every format and by every axis, the closing table of ``sphstudy run``, the
work-precision tables, the recommendation, and every figure.  None of them may fail,
nor show "None" where an axis is absent: an absent axis is an absent column (a blank
beside the cases that do realise it), and a work-precision group of a scene without
σ/Δx is named by its scene.  Each result is built once, in memory-small campaigns
(2D, one kernel, a few cases; the glass relaxes for 50 steps into a cache of its own).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.analysis.plots import (
    _visible_texts,
    convergence_figure,
    convergence_plot,
    error_map_figure,
    layout_problems,
    work_precision_plot,
)
from sphstudy.analysis.reduce import (
    AXES,
    REFINEMENT_AXES,
    ReduceError,
    load_rows,
    parse_where,
    recommend,
    reduce,
    select,
    work_precision,
)
from sphstudy.analysis.tables import render_recommendation, render_reduction, render_work_precision
from sphstudy.campaign.rows import rows_from_records
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import parse_spec
from sphstudy.campaign.store import read_cases
from sphstudy.cli import main
from sphstudy.particles.snapshots import write_sphstudy_snapshot
from sphstudy.scenes import SCENES

FORMATS = ("md", "csv", "json", "tex")
GLASS = "[scene.glass]\ncache = \"{cache}\"\nmax_steps = 50\ncheck_every = 10\n"
# name → ([grid] lines, scene tables); {snapshot} and {cache} are filled in per run
CAMPAIGNS = {
    "lattice": ("dx_over_h = [0.7]\nh_over_lambda = [0.2, 0.1]\nsigma_over_dx = [0.0, 0.2]\n"
                "seed = [0, 1]", ""),
    "free_surface": ('scene = ["free_surface"]\ndx_over_h = [0.7]\nh_over_lambda = [0.2, 0.1]\n'
                     "sigma_over_dx = [0.1]\nseed = [0]",
                     "[scene.free_surface]\nthickness_over_h = 8.0\n"),
    "file": ('scene = ["file"]\nh_over_lambda = [0.2, 0.1]',
             '[scene.file]\npath = "{snapshot}"\n'),
    "glass": ('scene = ["glass"]\ndx_over_h = [0.7]\nh_over_lambda = [0.2, 0.1]\nseed = [0]',
              GLASS),
    "graded": ('scene = ["graded"]\ndx_over_h = [0.7]\nh_over_lambda = [0.2, 0.1]\n'
               "grading = [0.3]\nsigma_over_dx = [0.0]\nseed = [0]", ""),
    # a snapshot and a glass beside the lattice, along h/λ: σ/Δx a line key the snapshot's
    # and the glass's lines lack, and a seed the snapshot's lack
    "file+glass+lattice": ('scene = ["file", "glass", "lattice"]\ndx_over_h = [0.7]\n'
                           "h_over_lambda = [0.2, 0.1]\nsigma_over_dx = [0.0, 0.1]\nseed = [0]",
                           GLASS + '[scene.file]\npath = "{snapshot}"\n'),
    # a run, not a particle set: Sod's tube at n = 64 and 128 to t = 0.05, both forms, in 1D
    "tube": ('scene = ["tube"]\nh_over_lambda = [0.01875, 0.009375]',
             "[scene.tube]\nt_end = 0.05\n", (1, '["symmetric", "corrected"]')),
    # the Taylor-Green vortex at 8² and 12² (h = 1.3Δx) to t = 0.02, a perfect lattice
    "taylor_green": ('scene = ["taylor_green"]\ndx_over_h = [0.7692307692307693]\n'
                     "h_over_lambda = [0.1625, 0.10833333333333334]\nsigma_over_dx = [0.0]",
                     "[scene.taylor_green]\nt_end = 0.02\nfit_from = 0.0\n",
                     (2, '["symmetric"]')),
    # plane Poiseuille flow at 8² and 12² (h = 1.3Δx) to 0.05 L²/ν, between walls
    "poiseuille": ('scene = ["poiseuille"]\ndx_over_h = [0.7692307692307693]\n'
                   "h_over_lambda = [0.1625, 0.10833333333333334]\nsigma_over_dx = [0.0]",
                   "[scene.poiseuille]\nviscous_time = 0.05\n", (2, '["symmetric"]')),
    # the lid-driven cavity at 20² and 24² (h = 1.3Δx, Re = 100) to t = 0.5
    "cavity": ('scene = ["cavity"]\ndx_over_h = [0.7692307692307693]\n'
               "h_over_lambda = [0.065, 0.05416666666666667]\nsigma_over_dx = [0.0]",
               "[scene.cavity]\nt_end = 0.5\naverage_over = 0.125\nsample_every = 0.025\n",
               (2, '["symmetric"]')),
    # one h/λ: the only axis that refines is σ/Δx, which the glass does not realise
    # (the closing table of `sphstudy run` died here: None / int)
    "glass+lattice-along-sigma": ('scene = ["glass", "lattice"]\ndx_over_h = [0.7]\n'
                                 "h_over_lambda = [0.1]\nsigma_over_dx = [0.0, 0.1]\n"
                                 "seed = [0]", GLASS),
}
# the scenes whose cases realise no σ/Δx: their work-precision group is the scene
NO_SIGMA = {"file", "glass", "tube"}


def _spec_text(name, snapshot, cache):
    grid, scene_tables, *own = CAMPAIGNS[name]  # (dim, estimators) where not 2D's
    dim, estimators = own[0] if own else (2, '["standard", "corrected"]')
    return (f'[campaign]\nname = "every-scene"\ndim = {dim}\n\n[grid]\nkernel = ["cubic"]\n'
            f'estimator = {estimators}\n{grid}\n\n'
            + scene_tables.format(snapshot=snapshot, cache=cache))


def _snapshot(path):
    """A 12 × 12 lattice in the unit square, jittered by 0.1 Δx, h = 1.2 Δx."""
    n = 12
    sites = (np.arange(n) + 0.5) / n
    pos = np.stack(np.meshgrid(sites, sites, indexing="ij"), -1).reshape(-1, 2)
    pos = (pos + np.random.default_rng(33).normal(0.0, 0.1 / n, pos.shape)) % 1.0
    write_sphstudy_snapshot(path, pos, np.full(len(pos), 1.2 / n), box=[1.0, 1.0])


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """name → (result file, spec file): every campaign of :data:`CAMPAIGNS` run once."""
    root = tmp_path_factory.mktemp("every_scene")
    snapshot, cache = root / "snapshot.h5", root / "glass"
    _snapshot(snapshot)
    out = {}
    for i, name in enumerate(CAMPAIGNS):
        spec = root / f"c{i}.toml"
        spec.write_text(_spec_text(name, snapshot, cache))
        path = root / f"c{i}.h5"
        run_campaign(parse_spec(spec.read_text()), path, MPI.COMM_WORLD, quiet=True)
        out[name] = (path, spec)
    return out


@pytest.fixture(scope="module")
def results(built):
    return {name: path for name, (path, _) in built.items()}


def _absent(name, rows):
    """The refinement axes none of the result's cases realises (σ/Δx of a glass)."""
    return [a for a in REFINEMENT_AXES if all(r.get(a) is None for r in rows)]


def test_every_shipped_scene_has_a_result_here():
    # a new scene joins CAMPAIGNS (and so every view below) before it ships
    assert set(SCENES) <= set(CAMPAIGNS), sorted(set(SCENES) - set(CAMPAIGNS))


@pytest.mark.parametrize("name", list(CAMPAIGNS))
def test_the_reduction_renders_in_every_format_along_every_axis_and_by_every_axis(
        name, results):
    # given the result of one scene (or a mix of scenes)
    rows = load_rows(results[name])
    # when it is reduced as `sphstudy reduce` does by default, in every format
    red = reduce(rows)
    texts = {fmt: render_reduction(red, fmt) for fmt in FORMATS}
    # then no table shows None, and an axis no case realises has no column
    assert "None" not in texts["md"] and "None" not in texts["tex"]
    json.loads(texts["json"])
    for axis in _absent(name, rows):
        header = texts["md"].split("\n")[2]
        assert {"sigma_over_dx": "σ/Δx", "dx_over_h": "Δx/h"}[axis] not in header, header
    # and along each refinement axis the reduction is made, or refused in one sentence
    for along in REFINEMENT_AXES:
        try:
            md = render_reduction(reduce(rows, along=along))
        except ReduceError as exc:
            assert "None" not in str(exc) and "\n" not in str(exc), exc
        else:
            assert "None" not in md
    # and by every axis it may be grouped by
    for key in AXES:
        if key in (red.along, "seed"):
            continue
        md = render_reduction(reduce(rows, by=[key]))
        assert "None" not in md, key
    # and a --where on σ/Δx names the scenes that have none, not a value None
    scenes = sorted({r["scene"] for r in rows} & NO_SIGMA)
    if scenes:
        with pytest.raises(ReduceError, match=f"; no sigma_over_dx in scene {', '.join(scenes)}$"):
            select(rows, parse_where("sigma_over_dx=0.5"))
    md = render_reduction(reduce(rows, by=["scene", "kernel", "estimator"]))
    # (each scene in a table of its own, or named in the note of the cases left out)
    assert all(f"scene = {s}" in md or f"scene {s}, which realise" in md
               for s in {r["scene"] for r in rows}), md  # fmt: skip


@pytest.mark.parametrize("name", list(CAMPAIGNS))
def test_the_closing_table_of_a_run_is_printed_for_every_result(name, results):
    # given the records a run's journal holds, reduced as `sphstudy run` reduces them
    records = read_cases(results[name])
    red = reduce(rows_from_records(records.values()))
    md = render_reduction(red)
    # then every case is in the table or named in a note beneath it
    placed = sum(lv.n_seeds + len(lv.flags) for b in red.blocks for ln in b.lines
                 for lv in ln.levels)  # fmt: skip
    assert placed + sum(red.unplaced.values()) == len(records)
    assert "None" not in md
    if name == "glass+lattice-along-sigma":
        assert red.along == "sigma_over_dx" and red.unplaced == {"glass": 2}
        assert ("not in these tables: 2 cases of scene glass, which realise no σ/Δx "
                "(reduce them with --where scene=glass)") in md


@pytest.mark.parametrize("name", list(CAMPAIGNS))
def test_work_precision_and_the_recommendation_group_a_scene_without_sigma_by_scene(
        name, results):
    rows = load_rows(results[name])
    scenes = {r["scene"] for r in rows}
    # when the work-precision tables and a recommendation are made, in every format
    configs = work_precision(rows)
    texts = {fmt: render_work_precision(configs, "l2", fmt) for fmt in FORMATS}
    answers = recommend(configs, 1e-2)
    rec = render_recommendation(answers)
    json.loads(render_recommendation(answers, fmt="json"))
    json.loads(texts["json"])
    # then nothing shows None, and each scene without σ/Δx is a disorder group of its own
    assert "None" not in texts["md"] + texts["tex"] + rec
    for scene in scenes & NO_SIGMA:
        assert f"cost against L2 error — scene {scene} " in texts["md"]
        assert any(a["disorder"] == f"scene {scene}" and a["sigma_over_dx"] is None
                   for a in answers)  # fmt: skip
        assert rec.count(f"scene {scene}, target L2 ≤ 0.01: ") == 1
    if scenes <= NO_SIGMA:
        assert "σ/Δx" not in texts["md"] + rec
    assert len(answers) == len({(c["sigma_over_dx"], c["scene"] if c["sigma_over_dx"] is None
                                 else "") for c in configs})  # fmt: skip


def test_particles_per_wavelength_cube_follow_the_snapshots_wavelength(results):
    # given a snapshot (12 × 12 particles in a unit box) read at h/λ = 0.2 and 0.1, so its
    # box holds 2 and 1 wavelengths (λ = 0.5, 1)
    configs = work_precision(load_rows(results["file"]))
    # then a wavelength square holds (λ/Δx)² = 36 and 144 particles, not 144 at both
    got = {round(c["h_over_lambda_realised"], 6): c["particles_per_lambda"] for c in configs}
    assert got == pytest.approx({0.2: 36.0, 0.1: 144.0})


def _drawn_cleanly(fig):
    """The checks :func:`sphstudy.analysis.plots._save` makes (it draws the canvas), and no text
    of the figure (axis label, heading, legend entry) reads None."""
    import matplotlib.pyplot as plt

    assert layout_problems(fig) == []
    texts = [t.get_text() for t in _visible_texts(fig)]
    plt.close(fig)
    assert not [t for t in texts if "None" in t], texts
    return texts


@pytest.mark.parametrize("name", list(CAMPAIGNS))
def test_every_figure_is_drawn_with_no_none_label(name, results):
    # given one scene's result
    rows = load_rows(results[name])
    # when each figure is drawn: convergence without panels, with a panel per σ/Δx where
    # some case lacks it (tests/test_plots.py draws those of the lattice), with a panel per
    # scene where one scene's panel has no value of the refinement axis, and work-precision
    red = reduce(rows)
    panels = ([None] + (["sigma_over_dx"] if any(r["sigma_over_dx"] is None for r in rows)
                        else []) + (["scene"] if red.unplaced else []))
    # (a panel per value of the refinement axis would be one level)
    for panel in (p for p in panels if p != red.along):
        fig, data = convergence_plot(rows, panels=panel)
        texts = _drawn_cleanly(fig)
        assert all(p["lines"] for p in data["panels"])
        # then a panel of the cases with no σ/Δx is headed by their scene
        if panel == "sigma_over_dx" and NO_SIGMA & {r["scene"] for r in data_rows(rows, data)}:
            assert any(t.startswith("scene ") and t.endswith("(no σ/Δx)") for t in texts), texts
    fig, data = work_precision_plot(rows)
    texts = _drawn_cleanly(fig)
    # and the front of each scene without σ/Δx is named by its scene
    for scene in NO_SIGMA & {r["scene"] for r in rows}:
        assert f"scene {scene} (front)" in texts


def data_rows(rows, data):
    """The rows a convergence figure drew (not those it left out as unplaced)."""
    return [r for r in rows if r["scene"] not in data["unplaced"]]


def test_an_error_map_leaves_out_the_cases_without_its_axes(results, tmp_path):
    # given a snapshot and a glass beside the lattice, mapped over σ/Δx and h/λ
    paths = error_map_figure(load_rows(results["file+glass+lattice"]), tmp_path / "map",
                             x="sigma_over_dx", formats=("png",))  # fmt: skip
    # then the lattice's cells are drawn, and the snapshot and the glass have none
    data = json.loads(paths[-1].read_text())
    assert data["x"] == [0.0, 0.1] and data["layout_problems"] == []
    # and a map of a glass alone over σ/Δx is refused in one sentence
    with pytest.raises(ValueError, match="^no case realises both sigma_over_dx and "
                       "h_over_lambda: no error map to draw$"):  # fmt: skip
        error_map_figure(load_rows(results["glass"]), tmp_path / "m", x="sigma_over_dx")


def test_a_figure_along_an_axis_the_glass_lacks_says_which_cases_it_left_out(results, tmp_path):
    # given the glass beside the lattice at one h/λ, drawn along σ/Δx
    said = []
    convergence_figure(results["glass+lattice-along-sigma"], tmp_path, formats=("png",),
                       log=said.append)  # fmt: skip
    # then the glass's cases are named as not drawn, in the log and the JSON
    assert said == ["convergence_sigma_over_dx: not drawn: 2 cases of scene glass, which "
                    "realise no σ/Δx (reduce them with --where scene=glass)"]
    data = json.loads((tmp_path / "convergence_sigma_over_dx.json").read_text())
    assert data["unplaced"] == {"glass": 2}


# ------------------------------------------------------------------ the command line
@pytest.mark.parametrize("name", ["file", "glass"])
def test_plot_reduce_work_precision_and_recommend_commands_on_a_snapshot_and_a_glass(
        name, results, tmp_path, capsys):
    path = str(results[name])
    # when `sphstudy plot` draws both figures of a file or glass result
    assert main(["plot", path, "-o", str(tmp_path), "--formats", "png"]) == 0
    # then both are written (the work-precision figure died of None.__format__)
    assert (tmp_path / "convergence_h_over_lambda.png").exists()
    assert (tmp_path / "work_precision.png").exists()
    # and `reduce --work-precision` and `--recommend` print their tables
    capsys.readouterr()
    assert main(["reduce", path, "--work-precision"]) == 0
    assert f"— scene {name} (λ = 1" in capsys.readouterr().out
    assert main(["reduce", path, "--recommend", "--target-error", "1e-2"]) == 0
    assert f"scene {name}, target L2 ≤ 0.01" in capsys.readouterr().out


def test_plot_panels_that_are_no_axis_are_refused_in_one_line_naming_the_allowed(
        results, tmp_path, capsys):
    # when `sphstudy plot --panels nonsense` is asked for (it raised KeyError)
    code = main(["plot", str(results["lattice"]), "-o", str(tmp_path), "--panels", "nonsense"])
    # then it exits 2 with one line naming the option, the value and the allowed axes
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err == ("sphstudy: error: --panels 'nonsense' is not an axis; allowed: "
                   + ", ".join(AXES) + "\n")
    assert not list(tmp_path.iterdir())  # refused before a figure was drawn


def test_a_run_of_the_glass_beside_the_lattice_prints_its_closing_table(built, tmp_path):
    # given a campaign of the glass and the lattice where only σ/Δx refines, already run
    # (the cases are resumed: the process itself prints the closing table)
    result, spec = built["glass+lattice-along-sigma"]
    out = tmp_path / "again.h5"
    for suffix in ("", ".journal"):
        Path(str(out) + suffix).write_bytes(Path(str(result) + suffix).read_bytes())
    # when `sphstudy run` runs it in a process of its own
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).parent.parent)  # fmt: skip
    # then it ends 0 with the lattice's table and a note naming the glass cases left out
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "L2 error along σ/Δx" in proc.stdout
    assert "not in these tables: 2 cases of scene glass" in proc.stdout
    assert "results: " in proc.stdout and "Traceback" not in proc.stderr
