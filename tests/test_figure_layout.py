"""Every figure the package draws, checked as a picture: no text runs into another, no
legend hides a data mark, nothing leaves the canvas
(:func:`sphstudy.analysis.plots.layout_problems`),
and the checker itself reports each of those when it is there.

The figures are drawn from synthetic data shaped like each report's (the report
modules build their series from campaigns too large for a test); a figure written by
``_save`` carries the checker's findings in its JSON, which is what most tests read.
"""

import json
import math
import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sphstudy.analysis import plots  # noqa: E402
from sphstudy.analysis.plots import (
    convergence_figure,
    convergence_plot,
    error_map_figure,
    layout_problems,
    metric_label,
    series_figure,
    work_precision_figure,
)
from sphstudy.analysis.reduce import load_rows  # noqa: E402
from sphstudy.core.kernels import get_kernel  # noqa: E402

from .test_reduce import SPEC, write_synthetic  # noqa: E402

H = np.array([0.2, 0.1, 0.05, 0.025, 0.0125])
# The checks draw each figure on the canvas; writing its 250-dpi PNG is only for a person
# to look at (SPHSTUDY_TEST_PNG=1, with pytest's --basetemp to find them) and costs time.
FORMATS = ("png",) if os.environ.get("SPHSTUDY_TEST_PNG") else ()


def _problems(paths) -> list:
    """The layout problems ``_save`` found in the figure it wrote (from its JSON)."""
    (side,) = [p for p in paths if p.suffix == ".json"]
    return json.loads(side.read_text())["layout_problems"]


# ------------------------------------------------------------------ the checker itself
def test_checker_passes_a_clean_figure():
    # given a plain figure with a legend off to the side of its points
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([1, 2, 3], [1, 4, 9], marker="o", label="data")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_xlim(0, 8)
    ax.legend(loc="upper right")
    fig.tight_layout()
    # when it is checked, then nothing is reported (no false alarm on a good figure)
    assert layout_problems(fig) == []
    plt.close(fig)


def test_checker_reports_texts_that_overlap():
    # given two annotations written on top of each other
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([1, 2], [1, 2])
    ax.text(1.5, 1.5, "first label")
    ax.text(1.52, 1.52, "second label")
    fig.tight_layout()
    # when it is checked, then the pair is named
    problems = layout_problems(fig)
    assert any("overlap" in p and "first label" in p and "second label" in p for p in problems)
    plt.close(fig)


def test_checker_reports_colliding_tick_labels():
    # given a linear axis with far more labelled ticks than its width holds
    fig, ax = plt.subplots(figsize=(1.5, 1.5))
    ax.plot([0, 1], [0, 1])
    ax.set_xticks(np.linspace(0, 1, 21))
    # when it is checked, then tick labels running into each other are reported
    assert any(p.startswith("texts overlap") for p in layout_problems(fig))
    plt.close(fig)


def test_checker_reports_a_legend_over_markers_scatter_and_error_bars():
    # given markers, scatter points and error bars all under a legend in the middle
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 0.5, 1], [0, 0.5, 1], ls="none", marker="o", label="markers")
    ax.scatter([0.5], [0.45], label="scatter")
    ax.errorbar([0.48], [0.55], yerr=[0.05], fmt="none", label="bars")
    ax.legend(loc="center")
    # when it is checked, then each kind of mark under it is reported
    problems = " | ".join(layout_problems(fig))
    for what in ("a marker", "a scatter point", "an error bar"):
        assert f"point(s) of {what}" in problems, what
    plt.close(fig)


def test_checker_ignores_a_line_without_markers_under_a_legend_and_points_out_of_view():
    # given a legend over a plain line, and a marker clipped away outside the view
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], [0.5, 0.5], label="line")
    ax.plot([5], [0.5], marker="o", label="far away")
    ax.set_xlim(0, 1)
    ax.legend(loc="center")
    # when it is checked, then neither counts as a hidden data marker
    assert not [p for p in layout_problems(fig) if "covers" in p]
    plt.close(fig)


def test_checker_reports_text_outside_the_canvas():
    # given a label placed beyond the figure's right edge
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([1, 2], [1, 2])
    fig.text(1.02, 0.5, "off the page")
    # when it is checked, then it is reported as outside
    assert "text outside the figure: 'off the page'" in layout_problems(fig)
    plt.close(fig)


def test_save_warns_on_stderr_naming_the_file_and_still_writes_it(tmp_path, capsys):
    # given a figure with overlapping texts
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.text(0.5, 0.5, "clash")
    ax.text(0.5, 0.5, "clash too")
    # when it is saved
    paths = plots._save(fig, tmp_path, "bad", ("png",), {})
    plt.close(fig)
    # then the figure is written, the problem is recorded beside it and said on stderr
    assert (tmp_path / "bad.png").exists()
    assert _problems(paths) and "clash" in _problems(paths)[0]
    err = capsys.readouterr().err
    assert "warning: figure" in err and str(tmp_path / "bad") in err and "clash" in err


# ------------------------------------------------------------------ convergence figures
def _law(p, h):
    # three estimators: h² on the lattice; under disorder standard grows as h^-0.5,
    # corrected falls as h, rk1 as h^1.5 — lines that separate, as a study's do
    scale = {"standard": 3.0, "corrected": 1.0, "rk1": 0.4}[p["estimator"]]
    if p["sigma_over_dx"] == 0:
        return scale * h**2
    noise = 1 + 0.05 * math.sin(7 * p["seed"] + 40 * h)
    order = {"standard": -0.5, "corrected": 1.0, "rk1": 1.5}[p["estimator"]]
    return 0.01 * scale * (h / 0.05) ** order * noise


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    spec = SPEC.replace('estimator = ["standard", "corrected"]',
                        'estimator = ["standard", "corrected", "rk1"]').replace(
        "seed = [0, 1, 2, 3, 4, 5, 6, 7]", "seed = [0, 1, 2]")  # fmt: skip
    return load_rows(write_synthetic(tmp_path_factory.mktemp("layout") / "s.h5", spec, _law))


def _triangles(fig):
    return [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == "slope-triangle"]


def test_convergence_figure_draws_the_claimed_slopes_negative_too_and_is_clean(rows, tmp_path):
    # given a claim of h² on the lattice and, under disorder, standard growing as h^-0.5
    slopes = {0.0: (2,), 0.2: (-0.5, 1)}
    # when the figure is drawn with those slopes
    fig, data = convergence_plot(rows, along="h_over_lambda", by=["estimator"],
                                 panels="sigma_over_dx", slopes=slopes)  # fmt: skip
    # then each panel has the triangles asked for, and each hypotenuse has that slope
    assert [p["slope_triangles"] for p in data["panels"]] == [[2], [-0.5, 1]]
    drawn = []
    for ax in fig.axes:
        for line in ax.lines:
            if line.get_gid() == "slope-triangle":
                x, y = line.get_data()
                drawn.append(math.log(y[2] / y[0]) / math.log(x[2] / x[0]))
    assert drawn == pytest.approx([2, -0.5, 1])
    # and a negative order's triangle rises towards the fine end (smaller h/λ)
    x, y = _triangles(fig)[1].get_data()
    fine, coarse = (0, 2) if x[0] < x[2] else (2, 0)
    assert y[fine] > y[coarse]
    # and each triangle's label is its order, minus sign included
    labels = {t.get_text() for ax in fig.axes for t in ax.texts if t.get_gid() == "slope-label"}
    assert labels == {"2", "\N{MINUS SIGN}0.5", "1"}
    # and the picture is clean: no overlap, no legend over a mark, nothing off the canvas
    assert layout_problems(fig) == []
    # and the axis says what the error is measured in
    assert fig.axes[0].get_ylabel() == r"$L_2$ error / $(A_0|\mathbf{k}|)$"
    plt.close(fig)
    # and saved, it is clean too (the JSON records the check)
    paths = convergence_figure(rows, tmp_path, along="h_over_lambda", by=["estimator"],
                               panels="sigma_over_dx", slopes=slopes, formats=FORMATS,
                               stem="convergence_slopes")  # fmt: skip
    assert _problems(paths) == []


def test_no_slopes_no_triangle_and_no_theory_no_word_of_theory(rows):
    # given only the disordered rows (no lattice theory) and no slopes asked for
    disordered = [r for r in rows if r["sigma_over_dx"] > 0]
    # when the figure is drawn
    fig, data = convergence_plot(disordered, along="h_over_lambda", by=["estimator"])
    # then there is no triangle and the key does not mention theory lines
    assert not _triangles(fig) and data["panels"][0]["slope_triangles"] == []
    (legend,) = fig.legends
    assert legend.get_title().get_text() == "markers: computed"
    assert layout_problems(fig) == []
    plt.close(fig)
    # and with the lattice rows, whose theory lines are drawn, the key says "solid: theory"
    fig, _ = convergence_plot(rows, along="h_over_lambda", by=["estimator"],
                              panels="sigma_over_dx")  # fmt: skip
    assert "solid: theory" in fig.legends[0].get_title().get_text()
    plt.close(fig)


def test_a_slope_of_zero_is_refused(rows):
    with pytest.raises(ValueError, match="non-zero"):
        convergence_plot(rows, along="h_over_lambda", by=["estimator"], slopes=(0,))


@pytest.mark.parametrize(("metric", "scale"), [
    ("l2", r"$(A_0|\mathbf{k}|)$"), ("linf", r"$(A_0|\mathbf{k}|)$"),
    ("l2_discretisation", r"$(A_0|\mathbf{k}|)$"), ("l2_surface", r"$(A_0|\mathbf{k}|)$"),
    ("laplacian_brookshaw_l2", r"$(A_0|\mathbf{k}|^2)$")])  # fmt: skip
def test_axis_labels_carry_the_normalisation(metric, scale):
    assert metric_label(metric).endswith(" / " + scale)


def test_many_lines_split_over_figures_are_each_clean(rows, tmp_path):
    # given 10 kernels × 3 estimators under disorder: split over several figures
    many = [r | {"kernel": f"k{j}", "metrics": r["metrics"] | {"l2": r["metrics"]["l2"] * 1.3**j}}
            for j in range(4) for r in rows if r["sigma_over_dx"] > 0]
    # when they are drawn with a slope
    paths = convergence_figure(many, tmp_path, by=["kernel", "estimator"], formats=(),
                               log=lambda _: None, slopes=(1,))  # fmt: skip
    # then each figure is clean
    sides = [p for p in paths if p.suffix == ".json"]
    assert len(sides) == 2
    assert all(json.loads(s.read_text())["layout_problems"] == [] for s in sides)


def test_work_precision_and_error_map_figures_are_clean(rows, tmp_path):
    assert _problems(work_precision_figure(rows, tmp_path, formats=FORMATS)) == []
    # an error map of 2 estimators over a 5 × 3 grid of cells with their values printed
    cells = [r | {"dx_over_h": d} for r in rows if r["sigma_over_dx"] > 0
             for d in (0.5, 0.7, 0.9)]  # fmt: skip
    paths = error_map_figure(cells, tmp_path / "maps", by="estimator", formats=FORMATS)
    assert _problems(paths) == []


# ------------------------------------------------------------------ Study 1: panels
STUDY1_DX = (0.152, 0.16, 0.168, 0.17391304347826086, 0.185, 0.19047619047619047, 0.202,
             0.20689655172413793, 0.21052631578947367, 0.2222222222222222, 0.226,
             0.23529411764705882, 0.24, 0.246, 0.2608695652173913, 0.26666666666666666,
             0.276, 0.2857142857142857, 0.304, 0.3076923076923077, 0.3157894736842105, 0.339,
             0.35294117647058826, 0.36363636363636365, 0.371, 0.4, 0.409, 0.4444444444444444,
             0.452, 0.46153846153846156, 0.511, 0.5454545454545454, 0.557,
             0.5714285714285714, 0.616, 0.6666666666666666, 0.689, 0.731, 0.8, 0.83,
             0.8571428571428571, 0.892, 1.04, 1.09, 1.24)  # campaigns/seed1_dx_1d.toml
GENERIC, ALIGNED = "generic Δx/h", "aligned Δx/h = 2κ/(2n+1)"


def study1_series():
    """Study 1 shaped like the report's: six kernels, errors c·(Δx/h)^(β+1) at generic
    Δx/h and c·(Δx/h)^(β+2) along the aligned sequence, each sequence its own panel with
    its own theory line, and a reference slope per kernel and panel near the fine end."""
    series, refs = [], []
    x = np.array(STUDY1_DX)
    kernels = ("cubic", "wendland_c2", "poly5", "quintic", "wendland_c4", "gaussian")
    for i, name in enumerate(kernels):
        kernel = get_kernel(name)
        m = 2 * kernel.kappa / x
        aligned = (np.abs(m - np.round(m)) < 1e-6) & (np.round(m) % 2 == 1)
        generic = np.abs(m - np.round(m)) > 0.1
        label = f"{name} (β={kernel.beta})"
        c = 0.02 * 1.5**i
        for panel, chosen, order, f in ((GENERIC, generic, kernel.beta + 1, 1.0),
                                        (ALIGNED, aligned, kernel.beta + 2, 0.3)):
            xs = x[chosen]
            theory = c * f * xs**order
            series.append({"label": label, "panel": panel, "x": xs, "y": theory,
                           "style": "line"})
            series.append({"label": f"{name} {panel}", "colour_of": label, "legend": False,
                           "panel": panel, "x": xs, "y": theory * (1 + 0.1 * np.sin(7 * xs)),
                           "style": "markers", "hollow": panel == ALIGNED})  # fmt: skip
            mid = xs.min() * (xs.max() / xs.min()) ** 0.4
            refs.append({"panel": panel, "order": order, "x": [mid, xs.min()],
                         "y0": 0.25 * c * f * mid**order, "colour_of": label,
                         "label": f"{order}"})
    refs[0]["legend"] = "dashed: slope β+1 | β+2"
    return series, refs


def test_study1_has_one_panel_per_sequence_with_its_own_theory_and_reference_slopes(tmp_path):
    # given Study-1 series carrying a panel each, and per-panel reference slopes
    series, refs = study1_series()
    # when the figure is drawn
    paths = series_figure(series, tmp_path / "s1_discretisation_dx_1d", r"$\Delta x/h$",
                          metric_label("l2_discretisation"), references=refs,
                          title="1D, h/λ = 0.05: lines analysis, markers computed",
                          formats=FORMATS)  # fmt: skip
    # then it is clean: the six kernels' labels and the reference labels collide nowhere
    assert _problems(paths) == []
    data = json.loads(paths[-1].read_text())
    # and it has the two panels, each reference slope drawn in its own panel only
    assert data["panels"] == [GENERIC, ALIGNED]
    assert len(data["references"]) == 12
    for ref in data["references"]:
        x, y = ref["x"], ref["y"]
        assert math.log(y[1] / y[0]) / math.log(x[1] / x[0]) == pytest.approx(ref["order"])
    # and each panel's theory line has only that sequence's points (no zig-zag)
    cubic = [s for s in data["series"] if s["label"] == "cubic (β=2)"]
    assert [s["panel"] for s in cubic] == [GENERIC, ALIGNED]
    assert all(np.all(np.diff(s["x"]) > 0) for s in cubic)


def test_series_figure_refuses_a_reference_to_no_panel(tmp_path):
    series = [{"label": "a", "panel": "one", "x": H, "y": H**2}]
    with pytest.raises(ValueError, match="panel"):
        series_figure(series, tmp_path / "x", "x", "y", formats=(),
                      references=[{"panel": "two", "order": 2, "x": [0.1, 0.01], "y0": 1}])


# ------------------------------------------------------------------ the reports' series
def _coupled():  # report.py, Study 5
    return [{"label": f"{e}, p = {p:g}", "x": H, "y": 0.3 * H ** (1.5 * p - 1) * f,
             "yerr": 0.03 * H ** (1.5 * p - 1) * f}
            for p in (0.0, 0.1, 1.0) for e, f in (("standard", 1.0), ("corrected", 0.01))
            if e == "standard" or p == 0]  # fmt: skip


def _laplacian():  # report.py, Study 6
    return [{"label": f"{form}, h = {hdx:.2g}Δx", "x": H,
             "y": (0.5 / H if form == "brookshaw" else 3 * H**2) / hdx, "yerr": 0.05 * H}
            for form in ("brookshaw", "corrected") for hdx in (1.0, 1.5)]  # fmt: skip


def _roundoff():  # report_stability.py
    return [{"label": f"{e}, {p}", "x": H, "hollow": p == "float32",
             "y": (1e-16 if p == "float64" else 5e-8) * H**s}
            for p in ("float32", "float64")
            for e, s in (("corrected", -1), ("difference", -1), ("standard", -2))]


def _scenes():  # report_scenes.py, one estimator
    out = []
    for sigma in (0.0, 0.2):
        out += [{"label": f"lattice σ/Δx={sigma:g}", "x": H, "y": 3 * H**2 + sigma * 0.01 / H},
                {"label": f"slab interior σ/Δx={sigma:g}", "x": H, "hollow": True,
                 "y": 3 * H**2 + sigma * 0.01 / H},
                {"label": f"slab surface σ/Δx={sigma:g}", "x": H, "y": 0.3 * H + sigma / H}]
    return out


def _profile():  # report_scenes.py, against the distance from the face
    d = np.arange(0.25, 4, 0.5)
    return [{"label": e, "x": d, "y": 0.1 * np.exp(-d) * f + 1e-4}
            for e, f in (("standard", 1), ("corrected", 0.1), ("rk1", 0.05))]


def _h_forms():  # report_variable_h.py
    return [{"label": f, "x": H, "y": 3 * H**2 * (1 + 0.3 * i)}
            for i, f in enumerate(("gather", "scatter", "mean_h", "mean_kernel"))]


def _gradh():  # report_variable_h.py
    return [{"label": f"{e} a={a:g} σ/Δx={s:g}", "hollow": hollow, "x": H,
             "y": (1 + a) * (3 * H**2 + s * 0.01 / H) * (0.5 if hollow else 1)}
            for a in (0.3, 0.6) for s in (0.0, 0.1)
            for e, hollow in (("standard", False), ("standard_gradh", True))]  # fmt: skip


def _order():  # report_dynamics.py, over time
    t = np.linspace(0, 50, 30)
    out = []
    for k in ("cubic", "wendland_c4"):
        for hdx in (1.2, 1.5):
            label = f"{k} h/Δx={hdx:.3g}"
            out += [{"label": label, "x": t, "y": 0.1 * np.exp(-t / 10) + 1e-3, "style": "line"},
                    {"label": f"difference {label}", "colour_of": label, "legend": False,
                     "x": t, "y": 0.1 * np.exp(-t / 30) + 1e-2, "style": "both",
                     "hollow": True}]  # fmt: skip
    return out


def _jitter():  # report_dynamics.py, glass against jitter
    sigma = np.array([1e-4, 1e-3, 1e-2, 0.1, 0.3, 0.5])
    out = []
    for k in ("cubic", "wendland_c4"):
        for e in ("standard", "corrected"):
            label = f"{k} {e}"
            out += [{"label": label, "style": "line", "x": sigma * 0.3, "y": sigma * 0.05},
                    {"label": f"{label} (glass)", "colour_of": label, "style": "markers",
                     "hollow": True, "legend": False, "x": [0.01, 0.012, 0.011],
                     "y": [5e-4, 6e-4, 5.5e-4]}]  # fmt: skip
    return out


REPORT_FIGURES = {  # name: (series, xlabel, ylabel, keyword arguments), as each report calls
    "s5_coupled": (_coupled, r"$h/\lambda$", r"$L_2$ error",
                   {"title": "σ/Δx = 0.2; Δx/h = 0.9 (h/λ/0.1)^p"}),
    "s6_laplacian": (_laplacian, r"$h/\lambda$",
                     r"$L_2$ error of $\nabla^2 A$ / $(A_0|\mathbf{k}|^2)$",
                     {"title": "σ/Δx = 0.1, 3D, cubic spline"}),
    "stability_roundoff": (_roundoff, r"$h/\lambda$", "residual against the exact lattice value",
                           {}),
    "scenes_standard": (_scenes, "h/λ", "L2 / (A₀|k|)",
                        {"title": "standard, cubic, Δx/h = 0.5"}),
    "scenes_profile": (_profile, "distance from the face / h", "L2 / (A₀|k|)",
                       {"invert_x": False, "log_x": False,
                        "title": "slab, σ/Δx = 0.05, h/λ = 0.0513, cubic"}),
    "variable_h_forms": (_h_forms, "h/λ", "L2 / (A₀|k|)",
                         {"title": "standard, graded a = 0.6, σ/Δx = 0, cubic, h = η × local "
                          "spacing"}),
    "variable_h_gradh": (_gradh, "h/λ", "L2 / (A₀|k|)",
                         {"title": "adaptive h, graded, cubic: without and with ∇h terms"}),
    "dynamics_order": (_order, "t / (h/c)", "zeroth-moment residual (median)",
                       {"log_x": False, "invert_x": False,
                        "title": "random start, seed 0: '+' (lines) and difference (open)"}),
    "dynamics_glass_jitter": (_jitter, "zeroth-moment residual (median)",
                              "L2 discretisation / (A₀|k|)",
                              {"invert_x": False, "title": "h/Δx = 1.2, h/λ = 0.1: jitter "
                               "lines, glasses (open)"}),
}  # fmt: skip


@pytest.mark.parametrize("name", list(REPORT_FIGURES))
def test_each_report_series_figure_is_clean(name, tmp_path):
    # given series shaped like those a report module builds for this figure
    make, xlabel, ylabel, kwargs = REPORT_FIGURES[name]
    # when it is drawn the way that module calls series_figure
    paths = series_figure(make(), tmp_path / name, xlabel, ylabel, formats=FORMATS, **kwargs)
    # then no text overlaps, no legend hides a point, nothing leaves the canvas
    assert _problems(paths) == []
