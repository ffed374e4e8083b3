"""Results a user can use (issue 19): each kernel's own costs in a fused group, the result
table as a DataFrame, and the Python API for a user's own particle set — pinned to the
perfect-lattice oracle, polynomial reproduction and periodicity, and the README's
examples run as written.
"""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import sphstudy
from sphstudy.campaign.store import read_cases
from sphstudy.core.boxes import size_box
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import lattice_positions
from sphstudy.core.theory import predict, predicted_l2

ROOT = Path(__file__).resolve().parents[1]
SPEC = """
[campaign]
name = "costs"
dim = 2
timing = "{timing}"

[grid]
kernel = {kernels}
dx_over_h = [0.7]
h_over_lambda = [0.1]
sigma_over_dx = [0.1]
estimator = ["standard", "corrected"]
"""


def _run(tmp_path, name, kernels, timing="fused"):
    spec = tmp_path / f"{name}.toml"
    spec.write_text(SPEC.format(kernels=kernels, timing=timing))
    out = tmp_path / f"{name}.h5"
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {(r["params"]["kernel"], r["params"]["estimator"]): r
            for r in read_cases(out).values()}, out  # fmt: skip


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fused"), "fused", '["wendland_c2", "quintic"]')


def test_a_kernel_fused_with_a_wider_one_records_its_own_support_and_pairs(fused, tmp_path):
    # given wendland_c2 (κ = 2) fused with quintic (κ = 3) on one particle set
    records, _ = fused
    # and wendland_c2 alone on the same set (same box: quintic's; same seed)
    alone, _ = _run(tmp_path, "alone", '["wendland_c2", "quintic"]', timing="separate")
    for estimator in ("standard", "corrected"):
        mine = records[("wendland_c2", estimator)]
        wide = records[("quintic", estimator)]
        # then each records its own κ, the box's beside it
        assert mine["geometry"]["kappa"] == 2.0 and wide["geometry"]["kappa"] == 3.0
        assert mine["geometry"]["box_kappa"] == wide["geometry"]["box_kappa"] == 3.0
        # and its own neighbour count, the one its own pass counts
        own = alone[("wendland_c2", estimator)]["neighbours"]
        assert mine["neighbours"] == own
        # and both are the counts of an independent periodic k-d tree on the same particles
        geom = size_box(2, 0.7, 0.1, 3.0)
        assert mine["geometry"]["n_particles"] == geom.n_particles
        positions = lattice_positions(geom, np.arange(geom.n_particles), 0.1, 0)
        tree = cKDTree(positions, boxsize=geom.box_length)
        for rec, kappa in ((mine, 2.0), (wide, 3.0)):
            counts = tree.query_ball_point(positions, kappa * geom.h, return_length=True)
            assert rec["neighbours"]["pairs"] == counts.sum() - geom.n_particles


def test_the_table_loads_as_a_dataframe_of_every_case(fused):
    # given a finished result file
    records, out = fused
    # when it is loaded
    df = sphstudy.load(out)
    # then there is a row per case, strings are str, axes categorical, costs per kernel
    assert len(df) == len(records)
    assert isinstance(df["kernel"].iloc[0], str) and df["kernel"].dtype == "category"
    assert set(df["kernel"]) == {"wendland_c2", "quintic"}
    for row in df.itertuples():
        rec = records[(row.kernel, row.estimator)]
        assert row.l2 == rec["metrics"]["l2"] and row.kappa == rec["geometry"]["kappa"]
        assert row.pairs_per_particle == pytest.approx(
            rec["neighbours"]["pairs"] / rec["geometry"]["n_particles"], rel=1e-15)
    assert df.attrs["completeness"] == {"complete": True, "expected": 4, "done": 4}
    assert df.attrs["units"]["l2"] == "A₀|k|"


def test_reduce_takes_a_selection_of_the_dataframe(fused):
    # given the loaded table, a selection of its rows
    from sphstudy.analysis.reduce import load_rows, reduce

    _, out = fused
    df = sphstudy.load(out)
    chosen = df[df.kernel == "quintic"]
    # when it is reduced, then it is the reduction of exactly those cases of the file
    got = reduce(chosen)
    want = reduce([r for r in load_rows(out) if r["kernel"] == "quintic"])
    assert [b.key for b in got.blocks] == [b.key for b in want.blocks]
    assert [lv.mean for b in got.blocks for line in b.lines for lv in line.levels] == [
        lv.mean for b in want.blocks for line in b.lines for lv in line.levels]


# ------------------------------------------------------------------ the particle-set API
def _lattice(dim, dx_over_h, h_over_lambda, kernel):
    geom = size_box(dim, dx_over_h, h_over_lambda, get_kernel(kernel).kappa)
    positions = lattice_positions(geom, np.arange(geom.n_particles))
    k = np.asarray(geom.wave_vector, float)
    return geom, positions, k


@pytest.mark.parametrize(("estimator", "volume"), [("standard", "nominal"),
                                                   ("corrected", "nominal"),
                                                   ("standard", "summation")])  # fmt: skip
def test_on_a_perfect_lattice_the_api_gives_the_exact_lattice_sum(estimator, volume):
    # given a perfect periodic lattice and a plane wave along it
    geom, positions, k = _lattice(3, 0.6, 0.1, "cubic")
    values = np.sin(positions @ k)
    exact = np.cos(positions @ k)[:, None] * k
    # when its gradient is estimated through the public API
    result = sphstudy.estimate(positions, geom.h, values, box=geom.box_length, kernel="cubic",
                               gradients=(estimator,), volume=volume, exact_gradient=exact)
    # then the L2 error (in units of |k|, A₀ = 1) is the lattice sum's, to round-off
    oracle = predicted_l2(predict(get_kernel("cubic"), geom), estimator, volume)
    assert result.norms[estimator]["l2"] / np.linalg.norm(k) == pytest.approx(oracle, rel=1e-10)


def test_a_rectangular_periodic_box_is_the_cube_repeated():
    # given a periodic cube of jittered particles, and the same set stacked twice along y
    rng = np.random.default_rng(3)
    side, n = 1.0, 14
    grid = np.stack(np.meshgrid(*[np.arange(n) * side / n] * 3, indexing="ij"), -1)
    cube = (grid.reshape(-1, 3) + rng.normal(0, 0.1 * side / n, (n**3, 3))) % side
    stacked = np.concatenate([cube, cube + [0.0, side, 0.0]])
    k = 2 * np.pi * np.array([1.0, 1.0, 0.0])  # periodic on both boxes
    h = np.full(len(cube), 1.2 * side / n) * (1 + 0.05 * np.sin(2 * np.pi * cube[:, 2]))
    # when the gradient is estimated on each (h per particle, repeated with the particles)
    one = sphstudy.estimate(cube, h, np.sin(cube @ k), box=side, gradients=("corrected",))
    two = sphstudy.estimate(stacked, np.concatenate([h, h]), np.sin(stacked @ k),
                            box=[side, 2 * side, side], gradients=("corrected",))  # fmt: skip
    # then both copies in the long box carry the cube's estimates
    g1, g2 = one.gradients["corrected"], two.gradients["corrected"]
    np.testing.assert_allclose(g2[: len(cube)], g1, rtol=0, atol=1e-11)
    np.testing.assert_allclose(g2[len(cube) :], g1, rtol=0, atol=1e-11)
    np.testing.assert_array_equal(two.neighbours[: len(cube)], one.neighbours)


@pytest.mark.parametrize("estimator", ["corrected", "rk1"])
def test_an_open_set_with_an_h_per_particle_reproduces_a_linear_field(estimator):
    # given scattered particles with no box (every axis open) and an h per particle
    rng = np.random.default_rng(5)
    positions = rng.uniform(0, 1, (3000, 2))
    h = rng.uniform(0.04, 0.06, 3000)
    slope = np.array([1.5, -2.0])
    # when a linear field's gradient is estimated, then first-order-consistent forms are exact
    result = sphstudy.estimate(positions, h, positions @ slope + 4.0, gradients=(estimator,),
                               exact_gradient=np.tile(slope, (3000, 1)))  # fmt: skip
    assert result.fallbacks[estimator] == 0
    assert result.norms[estimator]["linf"] < 1e-11


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"h": np.ones(3)}, ["h", "shape"]),
    ({"positions": np.full((10, 2), np.nan)}, ["positions", "non-finite"]),
    ({"box": 0.5}, ["periodic axis", "outside"]),
    ({"box": 1.0, "h": 0.3}, ["support", "half"]),
    ({"gradients": ("nonsense",)}, ["gradients", "nonsense", "corrected"]),
    ({"volumes": -np.ones(10)}, ["volumes", "positive"]),
])  # fmt: skip
def test_bad_input_is_refused_naming_the_argument(kwargs, words):
    base = {"positions": np.linspace(0.05, 0.95, 20).reshape(10, 2), "h": 0.1,
            "values": np.zeros(10)}  # fmt: skip
    args = base | kwargs
    with pytest.raises(ValueError) as err:
        sphstudy.estimate(args.pop("positions"), args.pop("h"), args.pop("values"), **args)
    for word in words:
        assert word in str(err.value)


# ------------------------------------------------------------------ the README's examples
def _readme_examples(heading):
    text = (ROOT / "docs" / "usage.md").read_text()
    section = text[text.index(heading):]
    section = section[: section.index("\n### ", 1)]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_readme_examples_run_as_written(fused, tmp_path, monkeypatch):
    # given the README's two examples, and a result file where the first looks for one
    examples = _readme_examples("### The result table as data, and the Python API")
    assert len(examples) == 2
    _, out = fused
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "demo.h5").write_bytes(out.read_bytes())
    monkeypatch.chdir(tmp_path)
    # when each runs, then it runs, and the API example's numbers are what it shows them as
    scopes = [{}, {}]
    for code, scope in zip(examples, scopes, strict=True):
        exec(compile(code, "docs/usage.md", "exec"), scope)
    assert len(scopes[0]["clean"]) == 4
    result = scopes[1]["result"]
    assert 0 < result.norms["corrected"]["l2_relative"] < result.norms["standard"]["l2_relative"]
    assert result.neighbours.mean() > 10
