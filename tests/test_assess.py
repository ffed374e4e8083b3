"""`sphstudy assess` (issue 39): a snapshot's own particles, plane waves, a page of answers.

The numbers must be a campaign's: on a jittered lattice written as a SWIFT and as a GADGET
snapshot, the assessment's rows are those of the file-scene campaign a user would write by
hand (same particles, same pass, same machine: the same bits) and, at the lattice case's own
wave, those of the lattice scene to round-off; on a glass, the recommendation it prints is
the minimum of the table it prints; bad input stops before any work, naming what is wrong.
"""

import io
import math
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.analysis.reduce import load_rows
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import parse_spec
from sphstudy.cli import main
from sphstudy.core.boxes import size_box
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import lattice_positions
from sphstudy.dynamics.relaxation import GlassRule, load_or_relax
from sphstudy.particles.snapshots import write_sphstudy_snapshot, write_swift_snapshot
from sphstudy.report.assess import plan_assessment, run_assessment

# a jittered lattice whose box is one wavelength of the lattice scene's sizing
DX_OVER_H, N, SIGMA, SEED = 0.7, 16, 0.1, 3
ESTIMATORS = ("standard", "difference", "corrected", "rk1")
METRICS = ("l2", "linf", "l2_smoothing", "l2_discretisation", "zeroth_moment_median",
           "matrix_deviation_median", "nn_distance_p01")  # fmt: skip


def _lattice_case():
    geom = size_box(3, DX_OVER_H, 1.0 / (N * DX_OVER_H), 2.0)
    assert geom.n == N and geom.wavelengths == 1 and geom.box_length == 1.0
    return geom, lattice_positions(geom, np.arange(geom.n_particles), SIGMA, SEED)


def _gadget(path, positions, h, box):
    """GADGET's layout: SmoothingLength is the support radius H = 2h, no kernel recorded."""
    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["BoxSize"] = box
        header.attrs["NumPart_ThisFile"] = [len(positions), 0, 0, 0, 0, 0]
        header.attrs["NumFilesPerSnapshot"] = 1
        header.attrs["MassTable"] = [0.0] * 6
        gas = f.create_group("PartType0")
        gas["Coordinates"] = positions
        gas["SmoothingLength"] = 2.0 * h


def _by_case(rows):
    return {(r["estimator"], r["realised"]["h_over_lambda"]): r for r in rows}


def _condition_tolerance(metrics, name, rtol=1e-11):
    # l2_discretisation = √(l2² − l2_smoothing²): its round-off is l2's magnified by
    # l2 / l2_discretisation (its condition); the other metrics are plain norms and sums
    if name == "l2_discretisation":
        return rtol * metrics["l2"] ** 2 / metrics["l2_discretisation"]
    return rtol * abs(metrics[name])


# 34 s of a fresh make test (it compiles the lattice's, the file scene's and the references'
# passes for four estimators, twice run): in make test-all.  The fast suite keeps the file
# scene against the lattice (tests/test_scenes.py) and assess end to end (the glass, the
# slab and the refusals below).
@pytest.mark.slow
def test_a_swift_and_a_gadget_snapshot_give_the_hand_written_campaign_and_the_lattice(tmp_path):
    # given the lattice scene's particles (σ/Δx = 0.1, seed 3) as a SWIFT and a GADGET file
    geom, positions = _lattice_case()
    h = np.full(geom.n_particles, geom.h)
    write_swift_snapshot(tmp_path / "swift.hdf5", positions, h, box=[1.0] * 3)
    _gadget(tmp_path / "gadget.hdf5", positions, h, 1.0)
    lattice = parse_spec(
        '[campaign]\nname = "lat"\ndim = 3\n[grid]\nkernel = ["cubic"]\n'
        f"dx_over_h = [{DX_OVER_H}]\nh_over_lambda = [{geom.h_over_lambda!r}]\n"
        f'sigma_over_dx = [{SIGMA}]\nseed = [{SEED}]\nestimator = {list(ESTIMATORS)!r}\n'
        .replace("'", '"'))  # fmt: skip
    run_campaign(lattice, tmp_path / "lat.h5", MPI.COMM_SELF, quiet=True)
    lattice_rows = _by_case(load_rows(tmp_path / "lat.h5"))
    assessed = {}
    for fmt in ("swift", "gadget"):
        snapshot = tmp_path / f"{fmt}.hdf5"
        # when it is assessed along x at 1, 2 and 4 wavelengths
        a = plan_assessment(snapshot, directions=[[1, 0, 0]], wavelengths=[1, 2, 4])
        assert a.format == fmt and a.kernel == "cubic"
        run_assessment(a, tmp_path / fmt, MPI.COMM_SELF, log=io.StringIO())
        rows = _by_case(load_rows(tmp_path / fmt / "assess_x.h5"))
        assert sorted({k[1] for k in rows}) == pytest.approx(
            [m * geom.h for m in (1, 2, 4)], rel=1e-15)
        # then its rows are those of the file campaign a user writes by hand, bit for bit
        # (the same particles, pass and machine)
        by_hand = parse_spec(
            f'[campaign]\nname = "hand"\ndim = 3\ndirection = [1, 0, 0]\n[grid]\n'
            f'scene = ["file"]\nkernel = ["cubic"]\nestimator = {list(ESTIMATORS)!r}\n'
            f"h_over_lambda = [{geom.h!r}, {2 * geom.h!r}, {4 * geom.h!r}]\n"
            f'[scene.file]\npath = "{snapshot}"\n'.replace("'", '"'))  # fmt: skip
        run_campaign(by_hand, tmp_path / f"hand_{fmt}.h5", MPI.COMM_SELF, quiet=True)
        hand = _by_case(load_rows(tmp_path / f"hand_{fmt}.h5"))
        assert hand.keys() == rows.keys()
        for key, row in rows.items():
            assert {m: row["metrics"][m] for m in METRICS} == \
                {m: hand[key]["metrics"][m] for m in METRICS}, key  # fmt: skip
        # and, at the lattice case's own wave (one wavelength), the lattice scene's numbers
        for estimator in ESTIMATORS:
            want = lattice_rows[(estimator, geom.h_over_lambda)]["metrics"]
            got = rows[(estimator, geom.h)]["metrics"]
            for m in METRICS:
                assert abs(got[m] - want[m]) <= _condition_tolerance(want, m), (fmt, estimator, m)
        assessed[fmt] = rows
    # and a second snapshot is refused where the first's assessment is, which it keeps
    a = plan_assessment(tmp_path / "gadget.hdf5", directions=[[1, 0, 0]], wavelengths=[1])
    kept = (tmp_path / "swift" / "assess_x.h5").read_bytes()
    with pytest.raises(ValueError, match=r"holds the assessment of .*swift.hdf5, not of"):
        run_assessment(a, tmp_path / "swift", MPI.COMM_SELF, log=io.StringIO())
    assert (tmp_path / "swift" / "assess_x.h5").read_bytes() == kept
    # and the SWIFT file (h = γ h_file / 2) and the GADGET file (h = H / 2) agree to round-off
    for key, row in assessed["swift"].items():
        want = assessed["gadget"][key]["metrics"]
        for m in METRICS:
            assert abs(row["metrics"][m] - want[m]) <= _condition_tolerance(want, m), (key, m)


def _table(text, heading):
    """The Markdown table under ``heading`` as a list of rows of cells."""
    block = text.split(heading, 1)[1]
    lines = [ln for ln in block.splitlines() if ln.startswith("|")]
    start = next(i for i, ln in enumerate(block.splitlines()) if ln.startswith("|"))
    rows = []
    for ln in block.splitlines()[start:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip("|").split("|")])
    assert lines, heading
    return rows[0], rows[2:]


def _number(cell):
    return float(re.match(r"[-+0-9.e]+", cell).group(0))


def _assert_the_recommendation_is_the_printed_minimum(page, target, out):
    """The page's recommendation against the error table it prints (no recomputation)."""
    # each λ/h̃ of the printed error table names, in the recommendation, the estimator
    # with the smallest printed error
    head, errors = _table(page, "## Gradient error against λ/h̃")
    estimators = head[3:]
    assert estimators == ["standard", "corrected"] and len(errors) >= 3
    _, best = _table(page, "Smallest error at each λ/h̃")
    assert [r[0] for r in best] == [r[0] for r in errors]
    for row, pick in zip(errors, best, strict=True):
        values = {e: _number(c) for e, c in zip(estimators, row[3:], strict=True)}
        assert pick[1] == min(values, key=values.get), row
        assert _number(pick[2]) == values[pick[1]]
    # and each estimator's reach is the smallest printed λ/h̃ whose error is at or below the
    # target, up to the last λ/h̃ of the run of such wavelengths that follows it
    ascending = sorted(errors, key=lambda r: float(r[0]))
    for e in estimators:
        line = next(ln for ln in page.splitlines() if ln.startswith(f"- {e}:"))
        ok = [_number(r[3 + estimators.index(e)]) <= target for r in ascending]
        if not any(ok):
            assert "at no sampled wavelength" in line
            continue
        first = ok.index(True)
        last = first
        while last + 1 < len(ok) and ok[last + 1]:
            last += 1
        assert (f"λ/h̃ = {ascending[first][0]} (at or below it up to {ascending[last][0]})"
                in line), line
    # and every table of the page is well formed: each row has its heading's cells (a '|'
    # inside a cell would split it)
    blocks, block = [], []
    for line in page.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line.count("|"))
        elif block:
            blocks.append(block)
            block = []
    assert len(blocks) >= 4 and all(len(set(b)) == 1 for b in blocks), blocks
    # and both figures are written
    assert (out / "error_vs_wavelength.png").stat().st_size > 10_000
    assert (out / "statistics.png").stat().st_size > 10_000


@pytest.mark.slow  # 45 s from an empty cache: the 2D glass and its passes; the fast
# suite checks the same recommendation on the free-surface slab's page
def test_on_a_glass_the_recommendation_is_the_smallest_error_of_the_printed_table(tmp_path):
    # given a 2D glass (24² particles relaxed for 50 steps) as a sphstudy snapshot
    rule = GlassRule(max_steps=50, check_every=10)
    rows, gids, _ = load_or_relax(MPI.COMM_SELF, 2, get_kernel("cubic"), 24, DX_OVER_H, 0,
                                  rule, tmp_path / "glass")  # fmt: skip
    dx = 1.0 / 24
    positions = np.mod(rows[np.argsort(gids)] * dx, 1.0)
    write_sphstudy_snapshot(tmp_path / "glass.h5", positions, np.full(24 * 24, dx / DX_OVER_H),
                            box=1.0)  # fmt: skip
    # when it is assessed (the sweep along x, y and the diagonal) with a target error
    target = 0.05
    a = plan_assessment(tmp_path / "glass.h5", estimators=("standard", "corrected"),
                        target_error=target)  # fmt: skip
    run_assessment(a, tmp_path / "out", MPI.COMM_SELF, log=io.StringIO())
    page = (tmp_path / "out" / "REPORT.md").read_text()
    # then the recommendation is the minimum of the table it prints
    _assert_the_recommendation_is_the_printed_minimum(page, target, tmp_path / "out")



@pytest.mark.parametrize(("args", "says"), [
    (["{missing}"], "does not exist"),
    (["{small}"], "too small for the support"),
    (["{lattice}", "--shortest", "30"], "the sweep needs 3"),
    (["{lattice}", "--estimators", "standard,sideways"], "unknown ['sideways']; allowed"),
    (["{lattice}", "--kernel", "quartic"], "not a sphstudy kernel; allowed"),
    (["{lattice}", "--directions", "1,0"], "must have 3 integers"),
    (["{lattice}", "--wavelengths", "0,2"], "whole numbers ≥ 1"),
    (["{lattice}", "--target-error", "0"], "--target-error must be a positive number"),
    (["{lattice}", "--example"], "not both"),
])  # fmt: skip
def test_bad_input_is_refused_before_any_work_naming_it(tmp_path, capsys, args, says):
    # given a good snapshot, one whose h is too large for its box, and a missing file
    geom, positions = _lattice_case()
    write_sphstudy_snapshot(tmp_path / "lattice.h5", positions, np.full(len(positions), geom.h),
                            box=1.0)  # fmt: skip
    write_sphstudy_snapshot(tmp_path / "small.h5", positions, np.full(len(positions), 0.3),
                            box=1.0)  # fmt: skip
    names = {k: str(tmp_path / f"{k}.h5") for k in ("lattice", "small", "missing")}
    out = tmp_path / "out"
    # when assess is asked
    code = main(["assess", *[a.format(**names) for a in args], "-o", str(out)])
    # then it stops with status 2 and one line naming the problem, and wrote no result
    err = capsys.readouterr().err
    assert code == 2 and says in err and err.count("\n") == 1, err
    assert not list(out.glob("*.h5")) if out.exists() else True


@pytest.mark.slow
@pytest.mark.mpi
def test_the_example_runs_on_two_ranks_and_writes_the_page_and_its_figures(tmp_path):
    # given nothing but the package, when the example is assessed on two ranks
    cmd = [str(Path(sys.executable).parent / "mpiexec"), "-n", "2", sys.executable, "-m",
           "sphstudy.cli", "assess", "--example", "-o", str(tmp_path / "ex")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # then the page, its figures and the five campaigns' results are there
    page = (tmp_path / "ex" / "REPORT.md").read_text()
    for name in ("error_vs_wavelength.png", "statistics.png", "example_swift.hdf5",
                 *(f"assess_{d}.h5" for d in ("x", "y", "z", "xyz", "lattices"))):
        assert (tmp_path / "ex" / name).exists(), name
    assert "## Recommendation" in page and "2 MPI rank(s)" in page
    # and the snapshot sits, by its disorder, next to the lattice jittered as it was (0.1)
    sigma = float(re.search(r"σ/Δx ≈ ([0-9.]*[0-9])", page).group(1))
    assert math.isclose(sigma, 0.1, rel_tol=0.15)
    # and a rerun resumes every case instead of computing it again
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and (tmp_path / "ex" / "REPORT.md").read_text() == page


def test_with_an_open_axis_the_page_gives_the_interior_and_the_surface_apart(tmp_path):
    # given a free-surface slab written as a snapshot (open along z)
    from tests.test_scenes import _slab_snapshot

    _slab_snapshot(tmp_path / "slab.h5")
    # when it is assessed with z open, along x and y (the default directions are the
    # periodic axes and their diagonal)
    a = plan_assessment(tmp_path / "slab.h5", estimators=("standard", "corrected"),
                        open_axes=[2], shortest=1.8)  # fmt: skip
    assert list(a.directions.values()) == [[1, 0, 0], [0, 1, 0], [1, 1, 0]]
    run_assessment(a, tmp_path / "out", MPI.COMM_SELF, log=io.StringIO())
    page = (tmp_path / "out" / "REPORT.md").read_text()
    rows = [r for d in ("x", "y", "xy") for r in load_rows(tmp_path / "out" /
                                                                   f"assess_{d}.h5")]
    # then each λ/h̃ row of the regions table is the RMS over the directions realising it
    # of the cases' own interior / surface errors
    head, table = _table(page, "Open along axes [2]")
    assert head == ["λ/h̃", "standard", "corrected"] and len(table) >= 3
    for line in table:
        lam = float(line[0])
        for e, cell in zip(head[1:], line[1:], strict=True):
            cases = [r for r in rows if r["estimator"] == e and
                     math.isclose(1 / r["realised"]["h_over_lambda"], lam, rel_tol=1e-3)]
            assert len(cases) in (1, 2)
            for region, shown in zip(("interior", "surface"), cell.split(" / "), strict=True):
                want = math.sqrt(sum(r["metrics"][f"l2_{region}"] ** 2 for r in cases)
                                 / len(cases))  # fmt: skip
                assert f"{want:.2e}" == shown, (lam, e, region)
    # and a wave across the open axis is refused before any work
    with pytest.raises(ValueError, match=r"must be 0 along the open axes \[2\]"):
        plan_assessment(tmp_path / "slab.h5", open_axes=[2], directions=[[0, 0, 1]])
    # and its recommendation is the minimum of the error table it prints
    _assert_the_recommendation_is_the_printed_minimum(page, a.target_error,
                                                      tmp_path / "out")


def test_the_equivalent_jitter_follows_each_statistic_as_it_grows_with_sigma():
    from sphstudy.report.assess import equivalent_sigma

    # given references whose statistic grows ∝ σ from a round-off zero, then as σ^0.9
    def refs(own):
        rows = [{"zeroth_moment_median": own, "sigma_over_dx": None}]
        for sigma, value in ((0.0, 1e-16), (0.02, 0.02), (0.05, 0.02 * 2.5**0.9)):
            rows.append({"zeroth_moment_median": value, "sigma_over_dx": sigma})
        return rows

    # then a set below the first jitter is placed in proportion (not at the bracket's end),
    # one between two jitters on their power law, one beyond them nowhere
    assert equivalent_sigma(refs(0.002)) == pytest.approx(0.002, rel=1e-12)
    assert equivalent_sigma(refs(0.02 * 1.5**0.9)) == pytest.approx(0.03, rel=1e-12)
    assert equivalent_sigma(refs(1.0)) is None


def test_a_directory_holding_another_snapshots_assessment_is_refused_and_kept(tmp_path):
    # given a directory that holds the assessment of another snapshot, and a snapshot
    out = tmp_path / "out"
    out.mkdir()
    (out / "snapshot.json").write_text('{"path": "/elsewhere/other.hdf5", "sha256": "0"}\n')
    (out / "assess_x.h5").write_bytes(b"its results")
    geom, positions = _lattice_case()
    write_sphstudy_snapshot(tmp_path / "mine.h5", positions, np.full(len(positions), geom.h),
                            box=1.0)  # fmt: skip
    a = plan_assessment(tmp_path / "mine.h5", directions=[[1, 0, 0]], wavelengths=[1])
    # when this snapshot is assessed there
    with pytest.raises(ValueError, match=r"holds the assessment of /elsewhere/other.hdf5, not"):
        run_assessment(a, out, MPI.COMM_SELF, log=io.StringIO())
    # then nothing there was touched
    assert (out / "assess_x.h5").read_bytes() == b"its results"
    assert sorted(p.name for p in out.iterdir()) == ["assess_x.h5", "snapshot.json"]
