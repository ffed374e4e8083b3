"""The slurm/ batch scripts and `sphstudy submit` against a real single-node Slurm.

Each job's result file is compared case by case with a direct `mpiexec -n 2` run of
the same spec.  Run by `make test-slurm` (and `.ci/run`); on a machine where Slurm
cannot be installed (no root, no apt-get) the tests are skipped with the reason,
except under CI, where that is a failure.
"""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sphstudy.campaign.runner import shard_cases
from sphstudy.campaign.spec import load_spec
from sphstudy.campaign.store import read_cases
from sphstudy.campaign.submit import shard_output

from .slurm_cluster import SlurmCluster, install_reason

pytestmark = pytest.mark.slurm

SPEC = Path(__file__).resolve().parent / "campaigns" / "slurm.toml"
LONG_SPEC = SPEC.with_name("slurm-timeout.toml")  # 320 cases, ~45 s on one core
MPIEXEC = Path(sys.executable).parent / "mpiexec"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    reason = install_reason()
    if reason:
        if os.environ.get("CI"):
            pytest.fail(f"the CI machine must run the Slurm tests: {reason}")
        pytest.skip(reason)
    cluster = SlurmCluster(tmp_path_factory.mktemp("slurm"))
    cluster.start()
    yield cluster
    cluster.stop()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("direct") / "direct.h5"
    proc = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-m", "sphstudy.cli",
                           "run", str(SPEC), "-o", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.fixture
def long_reference(tmp_path):
    """The direct run of LONG_SPEC, started beside the test's jobs: call it for its path."""
    out = tmp_path / "direct-long.h5"
    cmd = [str(MPIEXEC), "-n", "2", sys.executable, "-m", "sphstudy.cli", "run", str(LONG_SPEC),
           "-o", str(out), "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def finished():
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        return out

    yield finished
    if proc.poll() is None:  # the test failed before it needed the reference
        proc.kill()
        proc.communicate()


def _submit(cluster, output, *options, spec=SPEC) -> dict:
    """`sphstudy submit` against the test cluster; the job ids it printed, by kind."""
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "submit", str(spec),
                           "-o", str(output), *options],
                          capture_output=True, text=True, env=cluster.env, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return dict(re.findall(r"^submitted (\w+) job (\d+)", proc.stdout, re.M))


def _log(output, name) -> str:
    return (Path(str(output)[:-3] + ".slurm") / name).read_text()


def _plain(section) -> dict:
    return {k: np.asarray(v).tolist() for k, v in section.items()}


def assert_same_cases(path, reference):
    """Every case of the direct run, with equal parameters and metrics (to round-off)."""
    got, want = read_cases(path), read_cases(reference)
    assert sorted(got) == sorted(want)
    for case_id, rec in want.items():
        assert _plain(got[case_id]["params"]) == _plain(rec["params"]), case_id
        for key, value in rec["metrics"].items():
            assert got[case_id]["metrics"][key] == pytest.approx(value, rel=1e-12, nan_ok=True), (
                case_id, key)  # fmt: skip


def _journal_records(output) -> list:
    """Case records of a journal, read without touching it (a torn last line is left out)."""
    journal = Path(str(output) + ".journal")
    records = []
    for line in journal.read_bytes().splitlines(keepends=True) if journal.exists() else []:
        if not line.endswith(b"\n"):
            break
        record = json.loads(line)
        if "header" not in record:
            records.append(record)
    return records


def test_campaign_job_under_mpiexec_equals_the_direct_run(cluster, reference, tmp_path):
    # given the campaign submitted as one 2-task job, launched with the wheel's mpiexec
    out = tmp_path / "campaign.h5"
    ids = _submit(cluster, out, "--ntasks", "2")
    # when it has run
    (job,) = cluster.wait(ids["campaign"])
    # then it succeeded on 2 connected ranks and every case equals the direct run
    assert job["JobState"] == "COMPLETED", _log(out, f"campaign-{ids['campaign']}.out")
    assert "to run in 18 geometry groups on 2 ranks" in _log(out, f"campaign-{ids['campaign']}.out")
    assert_same_cases(out, reference)


def test_campaign_job_under_srun_pmi2_equals_the_direct_run(cluster, reference, tmp_path):
    out = tmp_path / "campaign.h5"
    ids = _submit(cluster, out, "--ntasks", "2", "--launch", "srun --mpi=pmi2")
    (job,) = cluster.wait(ids["campaign"])
    log = _log(out, f"campaign-{ids['campaign']}.out")
    assert job["JobState"] == "COMPLETED", log
    assert "on 2 ranks" in log
    assert_same_cases(out, reference)


def test_srun_mpi_none_is_refused_before_any_work(cluster, tmp_path):
    # given a submit whose launcher would start 2 unconnected one-rank programs
    out = tmp_path / "campaign.h5"
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "submit", str(SPEC), "-o",
                           str(out), "--ntasks", "2", "--launch", "srun --mpi=none"],
                          capture_output=True, text=True, env=cluster.env, timeout=120)  # fmt: skip
    # then submit refuses it in one line naming the launchers that connect ranks, and
    # neither submits nor writes anything (issue 33: its --help always said never)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--launch 'srun --mpi=none'" in proc.stderr and "srun --mpi=pmi2" in proc.stderr
    assert not out.exists() and not Path(str(out)[:-3] + ".slurm").exists()
    # and a batch script written by hand with that launcher still fails on every task at
    # run time, with the reason, before any work
    script = tmp_path / "none.sbatch"
    script.write_text(f"#!/bin/bash\n#SBATCH --ntasks=2\n#SBATCH --chdir={tmp_path}\n"
                      f"#SBATCH --output={tmp_path}/none.out\n"
                      f"srun --mpi=none {sys.executable} -m sphstudy.cli run {SPEC} -o {out} "
                      "--quiet\n")  # fmt: skip
    job_id = cluster.run("sbatch", "--parsable", str(script)).stdout.strip().split(";")[0]
    (job,) = cluster.wait(job_id)
    log = (tmp_path / "none.out").read_text()
    assert job["JobState"] == "FAILED" and job["ExitCode"] != "0:0", log
    assert log.count("sphstudy: error: Slurm started this process as one of 2 tasks") == 2, log
    assert "MPI sees a world of 1 rank" in log and "srun --mpi=pmi2" in log
    assert not out.exists() and not Path(str(out) + ".journal").exists()


def test_array_and_dependent_merge_equal_the_direct_run(cluster, reference, tmp_path):
    # given the campaign as an array of 2 one-task shards and a merge job (afterok)
    out = tmp_path / "array.h5"
    ids = _submit(cluster, out, "--array", "2", "--ntasks", "1")
    # when both have run
    shards = cluster.wait(ids["array"])
    (merge,) = cluster.wait(ids["merge"])
    # then each shard wrote its own share, the merge started after both ended,
    assert sorted(j["ArrayTaskId"] for j in shards) == ["0", "1"]
    assert all(j["JobState"] == "COMPLETED" for j in shards)
    assert merge["JobState"] == "COMPLETED", _log(out, f"merge-{ids['merge']}.out")
    assert merge["StartTime"] >= max(j["EndTime"] for j in shards)  # ISO times sort as text
    campaign = load_spec(SPEC)
    for i in range(2):
        want = {c.case_id for c in shard_cases(campaign, i, 2)}
        assert set(read_cases(shard_output(out, i, 2))) == want
    # and the merged file equals the direct run case by case
    assert_same_cases(out, reference)
    assert "merged 2 files, 72 cases" in _log(out, f"merge-{ids['merge']}.out")


def test_cancelled_shard_resumes_on_resubmission_without_losing_a_case(cluster, reference,
                                                                       tmp_path):  # fmt: skip
    # given an array whose shard 0 is cancelled (SIGTERM, then SIGKILL: what a time-out
    # does) after its first finished group
    out = tmp_path / "array.h5"
    ids = _submit(cluster, out, "--array", "2", "--ntasks", "1")
    shard0 = shard_output(out, 0, 2)
    journal = Path(str(shard0) + ".journal")
    deadline = time.time() + 120
    while not (journal.exists() and journal.read_bytes().count(b"\n") >= 2):
        assert time.time() < deadline, "shard 0 finished no case in 120 s"
        time.sleep(0.02)
    cluster.run("scancel", f"{ids['array']}_0")
    shards = {j["ArrayTaskId"]: j for j in cluster.wait(ids["array"])}
    assert shards["0"]["JobState"] == "CANCELLED", "shard 0 finished before it was cancelled"
    assert shards["1"]["JobState"] == "COMPLETED"
    # then the merge never runs (its afterok cannot be met) and writes nothing
    deadline = time.time() + 60
    while cluster.jobs(ids["merge"])[0]["Reason"] != "DependencyNeverSatisfied":
        assert time.time() < deadline, cluster.jobs(ids["merge"])
        time.sleep(0.2)
    assert cluster.jobs(ids["merge"])[0]["JobState"] == "PENDING" and not out.exists()
    cluster.run("scancel", ids["merge"])  # as slurm/README.md says: the stale merge goes
    finished = _journal_records(shard0)
    mine = len(shard_cases(load_spec(SPEC), 0, 2))
    assert 0 < len(finished) < mine
    kept = b"".join(journal.read_bytes().splitlines(keepends=True)[: 1 + len(finished)])
    # when the same submission is made again
    again = _submit(cluster, out, "--array", "2", "--ntasks", "1")
    shards = cluster.wait(again["array"])
    (merge,) = cluster.wait(again["merge"])
    assert all(j["JobState"] == "COMPLETED" for j in shards) and merge["JobState"] == "COMPLETED"
    # then shard 0 ran only its missing cases, shard 1 nothing,
    log0 = _log(out, f"shard-{again['array']}_0.out")
    assert f"{mine} cases, {len(finished)} already done, {mine - len(finished)} to run" in log0
    assert f"{72 - mine} cases, {72 - mine} already done, 0 to run" in _log(
        out, f"shard-{again['array']}_1.out")  # fmt: skip
    # the finished cases are kept as they were (journal prefix unchanged, no case twice),
    after = journal.read_bytes()
    assert after.startswith(kept)
    ids_after = [r["case_id"] for r in _journal_records(shard0)]
    assert len(ids_after) == len(set(ids_after)) == mine
    # and the merge equals the direct run
    assert_same_cases(out, reference)


SIGTERM_NOTE = re.compile(r"sphstudy: stopped by SIGTERM; the \d+ cases finished before are "
                          r"kept in \S+\.journal — rerun the same command to resume")


def test_timed_out_shard_resumes_on_resubmission_without_losing_a_case(cluster, long_reference,
                                                                        tmp_path):  # fmt: skip
    # given a one-shard array (one core; the direct run has the other) of a 45 s campaign
    # whose time limit is cut to 0 (end time: now) once it has journalled its first
    # finished group, so that slurmctld's next limit check (every 30 s) times it out the
    # way a real limit does: SIGTERM, KillWait (2 s), SIGKILL
    out = tmp_path / "long.h5"
    ids = _submit(cluster, out, "--array", "1", "--ntasks", "1", spec=LONG_SPEC)
    shard = shard_output(out, 0, 1)
    mine = len(load_spec(LONG_SPEC).cases)
    deadline = time.time() + 120
    while not _journal_records(shard):
        assert time.time() < deadline, "the shard finished no case in 120 s"
        time.sleep(0.05)
    cluster.run("scontrol", "update", f"JobId={ids['array']}_0", "TimeLimit=0")
    # when the limit check has ended it
    (job,) = cluster.wait(ids["array"], timeout=90)
    log = _log(out, f"shard-{ids['array']}_0.out")
    # then it ended as a time-out, before its last case, and sphstudy said how to resume
    assert job["JobState"] == "TIMEOUT" and job["Reason"] == "TimeLimit", (
        f"not timed out (a COMPLETED shard outran the 30 s check: lengthen {LONG_SPEC.name})",
        job, log)  # fmt: skip
    assert "CANCELLED AT" in log and "DUE TO TIME LIMIT" in log, log
    assert SIGTERM_NOTE.search(log), log
    finished = _journal_records(shard)
    assert 0 < len(finished) < mine, "the shard finished before its time limit"
    journal = Path(str(shard) + ".journal")
    kept = b"".join(journal.read_bytes().splitlines(keepends=True)[: 1 + len(finished)])
    # and the merge never runs (its afterok cannot be met); the stale merge goes
    deadline = time.time() + 60
    while cluster.jobs(ids["merge"])[0]["Reason"] != "DependencyNeverSatisfied":
        assert time.time() < deadline, cluster.jobs(ids["merge"])
        time.sleep(0.2)
    assert not out.exists()
    cluster.run("scancel", ids["merge"])
    # when the same submission is made again
    again = _submit(cluster, out, "--array", "1", "--ntasks", "1", spec=LONG_SPEC)
    (job,) = cluster.wait(again["array"])
    (merge,) = cluster.wait(again["merge"])
    log = _log(out, f"shard-{again['array']}_0.out")
    assert job["JobState"] == "COMPLETED" and merge["JobState"] == "COMPLETED", log
    # then the shard ran only its missing cases, the finished ones kept as they were
    assert f"{mine} cases, {len(finished)} already done, {mine - len(finished)} to run" in log
    assert journal.read_bytes().startswith(kept)
    ids_after = [r["case_id"] for r in _journal_records(shard)]
    assert len(ids_after) == len(set(ids_after)) == mine
    # and the merge equals the direct run case by case
    assert f"merged 1 files, {mine} cases" in _log(out, f"merge-{again['merge']}.out")
    assert_same_cases(out, long_reference())
