"""The output store's guards and promises (sphstudy.campaign.store), in process: the journal's torn
tail, its header and fixed settings, the output checks, the room a rewrite needs (at its
exact threshold), a rewrite that extends the file, the table's full strings, the readable
versions, the partial note, the lock and the merge's refusal of a file without a spec."""

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.campaign import schema, store
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import SETTING_DEFAULTS, parse_spec
from sphstudy.campaign.store import (
    Journal,
    OutputLock,
    StoreError,
    check_output,
    merge_files,
    partial_note,
    read_cases,
    write_hdf5,
)

SPEC = """
[campaign]
name = "guards"
dim = 2
timing = "separate"

[grid]
kernel = ["cubic"]
dx_over_h = [0.7]
h_over_lambda = [0.25, 0.2, 0.125]
sigma_over_dx = [0.0]
estimator = ["standard"]
"""
VERSION_1 = Path(__file__).parent / "data" / "lattice_baseline.h5"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of a 3-case campaign, in process: (campaign, output)."""
    campaign = parse_spec(SPEC)
    out = tmp_path_factory.mktemp("finished") / "guards.h5"
    run_campaign(campaign, out, MPI.COMM_WORLD, quiet=True)
    return campaign, out


def _journal_lines(output):
    return Path(str(output) + ".journal").read_bytes().splitlines(keepends=True)


def _copy(finished, tmp_path, lines=None):
    """The finished output copied to tmp_path, its journal cut to ``lines`` if given."""
    campaign, source = finished
    out = tmp_path / "copy.h5"
    shutil.copyfile(source, out)
    journal = _journal_lines(source)
    Path(str(out) + ".journal").write_bytes(b"".join(journal if lines is None else lines))
    return campaign, out


def _grown(finished, tmp_path):
    """A file written first from the case of the largest id alone, then rewritten with the
    other cases journaled: (output, case ids in the order they were written)."""
    campaign, source = finished
    lines = _journal_lines(source)
    by_id = sorted(lines[1:], key=lambda x: json.loads(x)["case_id"])
    out = tmp_path / "grown.h5"
    Path(str(out) + ".journal").write_bytes(lines[0] + by_id[-1])
    write_hdf5(out, campaign, Journal(out, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    with open(str(out) + ".journal", "ab") as fh:
        fh.write(b"".join(by_id[:-1]))
    write_hdf5(out, campaign, Journal(out, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    return out, [json.loads(x)["case_id"] for x in [by_id[-1], *by_id[:-1]]]


# ------------------------------------------------------------------ the journal
def test_a_torn_last_line_is_dropped_and_cut_so_the_next_case_appends_cleanly(finished, tmp_path):
    # given a journal whose last case was torn by a kill mid-write
    campaign, out = _copy(finished, tmp_path)
    lines = _journal_lines(finished[1])
    path = Path(str(out) + ".journal")
    path.write_bytes(b"".join(lines[:-1]) + lines[-1][:25])
    # when it is opened, then the torn case is not done, and the file ends after the last
    # whole line
    journal = Journal(out, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    whole = {json.loads(x)["case_id"] for x in lines[1:-1]}
    assert set(journal.records) == whole
    assert path.read_bytes() == b"".join(lines[:-1])
    # and when that case is added again, then every case reads back
    journal.add(json.loads(lines[-1]))
    again = Journal(out, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    assert set(again.records) == whole | {json.loads(lines[-1])["case_id"]}


def test_a_new_journal_starts_with_its_header_and_fixed_settings(tmp_path):
    # given no journal yet
    settings = {"precision": "float32", "dim": 2}
    journal = Journal(tmp_path / "new.h5", settings)
    # when it is started, then its first line is the header with the settings added
    journal.start({"campaign": "c", "cases": 4})
    first = json.loads(journal.path.read_bytes().splitlines()[0])
    assert first == {"header": {"campaign": "c", "cases": 4, "settings": settings}}


def test_a_journal_a_kill_left_empty_gets_its_header_and_then_guards_its_campaign(tmp_path):
    # given an empty journal (an older sphstudy killed between creating it and writing
    # its header), and one started afresh: neither is ever seen without its header
    settings = {"precision": "float64", "dim": 3}
    out = tmp_path / "killed.h5"
    Path(str(out) + ".journal").write_bytes(b"")
    journal = Journal(out, settings, campaign="c")
    # when the next run starts it
    journal.start({"campaign": "c", "cases": 2})
    # then the header is its one line, and another campaign is refused by it
    lines = journal.path.read_bytes().splitlines()
    assert [json.loads(x) for x in lines] == [
        {"header": {"campaign": "c", "cases": 2, "settings": settings}}]
    with pytest.raises(StoreError, match="is the journal of campaign 'c', not 'd'"):
        Journal(out, settings, campaign="d")
    # and a journal that holds its header is not written again
    before = journal.path.read_bytes()
    Journal(out, settings, campaign="c").start({"campaign": "c", "cases": 2})
    assert journal.path.read_bytes() == before


def test_a_changed_fixed_setting_is_refused_naming_it_and_a_new_one_at_its_default_is_not(
        finished, tmp_path):
    campaign, out = _copy(finished, tmp_path)
    settings = dict(campaign.fixed_settings)
    # given the same campaign with another precision, then the journal refuses it by name
    changed = settings | {"precision": "float32"}
    with pytest.raises(StoreError, match=r"other fixed settings \(precision: 'float64' -> "
                                         r"'float32'\)"):  # fmt: skip
        Journal(out, changed, SETTING_DEFAULTS, campaign.name)
    # given a setting the journal predates, at its default: accepted; off it: refused
    defaults = SETTING_DEFAULTS | {"new_knob": 3}
    Journal(out, settings | {"new_knob": 3}, defaults, campaign.name)
    with pytest.raises(StoreError, match=r"new_knob: 3 -> 4"):
        Journal(out, settings | {"new_knob": 4}, defaults, campaign.name)


# ------------------------------------------------------------------ what may be overwritten
def test_a_damaged_file_is_rebuilt_only_with_its_journal_beside_it(finished, tmp_path):
    # given a result file cut to half its bytes (an HDF5 signature, unreadable)
    campaign, out = _copy(finished, tmp_path)
    out.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    args = (campaign.name, campaign.fixed_settings, SETTING_DEFAULTS)
    # then with its journal beside it the run may go on (the journal rebuilds it) …
    check_output(out, *args)
    # … and without, it is refused, naming what is there
    Path(str(out) + ".journal").unlink()
    with pytest.raises(StoreError, match="is a damaged HDF5 file"):
        check_output(out, *args)


def test_a_result_with_other_fixed_settings_is_refused_naming_each_change(finished):
    # given the finished result, and this campaign with another precision
    campaign, out = finished
    settings = dict(campaign.fixed_settings)
    # then it is refused, naming the setting, its value there and here
    with pytest.raises(StoreError, match=r"with other fixed settings \(precision: 'float64' "
                                         r"-> 'float32'\)"):  # fmt: skip
        check_output(out, campaign.name, settings | {"precision": "float32"}, SETTING_DEFAULTS)
    # and a setting the file predates counts at its default: accepted there, refused off it
    defaults = SETTING_DEFAULTS | {"new_knob": 3}
    check_output(out, campaign.name, settings | {"new_knob": 3}, defaults)
    with pytest.raises(StoreError, match=r"new_knob: 3 -> 4"):
        check_output(out, campaign.name, settings | {"new_knob": 4}, defaults)
    # and another campaign's name is refused before its settings are compared
    with pytest.raises(StoreError, match="not of campaign 'other'"):
        check_output(out, "other", settings, SETTING_DEFAULTS)


def test_an_hdf5_file_sphstudy_did_not_write_is_refused_naming_its_top_level(tmp_path):
    # given an HDF5 file with seven top-level datasets of someone else's
    out = tmp_path / "theirs.h5"
    with h5py.File(out, "w") as f:
        for name in "abcdefg":
            f[name] = np.zeros(2)
    with pytest.raises(StoreError, match=r"did not write \(top level: a, b, c, d, e …\)"):
        check_output(out, "guards", {}, {})


# ------------------------------------------------------------------ room for a rewrite
def _statvfs_with(monkeypatch, free_bytes):
    real = os.statvfs
    monkeypatch.setattr(store.os, "statvfs", lambda path: SimpleNamespace(
        f_bavail=free_bytes, f_frsize=1) if Path(path).exists() else real(path))


@pytest.mark.parametrize("spare", [0, -1])
def test_a_rewrite_needs_the_file_the_journal_16_kib_a_case_and_1_mib(finished, tmp_path,
                                                                      monkeypatch, spare):
    # given a finished output and a disk with exactly the room a rewrite budgets (the old
    # file, the journal, 16 KiB per case — above the 1–10 kB a case was measured to take —
    # and 1 MiB besides), or one byte less
    campaign, out = _copy(finished, tmp_path)
    journal = Journal(out, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    need = (out.stat().st_size + journal.path.stat().st_size + (16 << 10) * len(journal.records)
            + (1 << 20))  # fmt: skip
    before = out.read_bytes()
    _statvfs_with(monkeypatch, need + spare)
    if spare == 0:
        # then exactly enough is enough
        write_hdf5(out, campaign, journal, 1)
        assert set(read_cases(out)) == set(journal.records)
    else:
        # and a byte short is refused before HDF5 writes anything: the old file untouched
        with pytest.raises(OSError) as err:
            write_hdf5(out, campaign, journal, 1)
        assert err.value.errno == errno.ENOSPC
        assert out.read_bytes() == before and not (tmp_path / "copy.h5.tmp").exists()


# ------------------------------------------------------------------ writing and reading
def test_a_rewrite_extends_the_file_keeping_its_rows_in_the_order_they_were_written(
        finished, tmp_path, monkeypatch):
    # given a file written from the case of the largest id only, when the other cases are
    # journaled and the file is rewritten
    extended = []
    monkeypatch.setattr(store, "_extend", lambda *a, _e=store._extend: (extended.append(1),
                                                                         _e(*a)))
    out, order = _grown(finished, tmp_path)
    # then the copy was extended, not written whole: the first row is still the first case
    assert extended == [1]
    with h5py.File(out) as f:
        assert [x.decode() for x in f["table"]["case_id"]] == order
        assert f.attrs["complete"] and f.attrs["cases_done"] == 3


def test_the_table_holds_every_string_whole(finished):
    # given the finished file: its table's case ids and names are the cases' own, uncut
    _, out = finished
    cases = read_cases(out)
    with h5py.File(out) as f:
        table = f["table"][()]
    assert sorted(x.decode() for x in table["case_id"]) == sorted(cases)
    for row in table:
        case = cases[row["case_id"].decode()]
        assert row["name"].decode() == case["name"] and row["status"].decode() == case["status"]
        assert row["kernel"].decode() == "cubic" and row["estimator"].decode() == "standard"


def test_both_readable_versions_are_read_and_another_is_refused_naming_them(finished, tmp_path):
    pytest.importorskip("pandas")
    columns = [name for name, *_ in schema.TABLE_COLUMNS]
    # given a version-1 file (no journal copy; an older /table without the status columns),
    # then its cases load, and its frame has this version's columns, rebuilt from the cases
    old = tmp_path / "old.h5"
    shutil.copyfile(VERSION_1, old)
    with h5py.File(old) as f:
        assert int(f.attrs["format_version"]) == 1 and "journal" not in f
        assert "status" not in f["table"].dtype.names
        n_cases = len(f["cases"])
    assert len(read_cases(old)) == n_cases
    frame = store.load(old)
    assert list(frame.columns) == columns and len(frame) == n_cases
    assert set(frame["case_id"]) == set(read_cases(old))
    # and a version-2 file's frame is its own /table, rows in the order they were written
    out, order = _grown(finished, tmp_path)
    assert order != sorted(order)
    assert list(store.load(out)["case_id"]) == order
    # and given a file of version 3, then it is refused, naming the versions read
    _, new = _copy(finished, tmp_path)
    with h5py.File(new, "r+") as f:
        f.attrs["format_version"] = 3
    with pytest.raises(StoreError, match="format version 3; this sphstudy reads versions 1, 2"):
        read_cases(new)


def test_only_a_partial_file_gets_a_note(finished, tmp_path):
    # given a file written from the first case only of three
    campaign, source = finished
    lines = _journal_lines(source)
    out = tmp_path / "partial.h5"
    Path(str(out) + ".journal").write_bytes(b"".join(lines[:2]))
    write_hdf5(out, campaign, Journal(out, campaign.fixed_settings, SETTING_DEFAULTS), 1)
    # then it is noted as partial with its counts; the finished one and a version-1 file
    # (which does not say) are not
    assert f"{out} is partial: 1 of 3 cases" in partial_note(out)
    assert partial_note(source) is None
    old = tmp_path / "old.h5"
    shutil.copyfile(VERSION_1, old)
    assert partial_note(old) is None


# ------------------------------------------------------------------ the lock and the merge
def test_a_held_output_is_refused_naming_its_holder_and_free_once_released(tmp_path):
    # given an output locked by this process (the second run is another interpreter, as a
    # user's second run would be)
    out = tmp_path / "held.h5"
    second = [sys.executable, "-c", "import sys; from sphstudy.campaign.store import OutputLock, "
              "StoreError\ntry:\n    OutputLock(sys.argv[1]).acquire()\nexcept StoreError as e:"
              "\n    print(e)", str(out)]  # fmt: skip
    first = OutputLock(out).acquire()
    # then another run is refused, naming the holder
    refused = subprocess.run(second, capture_output=True, text=True, timeout=60).stdout
    assert f"is being written by another sphstudy run (pid {os.getpid()} on " in refused
    # and once released, the lock file is gone and the output free
    first.release()
    assert not Path(str(out) + ".lock").exists()
    assert subprocess.run(second, capture_output=True, text=True, timeout=60).stdout == ""


def test_merge_refuses_an_hdf5_file_without_a_campaign_spec(finished, tmp_path):
    # given an HDF5 file with no spec_toml attribute beside a real result
    stray = tmp_path / "stray.h5"
    with h5py.File(stray, "w") as f:
        f.attrs["mpi_size"] = 1
    with pytest.raises(StoreError, match="stray.h5 is not a readable sphstudy result file"):
        merge_files([finished[1], stray], tmp_path / "merged.h5")
