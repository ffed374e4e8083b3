"""An output path never destroys or mixes what is already there (issue 19), for real:
`sphstudy run` processes on real files — a text file, a CSV, an HDF5 file of someone
else, another campaign's results, a copy without its journal, two runs at once, a pipe
that closes, a corrupted byte.
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphstudy.campaign.store import read_cases

ROOT = Path(__file__).resolve().parents[1]
SPEC = """
[campaign]
name = "{name}"
dim = 2
timing = "separate"

[grid]
kernel = ["cubic", "quintic"]
dx_over_h = [0.7]
h_over_lambda = [0.2, 0.1, 0.05]
sigma_over_dx = [0.0]
estimator = ["standard"]
"""
CASES = 6  # 2 kernels × 3 h/λ, each its own geometry group (quintic's box is its own)


def _spec(tmp_path, name="safety"):
    path = tmp_path / f"{name}.toml"
    path.write_text(SPEC.format(name=name))
    return path


def _run(spec, output, *extra, timeout=300):
    cmd = [sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o", str(output), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _error(proc) -> str:
    lines = [x for x in proc.stderr.splitlines() if x.startswith("sphstudy: error:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return lines[0]


def _l2(path):
    return {cid: rec["metrics"]["l2"] for cid, rec in read_cases(path).items()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One finished run of the small campaign: (spec, output)."""
    where = tmp_path_factory.mktemp("finished")
    spec = _spec(where)
    out = where / "safety.h5"
    proc = _run(spec, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return spec, out


@pytest.mark.parametrize("content", [b"my notes, not to be lost\n", b"x,y\n1,2\n3,4\n"],
                         ids=["text", "csv"])  # fmt: skip
def test_a_file_that_is_not_a_result_is_refused_and_kept(tmp_path, content):
    # given a text file (or a CSV) where the output would go
    spec, out = _spec(tmp_path), tmp_path / "notes.h5"
    out.write_bytes(content)
    # when a campaign is pointed at it
    proc = _run(spec, out)
    # then the run is refused before it computes, says what is there, and the file is intact
    assert proc.returncode == 2
    message = _error(proc)
    assert "not HDF5" in message and "--force" in message and str(out) in message
    assert out.read_bytes() == content
    assert not Path(str(out) + ".journal").exists()
    assert "to run in" not in proc.stderr


def test_an_hdf5_file_sphstudy_did_not_write_is_refused_and_kept(tmp_path):
    # given someone's own HDF5 file
    spec, out = _spec(tmp_path), tmp_path / "theirs.h5"
    with h5py.File(out, "w") as f:
        f["density"] = np.arange(5.0)
    before = out.read_bytes()
    # when a campaign is pointed at it, then it is refused, naming what the file holds
    proc = _run(spec, out)
    assert proc.returncode == 2
    message = _error(proc)
    assert "did not write" in message and "density" in message
    assert out.read_bytes() == before
    # and --force is the way to replace it
    forced = _run(spec, out, "--force")
    assert forced.returncode == 0, forced.stderr[-2000:]
    assert len(read_cases(out)) == CASES


@pytest.mark.parametrize("journal", [True, False], ids=["with-journal", "without-journal"])
def test_another_campaigns_result_is_refused_not_merged(finished, tmp_path, journal):
    # given the result of campaign "safety" (with or without its journal beside it)
    _, source = finished
    out = tmp_path / "shared.h5"
    out.write_bytes(source.read_bytes())
    if journal:
        Path(str(out) + ".journal").write_bytes(Path(str(source) + ".journal").read_bytes())
    before = out.read_bytes()
    # when another campaign is pointed at it
    proc = _run(_spec(tmp_path, "other"), out)
    # then it is refused: the file says one campaign and holds only that campaign's cases
    assert proc.returncode == 2
    message = _error(proc)
    assert "'safety'" in message and "'other'" in message and "mix" in message
    assert out.read_bytes() == before
    with h5py.File(out) as f:
        assert f.attrs["campaign"] == "safety"


def test_a_copy_without_its_journal_resumes_from_the_file(finished, tmp_path):
    # given a finished result copied to another place without its journal
    spec, source = finished
    out = tmp_path / "copy.h5"
    out.write_bytes(source.read_bytes())
    # when the same campaign is run on the copy
    proc = _run(spec, out)
    # then nothing is recomputed: the file's own copy of the journal restores it
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"{CASES} already done ({CASES} restored" in proc.stderr and "0 to run" in proc.stderr
    assert _l2(out) == _l2(source)
    assert Path(str(out) + ".journal").read_bytes() == Path(str(source) + ".journal").read_bytes()


def test_a_second_run_on_a_held_output_is_refused_before_computing(tmp_path):
    # given a run that holds its output (frozen by SIGSTOP once it has taken the lock, so
    # the second run cannot miss it however fast the first would finish)
    spec, out = _spec(tmp_path), tmp_path / "busy.h5"
    first = subprocess.Popen([sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o",
                              str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)  # fmt: skip
    lock = Path(str(out) + ".lock")
    deadline = time.monotonic() + 120
    while not (lock.exists() and lock.read_text().strip()) and first.poll() is None:
        assert time.monotonic() < deadline, "the first run never took its lock"
        time.sleep(0.01)
    first.send_signal(signal.SIGSTOP)
    try:
        # when a second run is pointed at the same output while the first holds it
        second = _run(spec, out)
    finally:
        first.send_signal(signal.SIGCONT)
    # then the second says who holds it and stops without computing; the first is unharmed
    assert second.returncode == 2
    message = _error(second)
    assert "another sphstudy run" in message and f"pid {first.pid}" in message
    assert "to run in" not in second.stderr
    _, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr[-2000:]
    assert len(read_cases(out)) == CASES and not lock.exists()


@pytest.mark.slow
def test_a_closed_pipe_ends_the_run_non_zero_and_keeps_its_cases(tmp_path):
    # given a run whose output goes into `head -2`, which closes the pipe after two lines
    spec, out = _spec(tmp_path), tmp_path / "piped.h5"
    cmd = (f"set -o pipefail; {sys.executable} -m sphstudy.cli run {spec} -o {out} 2>&1 "
           "| head -2 >/dev/null")  # fmt: skip
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=300)
    # then the run's status says it did not finish
    assert proc.returncode != 0
    # and the file holds the finished cases, saying it is partial
    with h5py.File(out) as f:
        assert not f.attrs["complete"] and f.attrs["cases_expected"] == CASES
        done = int(f.attrs["cases_done"])
    assert 0 < done < CASES and len(read_cases(out)) == done
    # and the views say so too, in the table and on stderr
    reduced = subprocess.run([sys.executable, "-m", "sphstudy.cli", "reduce", str(out)],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
    assert reduced.returncode == 0, reduced.stderr
    assert f"partial: {done} of {CASES} cases" in reduced.stdout
    assert f"partial: {done} of {CASES} cases" in reduced.stderr
    plotted = subprocess.run([sys.executable, "-m", "sphstudy.cli", "plot", str(out), "-o",
                              str(tmp_path / "figures"), "--formats", "png", "--kind",
                              "work-precision"],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
    assert plotted.returncode == 0 and f"partial: {done} of {CASES}" in plotted.stderr
    # and the rerun completes it
    again = _run(spec, out)
    assert again.returncode == 0 and f"{done} already done" in again.stderr
    with h5py.File(out) as f:
        assert f.attrs["complete"] and f.attrs["cases_done"] == CASES


@pytest.mark.parametrize("dataset", ["table", "journal"])
def test_a_corrupted_dataset_is_an_error_not_a_number(finished, tmp_path, dataset):
    # given a finished result with one byte of a dataset changed on disk
    _, source = finished
    out = tmp_path / "damaged.h5"
    out.write_bytes(source.read_bytes())
    with h5py.File(out) as f:
        where = f[dataset].id.get_chunk_info(0).byte_offset
    raw = bytearray(out.read_bytes())
    raw[where + 3] ^= 0xFF
    out.write_bytes(bytes(raw))
    # when it is read, then the checksum catches it and the message says how to rebuild it
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "reduce", str(out)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2
    assert "checksum" in _error(proc) and str(out) in _error(proc)


def test_every_row_of_the_table_has_its_axes_status_and_units(finished):
    # given a finished result
    _, out = finished
    records = read_cases(out)
    with h5py.File(out) as f:
        table = f["table"][()]
        units = json.loads(f["table"].attrs["units"])
        meaning = json.loads(f["table"].attrs["descriptions"])
    # then each row names every axis and status of its case, as the case's record does
    assert len(table) == CASES
    for row in table:
        rec = records[row["case_id"].decode()]
        assert row["kernel"].decode() == rec["params"]["kernel"]
        assert row["volume"].decode() == "nominal" and row["dim"] == 2
        assert row["precision"].decode() == "float64" and row["status"].decode() == "ok"
        assert row["l2"] == rec["metrics"]["l2"] and row["fallbacks"] == 0
    # and each column has a unit and a meaning
    assert set(units) == set(meaning) == set(table.dtype.names)
    assert units["l2"] == "A₀|k|" and "support" in meaning["kappa"]


def test_a_stale_lock_file_from_a_killed_run_does_not_block_the_next(tmp_path):
    # given a stale lock file from a run that was killed (no process holds it)
    spec, out = _spec(tmp_path), tmp_path / "stale.h5"
    Path(str(out) + ".lock").write_text("pid 1 on elsewhere, started long ago\n")
    # when a run starts, then the stale file does not stop it (the kernel holds locks, not files)
    proc = _run(spec, out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not Path(str(out) + ".lock").exists()


def test_merge_refuses_an_output_that_is_not_its_campaigns(finished, tmp_path):
    # given a finished result, and a text file where the merge would write
    _, source = finished
    target = tmp_path / "merged.h5"
    target.write_text("do not lose me\n")
    # when the result is merged onto it, then it is refused and the file kept
    cmd = [sys.executable, "-m", "sphstudy.cli", "merge", str(source), "-o", str(target)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "not HDF5" in _error(proc)
    assert target.read_text() == "do not lose me\n"
    # and into a new directory it merges, restoring nothing beside its input
    fresh = tmp_path / "new" / "merged.h5"
    proc = subprocess.run(cmd[:-1] + [str(fresh)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert _l2(fresh) == _l2(source)


# The run with its rewrite interval set to 0 (a rewrite after every geometry group) and
# each group held 0.2 s, so a reader outside the process can watch each version of the
# file appear; everything else is the real `sphstudy run`.
_WATCHED_RUN = """
import sys, time
import sphstudy.campaign.runner as runner
runner.HDF5_REWRITE_INTERVAL_S = 0.0
group = runner._run_group
def held(*args, **kwargs):
    out = group(*args, **kwargs)
    time.sleep(0.2)
    return out
runner._run_group = held
from sphstudy.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _version(path):
    """One version of a result file as ``read_cases`` and its root attributes see it, or the
    error that reading it raised."""
    from sphstudy.campaign.store import StoreError

    try:
        cases = read_cases(path)
        with h5py.File(path, "r") as f:
            attrs = {k: f.attrs[k].item() for k in ("cases_done", "cases_expected", "complete")}
    except (StoreError, OSError, KeyError) as exc:
        return None, f"{type(exc).__name__}: {exc}"
    return {cid: rec["metrics"]["l2"] for cid, rec in cases.items()}, attrs


def test_the_result_file_is_rewritten_whole_while_the_run_goes_on(tmp_path):
    import os

    from sphstudy.campaign import runner

    # given the promise: the file is rewritten atomically from the journal during a run
    # (every HDF5_REWRITE_INTERVAL_S, which the README states as 10 s) and at the end
    assert runner.HDF5_REWRITE_INTERVAL_S <= 10.0
    spec, out = _spec(tmp_path, "rewrite"), tmp_path / "rewrite.h5"
    # when a campaign of 6 geometry groups runs and a reader polls its output, pinning each
    # version it sees by a hard link (the same inode, so a later rename cannot change it)
    proc = subprocess.Popen([sys.executable, "-c", _WATCHED_RUN, "run", str(spec), "-o",
                             str(out), "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    versions, last, deadline = [], None, time.time() + 120
    while time.time() < deadline:
        running = proc.poll() is None
        try:
            snap = tmp_path / f"version-{len(versions)}.h5"
            os.link(out, snap)
        except FileNotFoundError:  # not written yet
            snap = None
        if snap is not None:
            st = snap.stat()
            if (st.st_ino, st.st_mtime_ns, st.st_size) != last:
                last = (st.st_ino, st.st_mtime_ns, st.st_size)
                versions.append((running, *_version(snap)))
            else:
                snap.unlink()
        if not running:
            break
        time.sleep(0.005)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr[-3000:]
    # then every version seen on disk was a whole result file, never a torn one
    torn = [attrs for _, cases, attrs in versions if cases is None]
    assert not torn, torn
    # and each says how many cases it holds, holds exactly those, and keeps every case
    # of the version before it with the same value
    before = {}
    for _, cases, attrs in versions:
        assert attrs["cases_expected"] == CASES and len(cases) == attrs["cases_done"]
        assert attrs["complete"] == (len(cases) == CASES)
        assert all(cases[cid] == l2 for cid, l2 in before.items())
        before = cases
    # and the file was rewritten while the run was still going: at least two partial
    # versions, growing, before the process ended
    partial = [len(c) for running, c, _ in versions if running and len(c) < CASES]
    assert len(partial) >= 2 and partial == sorted(set(partial)), partial
    # and the last version is the whole campaign
    assert len(read_cases(out)) == CASES and versions[-1][2]["complete"]


def test_a_rewrite_extends_the_file_to_what_a_whole_write_gives(finished, tmp_path):
    # given the first half of a finished campaign's journal written to a file
    from sphstudy.campaign.spec import SETTING_DEFAULTS, load_spec
    from sphstudy.campaign.store import Journal, write_hdf5

    spec, source = finished
    campaign = load_spec(spec)
    lines = Path(str(source) + ".journal").read_bytes().splitlines(keepends=True)
    grown, whole = tmp_path / "grown.h5", tmp_path / "whole.h5"
    Path(str(grown) + ".journal").write_bytes(b"".join(lines[:4]))
    write_hdf5(grown, campaign, Journal(grown, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    with h5py.File(grown) as f:
        assert len(f["cases"]) == 3 and not f.attrs["complete"]
    # when the rest is journaled and the file rewritten (extended: the cases it has stay)
    with open(str(grown) + ".journal", "ab") as fh:
        fh.write(b"".join(lines[4:]))
    write_hdf5(grown, campaign, Journal(grown, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    # then it holds what a whole write of the full journal holds
    Path(str(whole) + ".journal").write_bytes(b"".join(lines))
    write_hdf5(whole, campaign, Journal(whole, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    assert json.dumps(read_cases(grown), sort_keys=True, default=str) == json.dumps(
        read_cases(whole), sort_keys=True, default=str)
    with h5py.File(grown) as g, h5py.File(whole) as w:
        # (rows compared by their text, so that NaN columns compare equal)
        assert sorted(map(repr, g["table"][()].tolist())) == sorted(
            map(repr, w["table"][()].tolist()))
        assert g["journal"][()].tobytes() == w["journal"][()].tobytes() == b"".join(lines)
        assert g.attrs["complete"] and g.attrs["cases_done"] == CASES


def test_a_version_1_file_without_its_journal_gives_back_its_cases(tmp_path):
    # given a result written by format version 1 (no copy of its journal), alone
    from sphstudy.campaign.spec import SETTING_DEFAULTS, parse_spec
    from sphstudy.campaign.store import Journal

    out = tmp_path / "old.h5"
    out.write_bytes((Path(__file__).parent / "data" / "lattice_baseline.h5").read_bytes())
    with h5py.File(out) as f:
        assert int(f.attrs["format_version"]) == 1 and "journal" not in f
        campaign = parse_spec(f.attrs["spec_toml"], max_cases=None)
    # when a journal is opened beside it, then its cases come back from /cases, whole
    journal = Journal(out, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    stored = read_cases(out)
    assert journal.restored == len(stored) > 0
    for case_id, rec in stored.items():
        assert journal.records[case_id]["metrics"]["l2"] == rec["metrics"]["l2"]
        assert journal.records[case_id]["params"] == json.loads(json.dumps(
            {k: v.tolist() if hasattr(v, "tolist") else v for k, v in rec["params"].items()}))
