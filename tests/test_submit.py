"""`sphstudy submit`: Slurm scripts filled from the spec and the plan, without a Slurm.

The same scripts on a real Slurm: tests/test_slurm.py (`make test-slurm`).
"""

import math
import subprocess
import sys
from pathlib import Path

import pytest

from sphstudy.campaign.runner import plan_campaign
from sphstudy.campaign.spec import load_spec
from sphstudy.campaign.submit import (
    STARTUP_S,
    job_estimate,
    plan_jobs,
    render,
    shard_output,
    slurm_time,
    submit_jobs,
)

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "campaigns" / "demo.toml"


def test_shard_files_are_named_after_the_output():
    assert shard_output(Path("/r/demo.h5"), 2, 4) == Path("/r/demo.shard-2-of-4.h5")
    # the same rule as slurm/array.sbatch and slurm/merge.sbatch
    for name in ("array", "merge"):
        text = (ROOT / "slurm" / f"{name}.sbatch").read_text()
        assert '"${SPHSTUDY_OUTPUT%.h5}.shard-${' in text and '-of-${SPHSTUDY_SHARDS}.h5"' in text



def test_slurm_time_rounds_up_to_minutes():
    assert slurm_time(1) == "00:01:00"
    assert slurm_time(60) == "00:01:00"
    assert slurm_time(61) == "00:02:00"
    assert slurm_time(3600) == "01:00:00"
    assert slurm_time(25 * 3600 + 1) == "1-01:01:00"


def test_job_estimate_replays_the_runners_rounds():
    # given four groups (largest box first in each round) on 2 rank groups of 1 rank
    rows = [{"particles": 10, "seconds": 1.0}, {"particles": 40, "seconds": 4.0},
            {"particles": 30, "seconds": 3.0}, {"particles": 20, "seconds": 2.0}]  # fmt: skip
    # then rounds {40, 30} and {20, 10} take 4 + 2 seconds
    assert job_estimate(rows, 2) == pytest.approx(STARTUP_S + 6.0)
    assert job_estimate(rows, 1) == pytest.approx(STARTUP_S + 10.0)
    # and a box of 250k particles takes 3 ranks (the runner's auto rule), 3× faster
    assert job_estimate([{"particles": 250_000, "seconds": 9.0}], 3) == pytest.approx(
        STARTUP_S + 3.0)  # fmt: skip


def _option(script, key):
    return next(ln.split("=", 1)[1] for ln in script.splitlines()
                if ln.startswith(f"#SBATCH --{key}="))  # fmt: skip


def test_single_job_gets_tasks_time_and_memory_from_the_plan(tmp_path):
    # given the demo planned as one job, with a floor low enough not to hide the estimate
    (job,) = plan_jobs(DEMO, tmp_path / "demo.h5", ntasks=2, time_factor=3.0, min_time_min=1,
                       partition="short")  # fmt: skip
    rows = plan_campaign(load_spec(DEMO), 2**40)
    estimate = job_estimate(rows, 2)
    # then the limit is the safety factor times the round-by-round estimate, in minutes
    assert _option(job.script, "time") == slurm_time(3.0 * estimate)
    assert _option(job.script, "ntasks") == "2" and _option(job.script, "partition") == "short"
    worst = max(r["memory_bytes"] for r in rows)
    assert _option(job.script, "mem-per-cpu") == f"{512 + math.ceil(2 * worst / 2**20)}M"
    # and the variables are absolute paths, the launcher expands $SLURM_NTASKS in the job
    assert f"SPHSTUDY_SPEC={DEMO}" in job.script
    assert f"SPHSTUDY_OUTPUT={tmp_path / 'demo.h5'}" in job.script
    assert 'SPHSTUDY_LAUNCH="' in job.script and '-n $SLURM_NTASKS"' in job.script
    assert job.path == tmp_path / "demo.slurm" / "campaign.sbatch"
    assert subprocess.run(["bash", "-n"], input=job.script, text=True).returncode == 0


def test_time_limit_has_a_floor_and_defaults_fill_tasks(tmp_path):
    (job,) = plan_jobs(DEMO, tmp_path / "demo.h5")
    assert _option(job.script, "time") == "00:10:00"  # the demo's estimate is far below
    assert _option(job.script, "ntasks") == "12"  # one rank per geometry group, ≤ 16


def test_array_and_merge_scripts(tmp_path):
    array, merge = plan_jobs(DEMO, tmp_path / "demo.h5", array=3)
    assert _option(array.script, "array") == "0-2" and "SPHSTUDY_SHARDS=3" in array.script
    assert _option(array.script, "ntasks") == "1"  # small boxes: the shards are the parallelism
    assert "SPHSTUDY_SHARDS=3" in merge.script and "SPHSTUDY_LAUNCH" not in merge.script
    assert _option(merge.script, "ntasks") == "1"
    for job in (array, merge):
        assert subprocess.run(["bash", "-n"], input=job.script, text=True).returncode == 0


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"time_factor": 0.5}, "--time-factor must be at least 1"),
    ({"min_time_min": 0}, "--min-time must be at least 1 minute"),
    ({"ntasks": 0}, "--ntasks must be a positive integer"),
    ({"array": 13}, "1 to 12 shards; got 13"),
    ({"launch": 'srun "--mpi=pmi2"'}, "--launch 'srun \"--mpi=pmi2\"' may hold only"),
    ({"memory_budget_gib": 1e-6}, "over the memory budget"),
    ({"templates": "/nonexistent"}, "template /nonexistent/campaign.sbatch not found"),
])  # fmt: skip
def test_bad_submit_input_names_the_option(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        plan_jobs(DEMO, tmp_path / "x.h5", **kwargs)


def test_render_replaces_adds_and_refuses_unknown_variables():
    template = "#!/bin/bash\n#SBATCH --ntasks=4\n#SBATCH --time=01:00:00\nA=${A:-x}\necho\n"
    out = render(template, {"ntasks": 2, "account": "p1"}, {"A": "'y z'"})
    assert out.splitlines() == ["#!/bin/bash", "#SBATCH --ntasks=2", "#SBATCH --time=01:00:00",
                                "#SBATCH --account=p1", "A='y z'", "echo"]  # fmt: skip
    with pytest.raises(ValueError, match="template has no line B="):
        render(template, {}, {"B": "1"})


def test_merge_is_submitted_after_the_array_with_afterok(tmp_path, capsys):
    # given a stand-in sbatch that records its arguments and answers with job ids
    fake = tmp_path / "sbatch"
    calls = tmp_path / "calls"
    fake.write_text(f'#!/bin/bash\necho "$@" >> {calls}\nwc -l < {calls} | tr -d " "\n')
    fake.chmod(0o755)
    jobs = plan_jobs(DEMO, tmp_path / "demo.h5", array=2)
    # when submitted
    ids = submit_jobs(jobs, sbatch=str(fake))
    # then the array went first and the merge waits for all of its tasks to succeed
    lines = calls.read_text().splitlines()
    assert ids == ["1", "2"]
    scripts = tmp_path / "demo.slurm"
    assert lines[0] == f"--parsable {scripts / 'array.sbatch'}"
    assert lines[1] == f"--parsable --dependency=afterok:1 {scripts / 'merge.sbatch'}"
    assert (tmp_path / "demo.slurm" / "array.sbatch").read_text() == jobs[0].script
    assert "submitted array job 1" in capsys.readouterr().out


def test_submit_without_sbatch_says_where_to_run_it(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "submit", str(DEMO), "-o",
                           str(tmp_path / "d.h5"), "--sbatch", "no-such-sbatch"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2
    assert "sphstudy: error: 'no-such-sbatch' not found on PATH" in proc.stderr
    assert "--dry-run" in proc.stderr and not (tmp_path / "d.slurm").exists()


def test_dry_run_prints_the_scripts_and_submits_nothing(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "submit", str(DEMO), "-o",
                           str(tmp_path / "d.h5"), "--array", "2", "--dry-run"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "# sbatch --dependency=afterok:<array job id>" in proc.stdout
    assert proc.stdout.count("#!/bin/bash") == 2 and not (tmp_path / "d.slurm").exists()
