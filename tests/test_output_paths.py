"""Output paths are checked before any work, by one function every command uses (issue 33,
findings 2, 3, 10, 12, 14 and 16): a symlinked -o locks and writes the file it names and
stays a link; a spec that drops grid values says what the file holds beyond it; a path
that cannot be written, is the wrong kind or would destroy a result ends the command at
once with one line; a full stdout ends with one line and a non-zero status; a journal
with a corrupt line inside says which case and offers a way on.

Processes are real where the finding was about a process (a run, a full stdout); the
rest call ``sphstudy.cli.main`` in process, which is the same code without the start-up.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
from mpi4py import MPI

from sphstudy.campaign import store
from sphstudy.campaign.outputs import OutputPathError, check_output_path, resolve_link
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import SETTING_DEFAULTS, parse_spec
from sphstudy.campaign.store import Journal, OutputLock, completeness, read_cases
from sphstudy.cli import main

SPEC = """
[campaign]
name = "paths"
dim = 1
timing = "separate"

[grid]
kernel = ["cubic"]
dx_over_h = [0.7]
h_over_lambda = {levels}
sigma_over_dx = [0.0]
estimator = ["standard"]
"""
LEVELS = [0.2, 0.1, 0.05]
CASES = len(LEVELS)  # one geometry group each, a fraction of a second together


def _spec(where, levels=LEVELS):
    path = where / "paths.toml"
    path.write_text(SPEC.format(levels=json.dumps(levels)))
    return path


def _sphstudy(*args, timeout=300, stdout=subprocess.PIPE):
    cmd = [sys.executable, "-m", "sphstudy.cli", *map(str, args)]
    return subprocess.run(cmd, stdout=stdout, stderr=subprocess.PIPE, text=True,
                          timeout=timeout)  # fmt: skip


def _one_error(stderr) -> str:
    """The one `sphstudy: error:` line of a refusal (and no traceback)."""
    lines = [x for x in stderr.splitlines() if x.startswith("sphstudy: error:")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr[-2000:]
    return lines[0]


def _l2(path):
    return {cid: rec["metrics"]["l2"] for cid, rec in read_cases(path).items()}


def _tree(where):
    """Every path under ``where`` with its bytes (None for a directory): what a refusal
    must leave as it found it."""
    return {p: (None if p.is_dir() else p.read_bytes()) for p in sorted(where.rglob("*"))}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of the 3-case campaign, in process: (spec, output)."""
    where = tmp_path_factory.mktemp("finished")
    spec = _spec(where)
    out = where / "paths.h5"
    run_campaign(parse_spec(spec.read_text()), out, MPI.COMM_WORLD, quiet=True)
    return spec, out


@pytest.fixture
def read_only(tmp_path):
    """A directory no write reaches: a read-only tmpfs as root (chmod does not stop root),
    a directory without write permission otherwise; skipped where neither can be had."""
    where = tmp_path / "ro"
    where.mkdir()
    if os.geteuid() != 0:
        where.chmod(0o555)
        yield where
        where.chmod(0o755)
        return
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(where)],
                          capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs as root ({proc.stderr.strip()})")
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


# ------------------------------------------------------------------ finding 2: symlinks
def test_a_symlinked_output_is_locked_and_written_as_the_file_it_names(tmp_path):
    # given a link link.h5 -> sym.h5, and a run (here: this process) holding sym.h5
    spec = _spec(tmp_path)
    link, target = tmp_path / "link.h5", tmp_path / "sym.h5"
    link.symlink_to("sym.h5")
    held = OutputLock(target).acquire()
    try:
        # when a run is pointed at the link, then it is locked out before computing
        refused = _sphstudy("run", spec, "-o", link)
    finally:
        held.release()
    assert refused.returncode == 2
    assert "another sphstudy run" in _one_error(refused.stderr)
    assert "to run in" not in refused.stderr
    assert not target.exists() and not Path(f"{target}.journal").exists()
    # and when the holder is gone, a run to the link writes the file it names
    proc = _sphstudy("run", spec, "-o", link, "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    # then the link stays a link to it, the target holds the campaign, and the journal
    # and lock went beside the target, not the link
    assert link.is_symlink() and os.readlink(link) == "sym.h5"
    assert target.is_file() and not target.is_symlink() and len(read_cases(target)) == CASES
    assert Path(f"{target}.journal").is_file()
    assert not any(Path(f"{link}{ext}").exists() for ext in (".journal", ".lock", ".tmp"))
    assert not Path(f"{target}.lock").exists()


def test_a_lock_is_held_until_released_whatever_else_opens_the_lock_file(tmp_path):
    # given an output locked by this process
    out = tmp_path / "held.h5"
    other = [sys.executable, "-c", "import sys; from sphstudy.campaign.store import OutputLock, "
             "StoreError\ntry:\n    OutputLock(sys.argv[1]).acquire()\nexcept StoreError as e:"
             "\n    print(e)", str(out)]  # fmt: skip
    held = OutputLock(out).acquire()
    try:
        # when the lock file is opened and closed elsewhere in the process (a POSIX lockf
        # lock would be dropped by that close)
        Path(f"{out}.lock").read_text()
        # then a second lock is refused, in this process and in another one
        with pytest.raises(store.StoreError, match="another sphstudy run"):
            OutputLock(out).acquire()
        refused = subprocess.run(other, capture_output=True, text=True, timeout=60).stdout
        assert "is being written by another sphstudy run" in refused
    finally:
        held.release()
    # and once released, the output is free
    assert subprocess.run(other, capture_output=True, text=True, timeout=60).stdout == ""


def test_a_link_chain_is_followed_and_a_loop_refused(tmp_path):
    # given a -> b -> real.h5 (relative), and a loop x -> y -> x
    (tmp_path / "b").symlink_to("real.h5")
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "x").symlink_to("y")
    (tmp_path / "y").symlink_to("x")
    # then the chain gives the file it ends at, a path without links is given back as it
    # is, and the loop is refused naming it
    assert resolve_link(tmp_path / "a") == tmp_path / "real.h5"
    assert resolve_link("plain/relative.h5") == Path("plain/relative.h5")
    with pytest.raises(OutputPathError, match="loops"):
        check_output_path(tmp_path / "x", "-o/--output", atomic=True)


# ------------------------------------------------------------------ finding 3: completeness
def test_a_spec_that_drops_a_value_keeps_its_cases_and_says_so(tmp_path, capsys):
    # given a finished run of three h/λ values
    out = tmp_path / "grid.h5"
    run_campaign(parse_spec(_spec(tmp_path).read_text()), out, MPI.COMM_WORLD, quiet=True)
    before = _l2(out)
    # when the spec drops one value and is rerun on the same output
    shorter = parse_spec(_spec(tmp_path, LEVELS[:2]).read_text())
    run_campaign(shorter, out, MPI.COMM_WORLD, quiet=True)
    # then nothing finished is lost, and the attributes say what the file holds: the two
    # cases the spec asks for (complete) and one beyond it
    assert _l2(out) == before
    with h5py.File(out) as f:
        attrs = {k: f.attrs[k].item() for k in ("complete", "cases_expected", "cases_done",
                                                "cases_stored", "cases_beyond_spec")}
        rows = len(f["table"])
    assert attrs == {"complete": True, "cases_expected": 2, "cases_done": 2,
                     "cases_stored": CASES, "cases_beyond_spec": 1}  # fmt: skip
    assert rows == attrs["cases_stored"]
    assert completeness(out) == {"complete": True, "expected": 2, "done": 2}
    assert store.beyond_spec(out) == 1
    # and a view of the file says it on stderr (it reads every row)
    assert main(["reduce", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"{out} holds {CASES} cases: 2 of the 2 its spec asks for and 1 kept" in err


# ------------------------------------------------------------------ finding 10: checked first
def _refused(args, capsys, *words):
    """main(args) refuses with status 2 and one line holding every word."""
    assert main([str(a) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.count("sphstudy: error:") == 1 and "Traceback" not in err, err
    for word in words:
        assert str(word) in err, (word, err)
    return err


def test_every_command_refuses_an_output_it_cannot_write_before_any_work(finished, tmp_path,
                                                                          capsys, monkeypatch):
    # given a result, a plain file where a directory would have to be, and a directory
    _, result = finished
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine\n")
    under = blocker / "sub"
    spec = _spec(tmp_path)
    monkeypatch.chdir(tmp_path)
    import sphstudy.report.build

    def computed(*args, **kwargs):
        raise AssertionError("the report computed before its outputs were checked")

    monkeypatch.setattr(sphstudy.report.build, "run_report", computed)
    before = _tree(tmp_path)
    # when each command is pointed into the file (a directory that cannot be made), at a
    # directory where a file goes or at a file where a directory goes, then each refuses
    # in one line naming its option and the path
    for args, option, path, why in [
        (["reduce", result, "-o", under / "t.md"], "-o/--output", under, "not a directory"),
        (["reduce", result, "-o", tmp_path], "-o/--output", tmp_path, "is a directory"),
        (["reduce", result, "-o", result], "-o/--output", result, "HDF5"),
        (["plot", result, "-o", under], "-o/--output", under, "not a directory"),
        (["plot", result, "-o", blocker], "-o/--output", blocker, "takes a directory"),
        (["merge", result, "-o", under / "m.h5"], "-o/--output", under, "not a directory"),
        (["merge", result, "-o", tmp_path], "-o/--output", tmp_path, "is a directory"),
        (["case", "--dim", "1", "--dump", under / "d"], "--dump", under, "not a directory"),
        (["campaigns", "copy", "demo", blocker], "DIR", blocker, "takes a directory"),
        (["campaigns", "copy", "demo", under], "DIR", under, "not a directory"),
        (["report", "--quick", "-o", blocker], "-o/--output", blocker, "takes a directory"),
        (["report", "--quick", "--results", under], "--results", under, "not a directory"),
        (["run", spec, "-o", under / "r.h5"], "-o/--output", under, "not a directory"),
        (["run", spec, "-o", tmp_path], "-o/--output", tmp_path, "is a directory"),
    ]:  # fmt: skip
        _refused(args, capsys, option, path, why, "nothing was")
    # and nothing was written or lost: every file as it was
    assert _tree(tmp_path) == before


def test_an_empty_output_is_refused_naming_the_option(finished, tmp_path, capsys, monkeypatch):
    # given a directory to run in (an empty -o would have been read as '.', this one)
    spec, result = finished
    monkeypatch.chdir(tmp_path)
    # when -o is empty, then run and reduce refuse naming it, and nothing is written
    _refused(["run", spec, "-o", ""], capsys, "-o/--output is empty")
    _refused(["reduce", result, "-o", ""], capsys, "-o/--output is empty")
    _refused(["plot", result, "-o", " "], capsys, "-o/--output is empty")
    assert list(tmp_path.iterdir()) == []


def test_a_read_only_directory_is_refused_at_once(finished, read_only, capsys):
    # given a directory nothing can be written into
    spec, result = finished
    # when report, reduce, plot, case and copy are pointed into it, then each refuses in
    # one line naming the option, the directory and the system's reason
    for args, option in [
        (["report", "--quick", "--results", read_only / "results"], "--results"),
        (["reduce", result, "-o", read_only / "t.md"], "-o/--output"),
        (["plot", result, "-o", read_only / "figures"], "-o/--output"),
        (["case", "--dim", "1", "--dump", read_only / "d.npz"], "--dump"),
        (["campaigns", "copy", "demo", read_only], "DIR"),
    ]:
        err = _refused(args, capsys, option, read_only)
        assert "Read-only file system" in err or "Permission denied" in err, err
    assert list(read_only.iterdir()) == []


def test_a_symlinked_table_is_written_through_the_link(finished, tmp_path, capsys):
    # given a link to where a table should go
    _, result = finished
    link = tmp_path / "table.md"
    link.symlink_to("real.md")
    # when reduce writes there, then the file it names holds the table and the link stays
    assert main(["reduce", str(result), "-o", str(link)]) == 0
    assert link.is_symlink() and "L2 error along" in (tmp_path / "real.md").read_text()


# ------------------------------------------------------------------ finding 12: a full stdout
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_ends_in_one_line_and_a_non_zero_status(finished, tmp_path):
    # given a finished result, its spec and a second output to run
    spec, result = finished
    out = tmp_path / "full.h5"
    # when reduce, plan and run write their tables to a full device
    for args in (["reduce", result], ["plan", spec], ["run", spec, "-o", out, "--quiet"]):
        with open("/dev/full", "w") as full:
            proc = _sphstudy(*args, stdout=full)
        # then each says so in one line and exits with the broken-pipe rule's status
        assert proc.returncode == 1, (args, proc.stderr[-2000:])
        line = _one_error(proc.stderr)
        assert "cannot write to standard output" in line and "No space left" in line
    # and the run's results are whole on disk, as the line says
    assert str(out) in line and completeness(out)["complete"]
    assert len(read_cases(out)) == CASES


# ------------------------------------------------------------------ finding 14: --rank-grid
@pytest.mark.parametrize(("grid", "dim"), [("abc", 3), ("2,1", 3), ("0", 1), ("1,,1", 2)])
def test_a_bad_rank_grid_names_the_option_and_its_form(grid, dim, capsys):
    example = ",".join(["2"] + ["1"] * (dim - 1))
    _refused(["case", "--dim", dim, "--rank-grid", grid], capsys, "--rank-grid", f"e.g. {example}",
             repr(grid))


# ------------------------------------------------------------------ finding 16: the journal
def _flip(journal: Path, line: int) -> bytes:
    """Damage bytes in the middle of one line of a journal (counted from 1); the line."""
    lines = journal.read_bytes().split(b"\n")
    raw = bytearray(lines[line - 1])
    middle = len(raw) // 2
    raw[middle : middle + 3] = bytes(b ^ 0xFF for b in raw[middle : middle + 3])
    lines[line - 1] = bytes(raw)
    journal.write_bytes(b"\n".join(lines))
    return lines[line - 1]


def test_a_corrupt_journal_line_names_its_case_and_the_way_on(finished, tmp_path):
    # given a copy of a finished result whose journal has bytes flipped in line 2 (a case)
    spec, source = finished
    out = tmp_path / "damaged.h5"
    out.write_bytes(source.read_bytes())
    journal = Path(f"{out}.journal")
    journal.write_bytes(Path(f"{source}.journal").read_bytes())
    case_id = json.loads(journal.read_bytes().split(b"\n")[1])["case_id"]
    _flip(journal, 2)
    damaged = journal.read_bytes()
    # when the campaign is rerun, then it is refused naming the line, its case and the flag
    proc = _sphstudy("run", spec, "-o", out)
    assert proc.returncode == 2
    line = _one_error(proc.stderr)
    assert "line 2 is corrupt" in line and case_id in line
    assert "--drop-corrupt-journal-lines" in line and "to run in" not in proc.stderr
    assert journal.read_bytes() == damaged
    # and when rerun with the flag, then the good lines are kept, the lost case comes back
    # from the file's checksummed copy, nothing is recomputed and it says what it dropped
    proc = _sphstudy("run", spec, "-o", out, "--drop-corrupt-journal-lines")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "dropped 1 corrupt journal line" in proc.stderr and case_id in proc.stderr
    assert "1 case taken back" in proc.stderr and f"{CASES} already done" in proc.stderr
    assert _l2(out) == _l2(source)
    # and the journal reads clean again, and the file's copy of it is the journal itself
    reopened = Journal(out, parse_spec(spec.read_text()).fixed_settings, SETTING_DEFAULTS)
    assert set(reopened.records) == set(_l2(source)) and not reopened.dropped
    with h5py.File(out) as f:
        assert f["journal"][()].tobytes() == journal.read_bytes()


def test_a_dropped_line_the_file_does_not_hold_is_left_to_recompute(finished, tmp_path):
    # given a journal alone (no result file), its header and a case line both damaged
    spec, source = finished
    out = tmp_path / "alone.h5"
    journal = Path(f"{out}.journal")
    journal.write_bytes(Path(f"{source}.journal").read_bytes())
    _flip(journal, 1)
    _flip(journal, 3)
    settings = parse_spec(spec.read_text()).fixed_settings
    # when it is read, then it is refused, counting the other corrupt line
    with pytest.raises(store.StoreError, match=r"line 1 is corrupt \(1 other line too\)"):
        Journal(out, settings, SETTING_DEFAULTS, "paths")
    # and with the lines dropped, the good case stays, the two lines are named, none is
    # given back, and the journal is rewritten with a header of its own
    kept = Journal(out, settings, SETTING_DEFAULTS, "paths", drop_corrupt=True)
    assert [n for n, _ in kept.dropped] == [1, 3] and kept.recovered == 0
    assert len(kept.records) == CASES - 1
    again = Journal(out, settings, SETTING_DEFAULTS, "paths")
    assert set(again.records) == set(kept.records)
    assert json.loads(journal.read_bytes().split(b"\n")[0])["header"]["campaign"] == "paths"
