"""End to end: `sphstudy run` under mpiexec -n 2, resume, and SIGKILL at several moments."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphstudy.campaign.spec import load_spec
from sphstudy.campaign.store import read_cases

pytestmark = pytest.mark.mpi

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "campaigns" / "demo.toml"
MPIEXEC = Path(sys.executable).parent / "mpiexec"
DEMO_CASES = len(load_spec(DEMO).cases)  # the spec's own expansion is tested in test_spec
DEMO_GROUPS = len({c.geometry_key for c in load_spec(DEMO).cases})


def _cmd(spec, output, n=2):
    return [str(MPIEXEC), "-n", str(n), sys.executable, "-m", "sphstudy.cli", "run", str(spec),
            "-o", str(output)]  # fmt: skip


def _run(spec, output, check=True):
    proc = subprocess.run(_cmd(spec, output), capture_output=True, text=True, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _l2(path):
    return {cid: rec["metrics"]["l2"] for cid, rec in read_cases(path).items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "demo.h5"
    proc = _run(DEMO, out)
    return out, proc


def test_demo_writes_every_case_with_its_parameters(reference):
    out, proc = reference
    cases = read_cases(out)
    assert len(cases) == DEMO_CASES
    for rec in cases.values():
        assert {"kernel", "dx_over_h", "h_over_lambda", "sigma_over_dx", "estimator"} <= set(
            rec["params"])  # fmt: skip
        assert rec["geometry"]["h_over_lambda_requested"] == rec["params"]["h_over_lambda"]
        assert rec["metrics"]["l2"] > 0
        assert list(rec["geometry"]["rank_grid"]) == [1, 1, 1]  # 2 ranks, groups of 1
    import h5py

    with h5py.File(out) as f:
        assert f.attrs["mpi_size"] == 2 and f.attrs["spec_toml"] == DEMO.read_text()
        assert f["table"].shape == (DEMO_CASES,)
    # and the run ends with the reducer's table: blocks by kernel and estimator, fitted orders
    assert "### L2 error along h/λ — kernel = cubic, estimator = standard" in proc.stdout
    assert "least-squares order" in proc.stdout and "±95%" in proc.stdout


def test_rerun_recomputes_nothing(reference, tmp_path):
    out, _ = reference
    copy = tmp_path / "demo.h5"
    copy.write_bytes(out.read_bytes())
    Path(str(copy) + ".journal").write_bytes(Path(str(out) + ".journal").read_bytes())
    proc = _run(DEMO, copy)
    assert f"{DEMO_CASES} already done, 0 to run" in proc.stderr
    assert _l2(copy) == _l2(out)


def _copy(out, tmp_path):
    copy = tmp_path / "demo.h5"
    copy.write_bytes(out.read_bytes())
    Path(str(copy) + ".journal").write_bytes(Path(str(out) + ".journal").read_bytes())
    return copy


def test_other_fixed_settings_are_refused_unless_forced(reference, tmp_path):
    out, _ = reference
    other = tmp_path / "other.toml"
    other.write_text(DEMO.read_text().replace('precision = "float64"', 'precision = "float32"'))
    copy = _copy(out, tmp_path)
    proc = _run(other, copy, check=False)
    assert proc.returncode == 2
    assert "other fixed settings (precision: 'float64' -> 'float32')" in proc.stderr
    assert "--force" in proc.stderr
    assert _l2(copy) == _l2(out)  # nothing lost


def test_journal_from_before_a_setting_existed_still_resumes(reference, tmp_path):
    # given a finished demo whose journal header predates a setting (here: targets)
    out, _ = reference
    copy = _copy(out, tmp_path)
    journal = Path(str(copy) + ".journal")
    lines = journal.read_bytes().splitlines()
    header = json.loads(lines[0])
    del header["header"]["settings"]["targets"]
    journal.write_bytes(b"\n".join([json.dumps(header).encode(), *lines[1:]]) + b"\n")
    # when the same spec is run again, then it resumes (the new setting at its default)
    proc = _run(DEMO, copy)
    assert f"{DEMO_CASES} already done, 0 to run" in proc.stderr
    # and a non-default value of the new setting is still a different campaign
    sampled = tmp_path / "sampled.toml"
    sampled.write_text(DEMO.read_text().replace("[campaign]\n", "[campaign]\ntargets = 100\n", 1))
    proc = _run(sampled, copy, check=False)
    assert proc.returncode == 2 and "(targets: 0 -> 100)" in proc.stderr


def test_extending_the_grid_runs_only_the_new_cases(reference, tmp_path):
    out, _ = reference
    extended = tmp_path / "extended.toml"
    extended.write_text(DEMO.read_text().replace("h_over_lambda = [0.2, 0.1, 0.05]",
                                                 "h_over_lambda = [0.2, 0.1, 0.05, 0.15]"))
    copy = _copy(out, tmp_path)
    proc = _run(extended, copy)
    new = len(load_spec(extended).cases) - DEMO_CASES
    assert new > 0 and f"{DEMO_CASES} already done, {new} to run" in proc.stderr
    l2 = _l2(copy)
    assert len(l2) == DEMO_CASES + new and all(l2[k] == v for k, v in _l2(out).items())


def test_force_recomputes_everything(reference, tmp_path):
    out, _ = reference
    copy = _copy(out, tmp_path)
    proc = subprocess.run(_cmd(DEMO, copy) + ["--force"], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 0 and f"0 already done, {DEMO_CASES} to run" in proc.stderr
    assert _l2(copy) == _l2(out)


# the other two moments of the kill are run by `make test-all` (each is a 2-rank run and rerun)
@pytest.mark.parametrize("moment", ["start", *(pytest.param(m, marks=pytest.mark.slow)
                                               for m in ("journal_opened", "first_round_done"))])
def test_killed_run_resumes_and_loses_nothing(reference, tmp_path, moment):
    # given a run killed with SIGKILL at some moment
    out = tmp_path / "demo.h5"
    journal = Path(str(out) + ".journal")
    proc = subprocess.Popen(_cmd(DEMO, out), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    # the demo's geometry groups have 4 cases each and run on 2 rank groups, 8 cases a
    # round, so 1 line (header) = computing the first round, 9 lines = the first round written
    lines_needed = {"start": 0, "journal_opened": 1, "first_round_done": 9}[moment]
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if moment == "start":
            time.sleep(1.0)
            break
        if journal.exists() and journal.read_bytes().count(b"\n") >= lines_needed:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    # and whatever the journal holds is whole
    if journal.exists():
        for line in journal.read_bytes().splitlines()[:-1]:
            json.loads(line)
    # when it is run again
    _run(DEMO, out)
    # then the file is complete and equals an uninterrupted run
    ref, _ = reference
    assert _l2(out) == pytest.approx(_l2(ref), rel=1e-12)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "sphstudy.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_plan_lists_groups_and_refuses_over_budget():
    proc = _cli("plan", DEMO)
    assert proc.returncode == 0
    assert f"{DEMO_CASES} cases in {DEMO_GROUPS} geometry groups" in proc.stdout
    assert "| group |" in proc.stdout
    proc = _cli("plan", DEMO, "--memory-budget-gib", "0.001")
    assert proc.returncode == 2 and "over the memory budget" in proc.stderr


def test_merge_unions_cases_and_refuses_other_specs(reference, tmp_path):
    out, _ = reference
    # given the first 9 journal lines (header + one round) as one shard and the rest as another
    lines = Path(str(out) + ".journal").read_bytes().splitlines(keepends=True)
    from sphstudy.campaign.spec import load_spec
    from sphstudy.campaign.store import Journal, write_hdf5

    campaign = load_spec(DEMO)
    for name, part in (("a", lines[:9]), ("b", lines[:1] + lines[9:])):
        shard = tmp_path / f"{name}.h5"
        Path(str(shard) + ".journal").write_bytes(b"".join(part))
        write_hdf5(shard, campaign, Journal(shard, campaign.fixed_settings), 2)
    proc = _cli("merge", tmp_path / "a.h5", tmp_path / "b.h5", "-o", tmp_path / "m.h5")
    assert proc.returncode == 0, proc.stderr
    assert _l2(tmp_path / "m.h5") == _l2(out)
    other = tmp_path / "other.toml"
    other.write_text(DEMO.read_text().replace('name = "demo"', 'name = "other"'))
    shard = tmp_path / "c.h5"
    write_hdf5(shard, load_spec(other), Journal(shard, load_spec(other).fixed_settings), 1)
    proc = _cli("merge", tmp_path / "a.h5", shard, "-o", tmp_path / "x.h5")
    assert proc.returncode == 2 and "different campaign specs" in proc.stderr


@pytest.mark.slow
def test_shards_merge_into_the_campaign_and_a_rerun_skips_their_cases(reference, tmp_path):
    from sphstudy.campaign.runner import shard_cases

    # given the demo run as 2 shards, each into its own file
    out = tmp_path / "demo.h5"

    def shard_output(_, i, n):
        return tmp_path / f"shard-{i}-of-{n}.h5"

    logs = []
    for i in range(2):
        cmd = _cmd(DEMO, shard_output(out, i, 2), n=1) + ["--shard", f"{i}/2"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        logs.append(proc)
    # then each holds exactly its shard's cases and says so instead of partial tables
    campaign = load_spec(DEMO)
    for i in range(2):
        want = {c.case_id for c in shard_cases(campaign, i, 2)}
        assert set(_l2(shard_output(out, i, 2))) == want
        assert f"cases of shard {i}/2" in logs[i].stdout and "###" not in logs[i].stdout
    # and merged they equal the run of the whole campaign
    proc = _cli("merge", shard_output(out, 0, 2), shard_output(out, 1, 2), "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert _l2(out) == pytest.approx(_l2(reference[0]), rel=1e-12)
    # when a shard is run again, it computes nothing
    proc = subprocess.run(_cmd(DEMO, shard_output(out, 1, 2), n=1) + ["--shard", "1/2"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    n1 = len(shard_cases(campaign, 1, 2))
    assert proc.returncode == 0 and f"{n1} cases, {n1} already done, 0 to run" in proc.stderr


@pytest.mark.parametrize(("command", "options"), [
    ("run", ["spec", "--output", "--ranks-per-case", "--quiet", "--force",
             "--memory-budget-gib", "--shard"]),
    ("submit", ["spec", "--output", "--array", "--ntasks", "--time-factor", "--min-time",
                "--partition", "--account", "--launch", "--templates", "--dry-run"]),
    ("plan", ["spec", "--memory-budget-gib"]),
    ("merge", ["inputs", "--output"]),
])  # fmt: skip
def test_help_explains_every_option(command, options):
    out = _cli(command, "--help").stdout
    for option in options:
        assert option in out


def test_other_format_version_is_refused(reference, tmp_path):
    import h5py

    from sphstudy.campaign.store import StoreError

    out, _ = reference
    copy = tmp_path / "old.h5"
    copy.write_bytes(out.read_bytes())
    with h5py.File(copy, "a") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(StoreError, match="format version 99; this sphstudy reads versions 1, 2"):
        read_cases(copy)


def test_run_refuses_a_campaign_over_the_memory_budget(tmp_path):
    proc = _cli("run", DEMO, "-o", tmp_path / "x.h5", "--memory-budget-gib", "0.001")
    assert proc.returncode == 2 and "over the memory budget" in proc.stderr
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.slow
def test_demo_reduces_beside_theory_and_draws_its_figures(reference, tmp_path):
    from sphstudy.analysis.reduce import load_rows, reduce

    from .test_plots import lines_drawn

    # given the demo's result file
    out, _ = reference
    red = reduce(load_rows(out))
    lines = [ln for b in red.blocks for ln in b.lines]
    # then every perfect-lattice level matches the exact prediction to round-off
    perfect = [lv for ln in lines if ln.series["sigma_over_dx"] == 0 for lv in ln.levels]
    assert len(perfect) == 12 and all(abs(lv.theory_diff) <= 1e-10 * lv.theory
                                      for lv in perfect)  # fmt: skip
    # and every disordered level averages its 3 seeds with an interval and no theory
    noisy = [lv for ln in lines if ln.series["sigma_over_dx"] > 0 for lv in ln.levels]
    assert all(lv.n_seeds == 3 and lv.ci95 > 0 and lv.theory != lv.theory for lv in noisy)
    # when the figures are drawn as `make demo` draws them
    proc = _cli("plot", out, "--by", "kernel,estimator", "--panels", "sigma_over_dx",
                "-o", tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # then each image shows one colour per kernel × estimator, theory only on the lattice
    assert lines_drawn(tmp_path / "convergence_h_over_lambda.png") == 4
    assert lines_drawn(tmp_path / "work_precision.png") == 4
    data = json.loads((tmp_path / "convergence_h_over_lambda.json").read_text())
    assert [len(p["lines"]) for p in data["panels"]] == [4, 4]
    assert all(len(ln["theory"]) == 3 for ln in data["panels"][0]["lines"])
    assert all(not ln["theory"] for ln in data["panels"][1]["lines"])
    wp = json.loads((tmp_path / "work_precision.json").read_text())
    assert wp["panels"][0]["cost"] == "core_s_per_lambda"  # the demo times each case alone
