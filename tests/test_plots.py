"""Figures are checked by reading the saved images and their data, not by trusting the calls."""

import json

import numpy as np
import pytest
from matplotlib import image

from sphstudy.plots import COLOURS, COLUMN_WIDTH_IN, convergence_figure, work_precision_figure
from sphstudy.reduce import load_rows

from .test_reduce import SPEC, _law, write_synthetic


def colour_pixels(png) -> dict:
    """Pixels (within 6/255 per channel) of each line colour in a saved PNG."""
    rgb = np.round(image.imread(png)[..., :3] * 255)
    out = {}
    for colour in COLOURS:
        target = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
        out[colour] = int(np.count_nonzero(np.all(np.abs(rgb - target) <= 6, axis=-1)))
    return out


def lines_drawn(png) -> int:
    """Distinct line colours in the image: each line has one colour, annotations are grey."""
    return sum(count >= 30 for count in colour_pixels(png).values())


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    return load_rows(write_synthetic(tmp_path_factory.mktemp("p") / "s.h5", SPEC, _law))


def test_convergence_figure_draws_one_line_per_group(rows, tmp_path):
    # when the convergence figure is drawn by estimator, one panel per disorder
    paths = convergence_figure(rows, tmp_path, along="h_over_lambda", by=["estimator"],
                               panels="sigma_over_dx")  # fmt: skip
    png, pdf, side = (tmp_path / f"convergence_h_over_lambda.{e}" for e in ("png", "pdf", "json"))
    assert set(paths) == {png, pdf, side}
    # then the image is a non-empty column-width picture with exactly two line colours
    img = image.imread(png)
    assert img.shape[0] > 300 and img.shape[1] <= 1.2 * COLUMN_WIDTH_IN * 250
    assert img[..., :3].std() > 0.05
    assert lines_drawn(png) == 2
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.stat().st_size > 5000
    # and the data beside it has two panels of two lines with the reduced points
    data = json.loads(side.read_text())
    assert [len(p["lines"]) for p in data["panels"]] == [2, 2]
    perfect = data["panels"][0]["lines"][1]
    assert perfect["label"] == "standard" and len(perfect["x"]) == 5
    assert perfect["fit_order"] == pytest.approx(2.0, abs=1e-9)
    assert 2.0 in data["panels"][0]["slope_triangles"]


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


def test_too_many_lines_for_one_figure_is_refused(rows, tmp_path):
    many = [r | {"kernel": f"k{i % 10}"} for i, r in enumerate(rows) if r["sigma_over_dx"] > 0]
    with pytest.raises(ValueError, match="more than a figure can tell apart"):
        convergence_figure(many, tmp_path, by=["kernel", "estimator"])
