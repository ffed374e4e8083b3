"""Adding a metric is its function and its schema entry, nothing else: shown end to end with a
dummy metric that is registered, computed by every case, stored, reduced, tabled and plotted.

The dummy is the crest factor of the error, L∞/L2 = max_a |e_a| / √(Σ V|e|²/Σ V): a
function of the reduced sums the shipped norms already use, so its independent truth is
the ratio of the stored ``linf`` and ``l2`` (both divide by the same A₀|k|), equal to it
to a few ulps (each side is rounded about three times).
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

import sphstudy
from sphstudy.analysis.plots import metric_label
from sphstudy.analysis.reduce import load_rows, reduce
from sphstudy.analysis.tables import render_reduction
from sphstudy.campaign import schema
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import parse_spec
from sphstudy.campaign.store import load, read_cases
from sphstudy.core import metrics

SPEC = """
[campaign]
name = "extending"
dim = 1
[grid]
kernel = ["cubic"]
dx_over_h = [0.5]
h_over_lambda = [0.05, 0.1, 0.2]
sigma_over_dx = [0.1]
estimator = ["standard", "corrected"]
"""
ULPS = 8 * np.finfo(float).eps


def crest_factor(sums, scale):
    return sums["max_error"] / np.sqrt(sums["sq_error"] / sums["volume"])


@pytest.fixture
def dummy_metric(monkeypatch):
    monkeypatch.setitem(metrics.NORMS, "crest_factor", crest_factor)
    schema.register(schema.Quantity(
        "crest_factor", "f8", "1", "largest error over its L2 norm", text="crest factor",
        tex=r"$L_\infty/L_2$", plot=r"$L_\infty/L_2$ of the error", metric=True,
        source="metrics"))  # fmt: skip
    yield "crest_factor"
    schema.unregister("crest_factor")


def test_a_metric_registered_by_its_function_and_schema_entry_reaches_every_reader(
        dummy_metric, tmp_path):  # fmt: skip
    # given a dummy norm and its schema entry, when a campaign runs and writes its file
    out = tmp_path / "extending.h5"
    run_campaign(parse_spec(SPEC), out, MPI.COMM_WORLD, quiet=True)
    # then every case's record holds it, equal to linf / l2 to round-off
    records = read_cases(out)
    assert len(records) == 6
    for rec in records.values():
        m = rec["metrics"]
        assert m["crest_factor"] == pytest.approx(m["linf"] / m["l2"], rel=ULPS)
        assert m["crest_factor"] >= 1.0  # max |e| ≥ its volume-weighted RMS
    # and /table has its column with its unit, read back by sphstudy.load
    frame = load(out)
    assert frame.attrs["units"]["crest_factor"] == "1"
    by_id = {case_id: rec["metrics"]["crest_factor"] for case_id, rec in records.items()}
    assert all(frame["crest_factor"][i] == by_id[frame["case_id"][i]] for i in frame.index)
    # and the reducer takes it as a metric: each level's mean is the mean of its cases
    red = reduce(load_rows(out), along="h_over_lambda", metric="crest_factor")
    for block in red.blocks:
        for line in block.lines:
            for level in line.levels:
                mine = [r for r in records.values()
                        if r["params"]["estimator"] == block.key["estimator"]
                        and math.isclose(r["geometry"]["h_over_lambda"], level.x)]
                assert level.mean == pytest.approx(
                    np.mean([r["metrics"]["crest_factor"] for r in mine]), rel=ULPS)
    # and the tables and figures label it from its schema entry
    assert "crest factor error along h/λ" in render_reduction(red, "md")
    assert r"$L_\infty/L_2$" in render_reduction(red, "tex")
    assert metric_label("crest_factor") == r"$L_\infty/L_2$ of the error"


def test_a_registered_norm_reaches_the_python_api(dummy_metric, rng):
    # given a jittered periodic 3D set and a plane wave with its exact gradient
    n, box = 8, 1.0
    grid = (np.indices((n, n, n)).reshape(3, -1).T + 0.5) * (box / n)
    positions = (grid + 0.05 * (box / n) * rng.standard_normal(grid.shape)) % box
    k = 2 * np.pi * np.array([1.0, 0.0, 0.0])
    values = np.sin(positions @ k)
    exact = np.cos(positions @ k)[:, None] * k
    # when sphstudy.estimate evaluates it
    out = sphstudy.estimate(positions, np.full(n**3, 1.5 * box / n), values, box=box,
                            exact_gradient=exact)  # fmt: skip
    # then every gradient's norms hold the dummy, equal to linf / l2 to round-off
    assert set(out.norms) == {"standard", "corrected"}
    for norms in out.norms.values():
        assert norms["crest_factor"] == pytest.approx(norms["linf"] / norms["l2"], rel=ULPS)
        assert "l2_smoothing" not in norms  # the split needs a lattice's Ŵ(kh)


def test_a_shipped_quantity_cannot_be_declared_twice_or_removed():
    # given the shipped schema, then a second l2 is refused, and so is removing it
    with pytest.raises(ValueError, match="already declared"):
        schema.register(schema.Quantity("l2", "f8"))
    with pytest.raises(ValueError, match="shipped"):
        schema.unregister("l2")
