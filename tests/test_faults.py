"""Faults, for real: a read-only or full output directory, a killed rank, an aborted job,
a truncated result file.  Each gives one clear message, and a rerun loses no finished case.

The directory faults use real file systems: a tmpfs mounted read-only, and a tmpfs
too small for the campaign (remounted larger to recover).  Mounting needs root, as on
the project's CI machine; elsewhere those two tests are skipped and say why.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sphstudy.campaign.store import read_cases

pytestmark = pytest.mark.mpi

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "campaigns" / "demo.toml"
MPIEXEC = Path(sys.executable).parent / "mpiexec"


def _cmd(output, spec=DEMO):
    return [str(MPIEXEC), "-n", "2", sys.executable, "-m", "sphstudy.cli", "run", str(spec),
            "-o", str(output)]  # fmt: skip


def _run(output, timeout=300):
    return subprocess.run(_cmd(output), capture_output=True, text=True, timeout=timeout)


def _l2(path):
    return {cid: rec["metrics"]["l2"] for cid, rec in read_cases(path).items()}


def _journal_cases(output):
    journal = Path(str(output) + ".journal")
    return max(0, journal.read_bytes().count(b"\n") - 1) if journal.exists() else 0


def _assert_one_clear_error(stderr, *words):
    errors = [line for line in stderr.splitlines() if line.startswith("sphstudy: error:")]
    assert len(errors) == 1, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    for word in words:
        assert word in errors[0], errors[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "demo.h5"
    proc = _run(out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return _l2(out)


@pytest.fixture
def tmpfs(tmp_path):
    """Mount a tmpfs at a fresh directory (root only); unmount afterwards."""
    mounted = []

    def mount(options):
        where = tmp_path / f"mnt{len(mounted)}"
        where.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                              capture_output=True, text=True)  # fmt: skip
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip()}); needs root")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def _wait_for_cases(proc, output, n, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if _journal_cases(output) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"the run ended or stalled before {n} cases were journalled")


def _parent(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("PPid:"):
            return int(line.split()[1])
    return 0


def _descends_from(pid, ancestor):
    while pid > 1:
        if pid == ancestor:
            return True
        pid = _parent(pid)
    return False


def _rank_pids(launcher_pid):
    """PIDs of the MPI ranks started by ``launcher_pid``, by PMI_RANK in their environment."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
            rank = [e for e in env if e.startswith(b"PMI_RANK=")]
            if rank and _descends_from(int(entry.name), launcher_pid):
                out[int(rank[0].split(b"=")[1])] = int(entry.name)
        except OSError:  # a process that ended while we looked
            continue
    return out


def test_read_only_directory_is_refused_before_anything_runs(tmpfs):
    # given an output directory on a read-only file system
    target = tmpfs("ro,size=1m") / "demo.h5"
    # when a campaign is pointed at it
    proc = _run(target, timeout=120)
    # then it stops at once with one message naming the file and the cause
    assert proc.returncode == 2
    _assert_one_clear_error(proc.stderr, "Read-only file system", "nothing was computed")
    assert "cases, 0 already done" not in proc.stderr  # it never started computing


@pytest.mark.slow
def test_full_disk_keeps_every_finished_case_and_the_rerun_completes(reference, tmpfs):
    # given an output directory with room for the journal's first cases only
    where = tmpfs("size=48k")
    target = where / "demo.h5"
    # when the campaign runs out of space
    proc = _run(target)
    # then it stops with one message saying what failed and what is safe
    assert proc.returncode == 2
    _assert_one_clear_error(proc.stderr, "No space left on device", "rerun the same command")
    # and when space is freed and the same command is run again, then the finished
    # cases are reused and the file equals an uninterrupted run
    subprocess.run(["mount", "-o", "remount,size=16m", str(where)], check=True)
    _assert_rerun_completes(target, reference)


def _interrupted_run(target, interrupt):
    """Start the demo, wait for its first journalled case, ``interrupt(proc)``; (rc, stderr)."""
    proc = subprocess.Popen(_cmd(target), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, text=True)  # fmt: skip
    try:
        _wait_for_cases(proc, target, 1)
        interrupt(proc)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, stderr


def _assert_rerun_completes(target, reference):
    """A rerun reuses every journalled case and ends equal to an uninterrupted run."""
    kept = _journal_cases(target)
    assert kept >= 1
    again = _run(target)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{kept} already done" in again.stderr
    assert _l2(target) == pytest.approx(reference, rel=1e-12)


def test_killed_rank_aborts_the_job_and_the_rerun_loses_nothing(reference, tmp_path):
    # given a running campaign with finished cases in its journal
    target = tmp_path / "demo.h5"

    def kill_rank_1(proc):
        ranks = _rank_pids(proc.pid)
        assert set(ranks) == {0, 1}, ranks
        os.kill(ranks[1], signal.SIGKILL)  # not the rank that writes

    # when one rank is killed mid-run
    returncode, _ = _interrupted_run(target, kill_rank_1)
    # then the whole job stops (no rank is left waiting for the dead one)
    assert returncode != 0
    # and a rerun reuses what was journalled and completes the campaign exactly
    _assert_rerun_completes(target, reference)


@pytest.mark.slow
def test_aborted_job_says_how_to_resume_and_resumes(reference, tmp_path):
    # given a running campaign with finished cases
    target = tmp_path / "demo.h5"
    # when the job is aborted as a scheduler does it: SIGTERM to every process
    returncode, stderr = _interrupted_run(target, lambda p: os.killpg(p.pid, signal.SIGTERM))
    # then it stops with a message that says how to resume, and no traceback
    assert returncode != 0
    assert "stopped by SIGTERM" in stderr and "rerun the same command" in stderr, stderr
    assert "Traceback" not in stderr
    _assert_rerun_completes(target, reference)


def test_truncated_result_file_is_named_and_rebuilt_from_the_journal(reference, tmp_path):
    # given a finished campaign whose HDF5 file was cut short (a copy that stopped early)
    target = tmp_path / "demo.h5"
    assert _run(target).returncode == 0
    size = target.stat().st_size
    with open(target, "r+b") as fh:
        fh.truncate(size // 2)
    # when it is read, then the reader names the file and the problem in one line
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "reduce", str(target)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2
    _assert_one_clear_error(proc.stderr, str(target), "rebuilds it from its journal")
    # and rerunning the campaign rebuilds it from the journal without recomputing
    again = _run(target)
    assert again.returncode == 0 and "0 to run" in again.stderr
    assert _l2(target) == pytest.approx(reference, rel=1e-12)


# A result file of another campaign is refused by tests/test_campaign.py
# (test_other_fixed_settings_are_refused_unless_forced and
# test_merge_unions_cases_and_refuses_other_specs).
