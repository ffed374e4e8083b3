"""Figures checked as pictures: the checker (:func:`sphstudy.plots.layout_problems`) must
report overlapping texts, a legend over data marks and text off the canvas when they are
there, and stay quiet on a clean figure; ``_save`` warns of each and writes the figure."""

import json

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sphstudy import plots  # noqa: E402
from sphstudy.plots import layout_problems  # noqa: E402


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
