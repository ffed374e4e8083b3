"""Figures are checked by reading the saved images and their data, not by trusting the calls."""

import json

import numpy as np
import pytest
from matplotlib import image

from sphstudy.analysis.plots import (
    COLOURS,
    COLUMN_WIDTH_IN,
    convergence_figure,
    convergence_plot,
    work_precision_figure,
    work_precision_plot,
)
from sphstudy.analysis.reduce import load_rows

from .test_reduce import SPEC, _law, write_synthetic


def colour_pixels(png) -> dict:
    """Pixels (within 6/255 per channel) of each line colour in a saved PNG."""
    rgb = np.round(image.imread(png)[..., :3] * 255)
    out = {}
    for colour in COLOURS:
        target = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
        out[colour] = int(np.count_nonzero(np.all(np.abs(rgb - target) <= 6, axis=-1)))
    return out


def pdf_page(pdf):
    """(pages, MediaBox size in points, line colours stroked) of a matplotlib PDF, read from
    its decompressed content streams: a vector line is ``r g b RG`` then a path."""
    import re
    import zlib

    data = pdf.read_bytes()
    pages = len(re.findall(rb"/Type /Page\b", data))
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]*)\]", data).group(1).split()]
    content = b""
    for stream in re.findall(rb"stream\r?\n(.*?)\r?\nendstream", data, re.S):
        try:
            content += zlib.decompress(stream)
        except zlib.error:  # fonts and images are not content
            pass
    stroked = [np.array([float(c) for c in m]) * 255
               for m in re.findall(rb"([\d.]+) ([\d.]+) ([\d.]+) RG", content)]  # fmt: skip
    colours = {c for c in COLOURS for rgb in stroked
               if np.all(np.abs(rgb - [int(c[i : i + 2], 16) for i in (1, 3, 5)]) <= 1.5)}
    return pages, (box[2] - box[0], box[3] - box[1]), colours


def lines_drawn(png) -> int:
    """Distinct line colours in the image: each line has one colour, annotations are grey."""
    return sum(count >= 30 for count in colour_pixels(png).values())


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    return load_rows(write_synthetic(tmp_path_factory.mktemp("p") / "s.h5", SPEC, _law))


def test_convergence_figure_draws_one_line_per_group(rows, tmp_path):
    # when the convergence figure is drawn by estimator, one panel per disorder
    paths = convergence_figure(rows, tmp_path, along="h_over_lambda", by=["estimator"],
                               panels="sigma_over_dx", slopes=(2,))  # fmt: skip
    png, pdf, side = (tmp_path / f"convergence_h_over_lambda.{e}" for e in ("png", "pdf", "json"))
    assert set(paths) == {png, pdf, side}
    # then the image is a non-empty column-width picture with exactly two line colours
    img = image.imread(png)
    assert img.shape[0] > 300 and img.shape[1] <= 1.2 * COLUMN_WIDTH_IN * 250
    assert img[..., :3].std() > 0.05
    assert lines_drawn(png) == 2
    # and the PDF is the same figure, in vector form: one page of the PNG's size (250 dpi,
    # 72 points an inch; measured within 0.7%) stroking the same two line colours
    assert pdf.read_bytes().startswith(b"%PDF")
    pages, (width_pt, height_pt), colours = pdf_page(pdf)
    assert pages == 1 and colours == {c for c, n in colour_pixels(png).items() if n >= 30}
    assert width_pt * 250 / 72 == pytest.approx(img.shape[1], rel=0.02)
    assert height_pt * 250 / 72 == pytest.approx(img.shape[0], rel=0.02)
    # and the data beside it has two panels of two lines with the reduced points
    data = json.loads(side.read_text())
    assert [len(p["lines"]) for p in data["panels"]] == [2, 2]
    perfect = data["panels"][0]["lines"][1]
    assert perfect["label"] == "standard" and len(perfect["x"]) == 5
    assert perfect["fit_order"] == pytest.approx(2.0, abs=1e-9)
    assert data["panels"][0]["slope_triangles"] == [2]


def test_work_precision_figure_has_both_costs_and_a_front(rows, tmp_path):
    work_precision_figure(rows, tmp_path)
    png = tmp_path / "work_precision.png"
    assert lines_drawn(png) == 2  # cubic × {standard, corrected}
    data = json.loads((tmp_path / "work_precision.json").read_text())
    assert [p["cost"] for p in data["panels"]] == ["core_s_per_lambda", "pairs_per_lambda"]
    for panel in data["panels"]:
        assert len(panel["points"]) == 2 * 5 * 2 and len(panel["fronts"]) == 2
        for front in panel["fronts"]:  # a front falls as cost rises
            assert front["error"] == sorted(front["error"], reverse=True)
            assert front["cost"] == sorted(front["cost"])


def _many_kernels(rows, count=10):
    """The disordered rows copied under ``count`` kernel names, each kernel's errors scaled."""
    out = []
    for j in range(count):
        for r in rows:
            if r["sigma_over_dx"] > 0:
                out.append(r | {"kernel": f"k{j}",
                                "metrics": r["metrics"] | {"l2": r["metrics"]["l2"] * 1.3**j}})
    return out


def test_too_many_lines_for_one_figure_are_split_keeping_each_kernels_lines_together(
        rows, tmp_path):  # fmt: skip
    # given 10 kernels × 2 estimators: 20 lines, more than a figure has colours for
    many = _many_kernels(rows)
    said = []
    # when their convergence figure is drawn
    paths = convergence_figure(many, tmp_path, by=["kernel", "estimator"], formats=("png",),
                               log=said.append)  # fmt: skip
    # then it comes as several figures, each telling its lines apart by colour
    sides = sorted(p for p in paths if p.suffix == ".json")
    pngs = sorted(p for p in paths if p.suffix == ".png")
    assert len(sides) == len(pngs) == 3
    drawn = [[line["label"] for panel in json.loads(side.read_text())["panels"]
              for line in panel["lines"]] for side in sides]  # fmt: skip
    assert all(len(labels) <= len(COLOURS) for labels in drawn)
    assert [lines_drawn(png) for png in pngs] == [len(labels) for labels in drawn]
    # and every line is drawn once, both estimators of a kernel in the same figure
    everything = [label for labels in drawn for label in labels]
    assert len(everything) == len(set(everything)) == 20
    for j in range(10):
        assert sum(f"k{j}, corrected" in labels and f"k{j}, standard" in labels
                   for labels in drawn) == 1  # fmt: skip
    # and one line says how it split
    assert len(said) == 1 and "20 lines" in said[0] and "3 figures" in said[0]
    assert "by kernel" in said[0]


@pytest.mark.slow
def test_too_many_kernels_for_one_work_precision_figure_are_split(rows, tmp_path):
    said = []
    paths = work_precision_figure(_many_kernels(rows), tmp_path, formats=("png",),
                                  log=said.append)  # fmt: skip
    sides = [p for p in paths if p.suffix == ".json"]
    labels = [{pt["label"] for pt in json.loads(side.read_text())["panels"][0]["points"]}
              for side in sides]  # fmt: skip
    assert len(sides) == 3 and all(len(group) <= len(COLOURS) for group in labels)
    assert sorted(x for group in labels for x in group) == sorted(
        f"k{j}, {e}" for j in range(10) for e in ("corrected", "standard"))  # fmt: skip
    assert len(said) == 1 and "3 figures" in said[0] and "by kernel" in said[0]


def _overlap(a, b, tolerance=0.5) -> bool:
    """Whether two window extents share more than a touching edge (pixels)."""
    width = min(a.x1, b.x1) - max(a.x0, b.x0)
    height = min(a.y1, b.y1) - max(a.y0, b.y0)
    return width > tolerance and height > tolerance


def _texts(fig):
    """Every visible, non-empty text of a drawn figure: tick labels in view, axis labels,
    titles, annotations (the slope labels) and the legend's."""
    out = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            for tick in (*axis.get_major_ticks(), *axis.get_minor_ticks()):
                if lo * (1 - 1e-9) <= tick.get_loc() <= hi * (1 + 1e-9):
                    out.append(tick.label1)
            out.append(axis.label)
        out += [ax.title, *ax.texts]
    for legend in fig.legends:
        out += [*legend.get_texts(), legend.get_title()]
    return [t for t in out if t.get_visible() and t.get_text().strip()]


def _check_nothing_hidden(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    # the legend is off every panel, so it can cover no marker and no triangle
    for ax in fig.axes:
        assert not _overlap(box, ax.get_window_extent(renderer))
        for line in ax.lines:
            if line.get_gid() in ("slope-triangle", "computed"):
                assert not _overlap(box, line.get_window_extent(renderer)), line.get_gid()
    # and each slope label sits beside its triangle, not inside it
    for ax in fig.axes:
        triangles = [ln.get_window_extent(renderer) for ln in ax.lines
                     if ln.get_gid() == "slope-triangle"]  # fmt: skip
        for text in ax.texts:
            assert not any(_overlap(text.get_window_extent(renderer), t) for t in triangles)
    # and no two texts run into each other
    texts = _texts(fig)
    extents = [t.get_window_extent(renderer) for t in texts]
    for i in range(len(texts)):
        for j in range(i):
            assert not _overlap(extents[i], extents[j]), (texts[i].get_text(),
                                                          texts[j].get_text())  # fmt: skip
    return texts


@pytest.mark.parametrize("panels", [None, "sigma_over_dx"])
def test_the_legend_covers_no_triangle_or_marker_and_no_labels_overlap(rows, panels):
    import matplotlib.pyplot as plt

    # given a drawn convergence figure with its slope triangles
    fig, data = convergence_plot(rows, along="h_over_lambda", by=["estimator"], panels=panels,
                                 slopes=(2, 1.5))  # fmt: skip
    triangles = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == "slope-triangle"]
    assert len(triangles) == sum(len(p["slope_triangles"]) for p in data["panels"]) >= 2
    # then the legend keeps off them and the markers, and no two texts overlap
    texts = [t.get_text() for t in _check_nothing_hidden(fig)]
    assert {"2", "1.5"} <= set(texts) and "0.1" in texts  # slope labels and h/λ ticks seen
    plt.close(fig)


def test_the_work_precision_legend_covers_no_point(rows):
    import matplotlib.pyplot as plt

    fig, _ = work_precision_plot(rows)
    _check_nothing_hidden(fig)
    plt.close(fig)


@pytest.mark.slow
def test_plot_command_splits_a_figure_with_too_many_lines_and_says_how(tmp_path, capsys):
    from sphstudy.cli import main

    # given a file with 5 kernels × 2 estimators under disorder: 10 lines, 9 colours
    spec = SPEC.replace('kernel = ["cubic"]', 'kernel = ["cubic", "quintic", "wendland_c2", '
                        '"wendland_c4", "poly5"]').replace("sigma_over_dx = [0.0, 0.2]",
                        "sigma_over_dx = [0.2]").replace("seed = [0, 1, 2, 3, 4, 5, 6, 7]",
                        "seed = [0, 1]")  # fmt: skip
    path = write_synthetic(tmp_path / "k.h5", spec, _law)
    # when `sphstudy plot` draws it
    assert main(["plot", str(path), "-o", str(tmp_path / "figs"), "--formats", "png"]) == 0
    out = capsys.readouterr().out.splitlines()
    # then each kind of figure says in one line how it split, and writes every part
    said = [line for line in out if "more than one figure can tell apart" in line]
    assert len(said) == 2 and all("2 figures" in line for line in said)
    written = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert written == ["convergence_h_over_lambda_1.png", "convergence_h_over_lambda_2.png",
                       "work_precision_1.png", "work_precision_2.png"]  # fmt: skip
