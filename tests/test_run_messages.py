"""What `run` and `plan` tell a user (issue 19's rough edges), for real processes: a grid
too large to be meant, an axis that cannot change a result, each group's parameters,
one answer under mpiexec, an ETA from the cost model, a bar on terminals, and what a
stopped run keeps.
"""

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphstudy.campaign.spec import SpecError, parse_spec

MPIEXEC = Path(sys.executable).parent / "mpiexec"
GRID = """
[campaign]
name = "messages"
dim = 2

[grid]
kernel = ["cubic"]
dx_over_h = [0.7]
h_over_lambda = [0.2, 0.1]
sigma_over_dx = [0.0, 0.1]
seed = [0, 1]
estimator = ["standard"]
"""


def _cli(*args, timeout=300, launcher=()):
    return subprocess.run([*launcher, sys.executable, "-m", "sphstudy.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)  # fmt: skip


def test_a_grid_of_a_million_cases_is_refused_at_once_naming_its_axes(tmp_path):
    # given a grid of 10⁶ combinations (an axis too many, most likely)
    seeds = ", ".join(str(i) for i in range(1000))
    spec = tmp_path / "huge.toml"
    spec.write_text(GRID.replace("seed = [0, 1]", f"seed = [{seeds}]").replace(
        'kernel = ["cubic"]', 'kernel = ["cubic", "quintic", "wendland_c2", "wendland_c4", '
        '"wendland_c6"]').replace("h_over_lambda = [0.2, 0.1]", "h_over_lambda = "
                                  + str([0.2 - 0.001 * i for i in range(100)])))  # fmt: skip
    # when it is planned, then it is refused in well under a second of work, with the way on
    start = time.perf_counter()
    with pytest.raises(SpecError) as err:
        parse_spec(spec.read_text())
    assert time.perf_counter() - start < 1.0
    assert "1,000,000 combinations" in str(err.value) and "seed 1000" in str(err.value)
    assert "--max-cases 1000000" in str(err.value)
    proc = _cli("plan", spec)
    assert proc.returncode == 2 and "--max-cases" in proc.stderr
    # and --max-cases lets a grid past the limit through
    small = parse_spec(GRID, max_cases=None)
    with pytest.raises(SpecError, match="over the limit of 4 cases"):
        parse_spec(GRID.replace("seed = [0, 1]", "seed = [0, 1, 2]"), max_cases=4)
    assert len(small.cases) == 8


def test_seeds_at_no_disorder_are_named_as_repeats(tmp_path):
    # given seeds 0, 1 at σ/Δx = 0 (and at 0.1, where they matter)
    spec = tmp_path / "seeds.toml"
    spec.write_text(GRID)
    # when the campaign is planned, then the repeats are counted and the fix is named
    proc = _cli("plan", spec)
    assert proc.returncode == 0, proc.stderr
    warnings = [x for x in proc.stderr.splitlines() if x.startswith("sphstudy: warning:")]
    assert len(warnings) == 1
    assert "seed takes 2 values at sigma_over_dx = 0" in warnings[0]
    assert "2 cases repeat others" in warnings[0] and "[[exclude]]" in warnings[0]
    # and a grid without the repeats is not warned about
    clean = GRID + "\n[[exclude]]\nsigma_over_dx = 0.0\nseed = 1\n"
    assert parse_spec(clean).warnings == ()


@pytest.mark.mpi
def test_plan_shows_each_groups_parameters_and_answers_once_under_mpiexec(tmp_path):
    # given the campaign under a launcher of 2 processes
    spec = tmp_path / "plan.toml"
    spec.write_text(GRID)
    proc = _cli("plan", spec, launcher=(str(MPIEXEC), "-n", "2"))
    # then one table is printed, with the h/λ, σ/Δx and seed of every group
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("campaign messages:") == 1
    assert proc.stderr.count("sphstudy: warning:") == 1
    header = next(x for x in proc.stdout.splitlines() if x.startswith("| group"))
    assert "| h/λ | σ/Δx | seed |" in header
    rows = [x.split("|") for x in proc.stdout.splitlines() if x.startswith("| ") and
            x.split("|")[1].strip().isdigit()]  # fmt: skip
    assert {(r[5].strip(), r[6].strip(), r[7].strip()) for r in rows} == {
        (hl, sigma, seed) for hl in ("0.2", "0.1") for sigma in ("0", "0.1")
        for seed in ("0", "1")}


def test_the_eta_is_the_cost_models_share_of_the_work_left():
    # given a run that has done the largest group: 3/4 of the modelled work in 1 of 4 cases
    from sphstudy.campaign.runner import _Progress

    log = io.StringIO()
    progress = _Progress(log, silent=False, total=4)
    # when its progress is told after 6 s, then the ETA is 2 s (a case count would say 18 s)
    progress.update(1, 6.0, 0.75, 1, 4)
    assert "1/4 cases" in log.getvalue() and "ETA 2.0 s (cost model)" in log.getvalue()


def test_a_terminal_gets_a_bar_and_a_log_gets_lines():
    from sphstudy.campaign.runner import _Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    # given a terminal, when two rounds are told, then it is one tqdm bar, not lines
    screen = Terminal()
    bar = _Progress(screen, silent=False, total=10)
    bar.update(4, 1.0, 0.5, 1, 2)
    bar.update(10, 2.0, 1.0, 2, 2)
    bar.close()
    text = screen.getvalue()
    assert "10/10 cases" in text and "|" in text and "\r" in text
    assert "sphstudy: 4/10 cases" not in text
    # and a log file gets one plain line per round
    log = io.StringIO()
    lines = _Progress(log, silent=False, total=10)
    lines.update(4, 1.0, 0.5, 1, 2)
    assert log.getvalue().startswith("sphstudy: 4/10 cases, group 1/2")


def test_a_run_stopped_before_any_case_finished_says_nothing_is_lost(tmp_path):
    # given a run stopped by SIGTERM while it compiles its kernels (no case finished yet)
    spec = tmp_path / "stop.toml"
    spec.write_text(GRID.replace('kernel = ["cubic"]', 'kernel = ["wendland_c6"]'))
    out = tmp_path / "stop.h5"
    env = os.environ | {"SPHSTUDY_PASS_CACHE": str(tmp_path / "cold")}  # a cold compile
    proc = subprocess.Popen([sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o",
                             str(out)], stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    journal = Path(str(out) + ".journal")
    deadline = time.monotonic() + 120
    while not journal.exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    # then it does not claim finished cases it does not have
    assert proc.returncode == 143
    assert "no case had finished, so nothing is lost" in stderr, stderr
    assert journal.read_bytes().count(b"\n") == 1  # the header alone


@pytest.mark.mpi
def test_each_record_carries_the_runs_start_up_over_its_ranks(tmp_path):
    # given a campaign run on 2 ranks
    from sphstudy.campaign.store import read_cases

    spec = tmp_path / "startup.toml"
    spec.write_text(GRID)
    out = tmp_path / "startup.h5"
    proc = _cli("run", spec, "-o", out, launcher=(str(MPIEXEC), "-n", "2"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    # then every record has the mean and the largest start-up of the run's ranks, which
    # the run's first line also shows
    timings = [rec["timings"] for rec in read_cases(out).values()]
    assert len({(t["startup_mean"], t["startup_max"]) for t in timings}) == 1
    mean, largest = timings[0]["startup_mean"], timings[0]["startup_max"]
    assert 0 < mean <= largest < 300
    assert f"start-up {mean:.1f} s per rank (max {largest:.1f} s)" in proc.stderr


@pytest.mark.slow
def test_warm_only_fills_the_pass_cache_and_writes_no_result(tmp_path):
    # given an empty pass cache
    spec = tmp_path / "warm.toml"
    spec.write_text(GRID)
    cache = tmp_path / "cache"
    env = os.environ | {"SPHSTUDY_PASS_CACHE": str(cache)}
    # when the campaign is only warmed, then its passes are in the cache and nothing else
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "run", str(spec),
                           "--warm-only"], capture_output=True, text=True, timeout=300,
                          env=env, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert str(cache) in proc.stdout
    assert list(cache.glob("*.py")), "no generated pass was written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "warm.toml"]
    # and a run without an output (and without --warm-only) is refused, naming the option
    refused = _cli("run", spec)
    assert refused.returncode == 2 and "-o/--output" in refused.stderr


@pytest.mark.slow
def test_a_large_grid_says_it_is_being_expanded(tmp_path):
    # given a grid of 24,000 combinations (under the limit, but seconds to expand)
    seeds = ", ".join(str(i) for i in range(2000))
    spec = tmp_path / "large.toml"
    spec.write_text(GRID.replace("seed = [0, 1]", f"seed = [{seeds}]").replace(
        "sigma_over_dx = [0.0, 0.1]", "sigma_over_dx = [0.1, 0.2, 0.3]").replace(
        "h_over_lambda = [0.2, 0.1]", "h_over_lambda = [0.2, 0.1, 0.05, 0.04]"))  # fmt: skip
    # when it is planned, then a line says so before the table
    proc = _cli("plan", spec)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "expanding and checking 24,000 combinations" in proc.stderr
    assert "campaign messages: 24000 cases" in proc.stdout
