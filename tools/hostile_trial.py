"""A repeatable hostile trial of sphstudy (issue 33): every input a real process.

    .venv/bin/python tools/hostile_trial.py            # all of it (6 min on 2 idle cores)
    .venv/bin/python tools/hostile_trial.py --list     # the inputs, one a line
    .venv/bin/python tools/hostile_trial.py --only F08 # those whose id or category matches

Each input is run as a process (``python -m sphstudy.cli …``, ``mpiexec -n 2 …``, or a
short Python script for the API) with a timeout, in a fresh temporary directory that
holds every spec, snapshot, result and cache entry the trial makes (the glass cache
through ``SPHSTUDY_GLASS_CACHE``; the user's compiled-code caches are kept).  It covers
each of the 16 findings of issue 33 by its reproducer (``F01``…``F16``), the inputs the
issue says were handled well before (``B-…``: broken snapshots, bad specs, bad
``--where``/``--by``/``--format``, a full disk as ``/dev/full``, unwritable outputs under
``/proc`` and ``/sys`` or behind a file, two runs on one output, signals and resume) and
new hostile inputs (``N-…``).

Outcomes:

``clean``
    exit 0 with the expected result, or the documented refusal: exit 2 (1 where the
    broken-pipe rule says so) with exactly one line on stderr starting ``sphstudy``
    (argparse's usage block above its one error line is allowed) naming what is wrong;
    for the API, one ``ValueError`` (or subclass) of one line naming the argument.
``unclear``
    a refusal whose message does not name the thing, or is more than one line.
``traceback``
    "Traceback" in the output, or an API exception that is not a ``ValueError``.
``wrong``
    a check of the result fails (or a refusal where a result was expected, or the other
    way round).
``hang``
    the timeout passed.

The last line counts them; the exit status is 1 if any input is not clean.  ``--keep``
keeps the directory; ``--jobs N`` runs N inputs at a time (default 2; the inputs that
time signals, locks or refusals always run alone).
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
MPIEXEC = str(Path(PY).parent / "mpiexec")
CLI = [PY, "-m", "sphstudy.cli"]
TIMEOUT = 180  # seconds for one process unless an input says otherwise


# ------------------------------------------------------------------ processes
@dataclass
class Proc:
    cmd: list
    rc: int | None
    out: str
    err: str
    secs: float
    timeout: float
    timed_out: bool = False

    def text(self) -> str:
        return shlex.join(str(c) for c in self.cmd)


@dataclass
class Outcome:
    kind: str  # clean, unclear, traceback, wrong, hang
    note: str
    proc: Proc | None = None


class Stop(Exception):
    """An outcome decided before the input's end (a fixture or a step that failed)."""

    def __init__(self, outcome: Outcome):
        super().__init__(outcome.note)
        self.outcome = outcome


class Ctx:
    """What one input has: its own directory, the processes it ran."""

    def __init__(self, trial, ident):
        self.trial = trial
        self.dir = trial.root / "inputs" / re.sub(r"[^\w.-]", "_", ident)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.procs: list[Proc] = []

    # files
    def write(self, name, content) -> Path:
        path = self.dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        return path

    # processes
    def run(self, cmd, *, timeout=TIMEOUT, stdout=subprocess.PIPE, env=None, cwd=None,
            stdin=subprocess.DEVNULL) -> Proc:
        cmd = [str(c) for c in cmd]
        environ = dict(self.trial.env, **(env or {}))
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, stdout=stdout, stderr=subprocess.PIPE, stdin=stdin,
                               text=True, timeout=timeout, env=environ,
                               cwd=str(cwd or self.dir), errors="replace")
            proc = Proc(cmd, p.returncode, p.stdout or "", p.stderr or "",
                        time.perf_counter() - t0, timeout)
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout or ""
            err = exc.stderr or ""
            if isinstance(out, bytes):
                out = out.decode(errors="replace")
            if isinstance(err, bytes):
                err = err.decode(errors="replace")
            proc = Proc(cmd, None, out, err, time.perf_counter() - t0, timeout, True)
        self.procs.append(proc)
        return proc

    def sph(self, *args, **kw) -> Proc:
        return self.run([*CLI, *args], **kw)

    def mpi(self, n, *args, **kw) -> Proc:
        return self.run([MPIEXEC, "-n", str(n), *CLI, *args], **kw)

    def api(self, snippet, **kw) -> Proc:
        path = self.write(f"api{len(self.procs)}.py", API_PRELUDE
                          + textwrap.indent(textwrap.dedent(snippet), "    ") + API_TAIL)
        return self.run([PY, str(path)], **kw)

    def must(self, proc: Proc, what: str) -> Proc:
        """A step that must succeed before the input's own check: stop otherwise."""
        outcome = accepted(proc)
        if outcome.kind != "clean":
            raise Stop(Outcome(outcome.kind, f"{what}: {outcome.note}", proc))
        return proc


API_PRELUDE = """\
import json, sys
import numpy as np
import sphstudy


def lattice(dim=3, n=8, side=1.0):
    a = (np.arange(n) + 0.5) * side / n
    return np.stack(np.meshgrid(*[a] * dim, indexing="ij"), -1).reshape(-1, dim)


P = lattice()
H = 1.3 / 8
V = np.sin(2 * np.pi * P[:, 0])
out = {}
try:
"""
API_TAIL = """
except Exception as exc:  # the harness classifies it
    print("API-EXCEPTION " + json.dumps({"type": type(exc).__name__,
          "mro": [c.__name__ for c in type(exc).__mro__], "message": str(exc)}))
    sys.exit(3)
print("API-RESULT " + json.dumps(out, default=float))
"""


# ------------------------------------------------------------------ classification
TRACEBACK = "Traceback (most recent call last)"


def first_line(text: str) -> str:
    for line in text.splitlines():
        if line.strip():
            return line.strip()
    return ""


def message_lines(err: str) -> list[str]:
    """The lines of stderr a user reads as the message: argparse's usage block (a line
    starting ``usage:`` and its indented continuation lines) is left out."""
    lines, in_usage = [], False
    for line in err.splitlines():
        if line.startswith("usage:"):
            in_usage = True
            continue
        if in_usage and line.startswith(" "):
            continue
        in_usage = False
        if line.strip():
            lines.append(line)
    return lines


def _tb(proc: Proc) -> str | None:
    text = proc.out + "\n" + proc.err
    if TRACEBACK not in text:
        return None
    tail = [ln for ln in text[text.index(TRACEBACK):].splitlines() if ln.strip()]
    last = [ln for ln in tail if re.match(r"^\w[\w.]*(Error|Exception|Interrupt)\b", ln)]
    return (last[-1] if last else tail[-1]).strip()


def _names(line: str, names) -> list:
    missing = []
    for name in names:
        options = name if isinstance(name, tuple) else (name,)
        if not any(str(o) in line for o in options):
            missing.append(" or ".join(map(str, options)))
    return missing


def refused(p: Proc, *names, code=2, quick=None, allow=()) -> Outcome:
    """The documented refusal: status ``code`` (None: any but 0), one ``sphstudy…`` line
    naming ``names``
    (a tuple: any of them); ``quick``: within that many seconds; ``allow``: regexes of
    other lines that may come before it (a run's progress)."""
    if p.timed_out:
        return Outcome("hang", f"no answer in {p.timeout:.0f} s", p)
    tb = _tb(p)
    if tb:
        return Outcome("traceback", tb, p)
    if p.rc == 0:
        return Outcome("wrong", "accepted (exit 0) where a refusal was expected: "
                       + (first_line(p.err) or first_line(p.out)), p)
    lines = [ln for ln in message_lines(p.err)
             if not any(re.search(a, ln) for a in allow)]
    if code is not None and p.rc != code:
        return Outcome("wrong", f"exit {p.rc}, expected {code}: {first_line(p.err)}", p)
    if len(lines) != 1:
        return Outcome("unclear", f"{len(lines)} lines on stderr: " + " | ".join(lines)[:300], p)
    line = lines[0]
    if not line.startswith("sphstudy"):
        return Outcome("unclear", f"the message does not start 'sphstudy': {line}", p)
    missing = _names(line, names)
    if missing:
        return Outcome("unclear", f"does not name {', '.join(missing)}: {line}", p)
    if quick is not None and p.secs > quick:
        return Outcome("wrong", f"refused only after {p.secs:.1f} s (> {quick} s): {line}", p)
    return Outcome("clean", line, p)


def accepted(p: Proc, check=None) -> Outcome:
    """Exit 0 and ``check(p)`` (a problem as a string, or None) passes."""
    if p.timed_out:
        return Outcome("hang", f"no answer in {p.timeout:.0f} s", p)
    tb = _tb(p)
    if tb:
        return Outcome("traceback", tb, p)
    if p.rc != 0:
        return Outcome("wrong", f"exit {p.rc}: {first_line(p.err) or first_line(p.out)}", p)
    if check is not None:
        problem = check(p)
        if problem:
            return Outcome("wrong", problem, p)
    return Outcome("clean", first_line(p.err) or first_line(p.out), p)


def either(p: Proc, names=(), check=None) -> Outcome:
    """A hostile input with two right answers: a clean refusal, or a run that passes
    ``check``."""
    if p.rc == 0 and not p.timed_out:
        return accepted(p, check)
    return refused(p, *names)


def _api(p: Proc):
    for line in p.out.splitlines():
        if line.startswith("API-EXCEPTION "):
            return "exception", json.loads(line[len("API-EXCEPTION "):])
        if line.startswith("API-RESULT "):
            return "result", json.loads(line[len("API-RESULT "):])
    return None, None


def api_refused(p: Proc, *names) -> Outcome:
    """A one-line ValueError naming ``names``, and nothing else on stderr."""
    if p.timed_out:
        return Outcome("hang", f"no answer in {p.timeout:.0f} s", p)
    kind, data = _api(p)
    tb = _tb(p)
    if kind is None:
        return Outcome("traceback" if tb else "wrong", tb or f"no answer (exit {p.rc}): "
                       + first_line(p.err), p)
    if kind == "result":
        return Outcome("wrong", f"accepted where a ValueError was expected: {data}", p)
    if "ValueError" not in data["mro"]:
        return Outcome("traceback", f"unexpected {data['type']}: {data['message']}", p)
    message = data["message"]
    if "\n" in message.strip():
        return Outcome("unclear", f"{data['type']} of several lines: {message[:300]!r}", p)
    if p.err.strip():
        return Outcome("unclear", f"more on stderr beside the {data['type']}: "
                       f"{first_line(p.err)}", p)
    missing = _names(message, names)
    if missing:
        return Outcome("unclear", f"does not name {', '.join(missing)}: {message}", p)
    return Outcome("clean", f"{data['type']}: {message}", p)


def api_ok(p: Proc, check=None) -> Outcome:
    if p.timed_out:
        return Outcome("hang", f"no answer in {p.timeout:.0f} s", p)
    kind, data = _api(p)
    if kind != "result":
        tb = _tb(p)
        if kind == "exception":
            return Outcome("wrong" if "ValueError" in data["mro"] else "traceback",
                           f"{data['type']}: {data['message']}", p)
        return Outcome("traceback" if tb else "wrong", tb or f"exit {p.rc}", p)
    if check is not None:
        problem = check(data)
        if problem:
            return Outcome("wrong", problem, p)
    return Outcome("clean", json.dumps(data)[:200], p)


# ------------------------------------------------------------------ results on disk
def attrs(path) -> dict:
    with h5py.File(path, "r") as f:
        return {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}


def table_rows(path) -> int:
    with h5py.File(path, "r") as f:
        return len(f["table"])


def records(path) -> dict:
    from sphstudy.campaign.store import read_cases

    return read_cases(path)


def metrics(path, keys=("l2", "linf")) -> dict:
    """case id → the metrics' bits (as hex), for comparisons bit for bit."""
    out = {}
    for cid, rec in records(path).items():
        out[cid] = tuple(float(rec["metrics"][k]).hex() if k in rec["metrics"] else None
                         for k in keys)
    return out


def journal_cases(output) -> int:
    journal = Path(f"{output}.journal")
    if not journal.exists():
        return 0
    return sum(1 for line in journal.read_bytes().split(b"\n")
               if line.strip() and not line.startswith(b'{"header"'))


def complete_problem(path, expected) -> str | None:
    """None when ``path`` is a complete result of ``expected`` cases."""
    path = Path(path)
    if not path.is_file():
        return f"{path.name} was not written"
    a = attrs(path)
    rows = table_rows(path)
    if not a.get("complete") or a.get("cases_done") != expected or rows != expected:
        return (f"{path.name}: complete={a.get('complete')} cases_done={a.get('cases_done')} "
                f"rows={rows}, expected {expected} complete")
    return None


# ------------------------------------------------------------------ specs and snapshots
GRID = {"kernel": '["cubic"]', "dx_over_h": "[0.7]", "h_over_lambda": "[0.2, 0.1]",
        "sigma_over_dx": "[0.0]", "estimator": '["standard", "corrected"]'}


def spec(name="tiny", dim=2, extra="", campaign="", **grid) -> str:
    """A small campaign: one kernel, one Δx/h, two h/λ, σ/Δx 0; ``grid`` overrides axes
    (None drops one), ``extra`` is appended (tables), ``campaign`` goes in [campaign]."""
    axes = dict(GRID)
    for key, value in grid.items():
        if value is None:
            axes.pop(key, None)
        else:
            axes[key] = value
    lines = ["[campaign]", f'name = "{name}"', f"dim = {dim}", campaign, "", "[grid]"]
    lines += [f"{k} = {v}" for k, v in axes.items()]
    return "\n".join(lines) + "\n\n" + extra + "\n"


def file_spec(snapshot, name="f", dim=2, extra="", **grid) -> str:
    grid = {"scene": '["file"]', "dx_over_h": None, "sigma_over_dx": None,
            "h_over_lambda": "[0.2]", **grid}
    return spec(name, dim, f'[scene.file]\npath = "{snapshot}"\n{extra}', **grid)


def glass_spec(cache, name="g", scenes='["glass"]', steps=40, **grid) -> str:
    grid = {"scene": scenes, "sigma_over_dx": None if scenes == '["glass"]' else "[0.0, 0.1]",
            "h_over_lambda": "[0.2]", **grid}
    extra = f'[scene.glass]\ncache = "{cache}"\nmax_steps = {steps}\ncheck_every = 10\n'
    return spec(name, 2, extra, **grid)


def lattice_positions(side, dim, box=1.0, jitter=0.0, seed=0):
    dx = box / side
    axis = (np.arange(side) + 0.5) * dx
    grid = np.stack(np.meshgrid(*[axis] * dim, indexing="ij"), -1).reshape(-1, dim)
    if jitter:
        grid = grid + np.random.default_rng(seed).normal(0.0, jitter * dx, grid.shape)
    return grid % box


def snapshot(path, side=12, dim=2, box=1.0, jitter=0.1, seed=33, h_factor=1.3,
             positions=None, h=None) -> Path:
    from sphstudy.particles.snapshots import write_sphstudy_snapshot

    pos = lattice_positions(side, dim, box, jitter, seed) if positions is None else positions
    if h is None:
        h = np.full(len(pos), h_factor * box / side)
    write_sphstudy_snapshot(path, pos, h, box=[box] * dim)
    return Path(path)


def gadget(path, change=None, header=None, n=64):
    """A GADGET-2 style HDF5 snapshot (as tests/test_snapshots.py writes them)."""
    rng = np.random.default_rng(5)
    arrays = {"Coordinates": (rng.random((n, 3)) * 2.0).astype(np.float32),
              "SmoothingLength": rng.uniform(0.5, 0.7, n).astype(np.float32),
              "Density": rng.uniform(0.5, 2.0, n).astype(np.float32),
              "Masses": np.full(n, 0.01, dtype=np.float32)}
    arrays.update((change or (lambda a: {}))(arrays))
    with h5py.File(path, "w") as f:
        hd = f.create_group("Header")
        hd.attrs["BoxSize"] = 2.0
        hd.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0], dtype=np.int32)
        hd.attrs["MassTable"] = np.zeros(6)
        hd.attrs["NumFilesPerSnapshot"] = 1
        for key, value in (header or {}).items():
            hd.attrs[key] = value
        gas = f.create_group("PartType0")
        for name, values in arrays.items():
            if values is not None:
                gas.create_dataset(name, data=values)
    return Path(path)


def swift_like(path, box=None):
    rng = np.random.default_rng(7)
    n = 64
    with h5py.File(path, "w") as f:
        f.create_group("Code").attrs["Code"] = np.bytes_("SWIFT")
        hd = f.create_group("Header")
        hd.attrs["BoxSize"] = np.full(3, 2.0) if box is None else box
        hd.attrs["Dimension"] = np.int32(3)
        hd.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0, 0], dtype=np.int64)
        hd.attrs["NumFilesPerSnapshot"] = np.int32(1)
        gas = f.create_group("PartType0")
        gas.create_dataset("Coordinates", data=rng.random((n, 3)) * 2.0)
        gas.create_dataset("SmoothingLengths", data=rng.uniform(0.5, 0.7, n).astype(np.float32))
        gas.create_dataset("Masses", data=np.full(n, 0.01, dtype=np.float32))
        gas.create_dataset("Densities", data=rng.uniform(0.5, 2.0, n).astype(np.float32))
    return Path(path)


def have_sarracen() -> bool:
    try:
        import sarracen  # noqa: F401
    except Exception:  # noqa: BLE001 - any failure to import means: not here
        return False
    return True


def phantom(path, side=6) -> Path:
    """A periodic Phantom dump of a jittered side³ lattice on [-1, 1)³, by sarracen's writer
    (as tests/test_snapshots.py's phantom_dump)."""
    import sarracen

    xyz = lattice_positions(side, 3, 2.0, 0.1, 3) - 1.0
    h = np.full(len(xyz), 1.3 * 2.0 / side, dtype=np.float32)
    params = {"massoftype": 0.01, "hfact": 1.2, "udist": 1.0, "umass": 1.0, "utime": 1.0,
              "umagfd": 1.0, "xmin": -1.0, "xmax": 1.0, "ymin": -1.0, "ymax": 1.0,
              "zmin": -1.0, "zmax": 1.0}
    sdf = sarracen.SarracenDataFrame({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "h": h},
                                     params=params)
    sarracen.write_phantom(str(path), sdf)
    return Path(path)


SWAP_HOOK = """\
import os, shutil, sys
import sphstudy.campaign.runner as runner

new, target = sys.argv[1], sys.argv[2]
original = runner.warm_up


def swapped(*args, **kwargs):
    # the snapshot is replaced after the spec checked it and before the build: the
    # window where the run loads or compiles its kernels
    shutil.copyfile(new, target + ".new")
    os.replace(target + ".new", target)
    return original(*args, **kwargs)


runner.warm_up = swapped
from sphstudy.cli import main

sys.exit(main(sys.argv[3:]))
"""


# ------------------------------------------------------------------ the trial
@dataclass
class Input:
    ident: str
    category: str
    what: str
    fn: object
    serial: bool = False


INPUTS: list[Input] = []


def case(ident, category, what, serial=False):
    def register(fn):
        INPUTS.append(Input(ident, category, what, fn, serial))
        return fn
    return register


class Trial:
    def __init__(self, root: Path):
        self.root = root
        self.env = dict(os.environ, SPHSTUDY_GLASS_CACHE=str(root / "glass-cache"),
                        PYTHONUNBUFFERED="1")
        self._fixtures: dict = {}
        self._locks: dict = {}
        self._guard = threading.Lock()

    def fixture(self, name, build):
        """``build(ctx)`` once per trial (thread-safe); a failure stops every input that
        needs it, with the failure as its outcome."""
        with self._guard:
            lock = self._locks.setdefault(name, threading.Lock())
        with lock:
            if name not in self._fixtures:
                ctx = Ctx(self, f"fixture-{name}")
                try:
                    self._fixtures[name] = ("ok", build(ctx))
                except Stop as exc:
                    self._fixtures[name] = ("failed", exc.outcome)
            state, value = self._fixtures[name]
        if state == "failed":
            raise Stop(Outcome(value.kind, f"fixture {name}: {value.note}", value.proc))
        return value


TRIAL: Trial  # set by main()


# fixtures ----------------------------------------------------------------------------
def fx_tiny():
    """A finished 2D lattice result of 4 cases: the result the reduce/plot inputs read."""
    def build(ctx):
        s = ctx.write("tiny.toml", spec())
        out = ctx.dir / "tiny.h5"
        ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run tiny.toml")
        return s, out
    return TRIAL.fixture("tiny", build)


def fx_snap():
    return TRIAL.fixture("snapshot", lambda ctx: snapshot(ctx.dir / "snap.h5"))


def fx_file():
    """A finished result of a `file` scene (12×12 jittered snapshot, two h/λ)."""
    def build(ctx):
        s = ctx.write("file.toml", file_spec(fx_snap(), h_over_lambda="[0.2, 0.1]"))
        out = ctx.dir / "file.h5"
        ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run file.toml")
        return s, out
    return TRIAL.fixture("file", build)


def fx_glass():
    """A finished result of a `glass` scene, its glasses in a cache of its own."""
    def build(ctx):
        s = ctx.write("glass.toml", glass_spec(ctx.dir / "cache", h_over_lambda="[0.2, 0.1]"))
        out = ctx.dir / "glass.h5"
        ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run glass.toml")
        return s, out
    return TRIAL.fixture("glass", build)


SLOW = spec("slow", 3, kernel='["cubic"]', h_over_lambda="[0.1, 0.03]",
            sigma_over_dx="[0.1]", seed="[0, 1, 2, 3, 4, 5]")
SLOW_CASES = 24


def fx_slow_spec():
    return TRIAL.fixture("slow-spec", lambda ctx: ctx.write("slow.toml", SLOW))


def fx_reference(ranks):
    """An uninterrupted run of the slow campaign on ``ranks`` ranks: (file, reduce text)."""
    def build(ctx):
        out = ctx.dir / f"ref{ranks}.h5"
        args = ["run", fx_slow_spec(), "-o", out, "--quiet"]
        ctx.must(ctx.mpi(ranks, *args) if ranks > 1 else ctx.sph(*args), "reference run")
        table = ctx.must(ctx.sph("reduce", out), "reduce the reference").out
        return out, table
    return TRIAL.fixture(f"reference-{ranks}", build)


def fx_phantom_bytes():
    return TRIAL.fixture("phantom", lambda ctx: phantom(ctx.dir / "ok.dump").read_bytes())


# ------------------------------------------------------------------ helpers for inputs
def plan_refused(ctx, text, *names, name="s.toml"):
    path = ctx.write(name, text)
    return refused(ctx.sph("plan", path), *names)


def run_refused(ctx, text, *names, name="s.toml"):
    path = ctx.write(name, text)
    out = ctx.dir / "never.h5"
    outcome = refused(ctx.sph("run", path, "-o", out), *names)
    if outcome.kind == "clean" and (out.exists() or Path(f"{out}.journal").exists()):
        return Outcome("wrong", f"refused but wrote {out.name}: {outcome.note}", outcome.proc)
    return outcome


def tree(where: Path) -> dict:
    return {p: (None if p.is_dir() else p.read_bytes()) for p in sorted(where.rglob("*"))}


def unchanged(outcome: Outcome, before: dict, where: Path) -> Outcome:
    if outcome.kind == "clean" and tree(where) != before:
        return Outcome("wrong", f"refused, but changed files under {where.name}: "
                       + outcome.note, outcome.proc)
    return outcome


def blocker(ctx) -> Path:
    """A plain file where a directory would have to be."""
    return ctx.write("notes.txt", "mine\n")


def swap_run(ctx, new_file: Path, target: Path, spec_path: Path, out: Path) -> Proc:
    hook = ctx.write("swap_hook.py", SWAP_HOOK)
    return ctx.run([PY, hook, new_file, target, "run", spec_path, "-o", out, "--quiet"])


def wait_for(predicate, proc, timeout=120, what="") -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        if proc.poll() is not None:
            raise Stop(Outcome("wrong", f"the run ended (exit {proc.returncode}) before "
                               f"{what}"))
        time.sleep(0.02)
    raise Stop(Outcome("hang", f"{what} did not happen in {timeout} s"))


def background(ctx, cmd, log_name) -> tuple[subprocess.Popen, Path]:
    log = ctx.dir / log_name
    fh = open(log, "w")  # noqa: SIM115 - closed by finish()
    proc = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.DEVNULL, stderr=fh,
                            stdin=subprocess.DEVNULL, cwd=ctx.dir, env=TRIAL.env,
                            start_new_session=True)
    proc._log = fh  # noqa: SLF001
    return proc, log


def finish(proc, timeout=120) -> int | None:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None
    finally:
        proc._log.close()  # noqa: SLF001
    return proc.returncode


def rank_pids(launcher_pid) -> dict:
    """The MPI ranks a launcher started, by PMI_RANK in their environment."""
    def parent(pid):
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("PPid:"):
                    return int(line.split()[1])
        except OSError:
            pass
        return 0

    def descends(pid):
        while pid > 1:
            if pid == launcher_pid:
                return True
            pid = parent(pid)
        return False

    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        rank = [e for e in env if e.startswith(b"PMI_RANK=")]
        if rank and descends(int(entry.name)):
            out[int(rank[0].split(b"=")[1])] = int(entry.name)
    return out


def no_none(p: Proc) -> str | None:
    for word in ("None", "nan "):
        if word in p.out:
            line = next(ln for ln in p.out.splitlines() if word in ln)
            return f"{word.strip()!r} in the output: {line.strip()[:200]}"
    return None


# =================================================================== finding 1
@case("F01a-rewritten-snapshot", "F1 snapshot contents",
      "run a file scene, overwrite the snapshot with other particles, rerun the same -o: "
      "computed again (saying why), the numbers of a fresh run on the new file")
def _f01a(ctx):
    snap = snapshot(ctx.dir / "particles.h5", seed=1)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "out.h5"
    ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "first run")
    before = metrics(out)
    snapshot(snap, seed=2)
    p = ctx.sph("run", s, "-o", out)
    ctx.must(ctx.sph("run", s, "-o", ctx.dir / "fresh.h5", "--quiet"), "fresh run")
    digest = hashlib.sha256(snap.read_bytes()).hexdigest()

    def check(p):
        if "already done" in p.err and "0 already done" not in p.err:
            return "the rerun says cases are already done: " + first_line(p.err)
        if "computed again" not in p.err:
            return "the rerun does not say the cases are computed again: " + first_line(p.err)
        after = metrics(out)
        if after != metrics(ctx.dir / "fresh.h5"):
            return "the rerun's numbers are not a fresh run's on the new snapshot"
        if any(after[k] == before[k] for k in after):
            return "some numbers are the old snapshot's"
        shas = {r["geometry"].get("sha256") for r in records(out).values()}
        if shas != {digest}:
            return f"recorded snapshot digests {shas} are not the file's {digest[:12]}…"
        return None
    return accepted(p, check)


@case("F01b-unchanged-snapshot", "F1 snapshot contents",
      "rerun a file campaign with the snapshot untouched: all already done, 0 to run")
def _f01b(ctx):
    s, out = fx_file()
    copy = ctx.dir / "copy.h5"
    for suffix in ("", ".journal"):
        shutil.copyfile(f"{out}{suffix}", f"{copy}{suffix}")
    p = ctx.sph("run", s, "-o", copy)
    return accepted(p, lambda p: None if "4 already done, 0 to run" in p.err and
                    "computed again" not in p.err else "not all already done: "
                    + first_line(p.err))


@case("F01c-swapped-before-build", "F1 snapshot contents",
      "replace the snapshot by other particles between the spec check and the build "
      "(the compile window, by a hook on runner.warm_up): refused naming the file")
def _f01c(ctx):
    snap = snapshot(ctx.dir / "particles.h5", seed=1)
    other = snapshot(ctx.dir / "other.h5", seed=3)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "out.h5"
    outcome = refused(swap_run(ctx, other, snap, s, out), "particles.h5", "changed")
    if outcome.kind == "clean" and out.exists() and records(out):
        return Outcome("wrong", f"refused, but {out.name} holds cases: {outcome.note}",
                       outcome.proc)
    return outcome


@case("F01d-swapped-other-size", "F1 snapshot contents",
      "replace the snapshot by one of another size (and box) in the compile window")
def _f01d(ctx):
    snap = snapshot(ctx.dir / "particles.h5", seed=1)
    other = snapshot(ctx.dir / "other.h5", side=9, box=2.0)
    s = ctx.write("f.toml", file_spec(snap))
    return refused(swap_run(ctx, other, snap, s, ctx.dir / "out.h5"), "particles.h5")


@case("F01e-touched-snapshot", "F1 snapshot contents",
      "rewrite the snapshot with the same bytes (new mtime): nothing to recompute")
def _f01e(ctx):
    snap = snapshot(ctx.dir / "particles.h5", seed=1)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "out.h5"
    ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "first run")
    data = snap.read_bytes()
    time.sleep(1.1)
    snap.write_bytes(data)
    p = ctx.sph("run", s, "-o", out)
    return accepted(p, lambda p: None if "0 to run" in p.err else
                    "the same bytes were recomputed: " + first_line(p.err))


# =================================================================== finding 2
@case("F02a-symlink-locked", "F2 symlinked -o",
      "-o link.h5 (-> sym.h5) while another run holds sym.h5: refused before computing, "
      "no link.h5.lock or journal", serial=True)
def _f02a(ctx):
    target, link = ctx.dir / "sym.h5", ctx.dir / "link.h5"
    link.symlink_to("sym.h5")
    holder, _ = background(ctx, [*CLI, "run", fx_slow_spec(), "-o", target], "holder.log")
    try:
        wait_for(lambda: Path(f"{target}.journal").exists(), holder, what="the holder starts")
        os.killpg(holder.pid, signal.SIGSTOP)
        try:
            p = ctx.sph("run", fx_slow_spec(), "-o", link, timeout=60)
        finally:
            os.killpg(holder.pid, signal.SIGCONT)
    finally:
        os.killpg(holder.pid, signal.SIGTERM)
        finish(holder)
    outcome = refused(p, "another sphstudy run")
    if outcome.kind == "clean":
        strays = [x for x in (".lock", ".journal", ".tmp") if Path(f"{link}{x}").exists()]
        if strays or not link.is_symlink():
            return Outcome("wrong", f"link side files {strays}, link kept: {link.is_symlink()}",
                           p)
        if "to run in" in p.err:
            return Outcome("wrong", "the refused run started computing", p)
    return outcome


@case("F02b-symlink-written", "F2 symlinked -o",
      "a single run to -o link.h5 (-> sym.h5): sym.h5 written, the link stays a link")
def _f02b(ctx):
    target, link = ctx.dir / "sym.h5", ctx.dir / "link.h5"
    link.symlink_to("sym.h5")
    s = ctx.write("tiny.toml", spec())
    p = ctx.sph("run", s, "-o", link, "--quiet")

    def check(p):
        if not link.is_symlink() or os.readlink(link) != "sym.h5":
            return "the link was replaced (it is no longer a link to sym.h5)"
        if not target.is_file() or target.is_symlink():
            return "the target sym.h5 was not written"
        problem = complete_problem(target, 4)
        if problem:
            return problem
        strays = [x for x in (".lock", ".journal", ".tmp") if Path(f"{link}{x}").exists()]
        if strays or not Path(f"{target}.journal").exists():
            return f"side files beside the link {strays}, or no journal beside the target"
        return None
    return accepted(p, check)


@case("F02c-symlink-resume", "F2 symlinked -o",
      "rerun through the link after a run to the target: all already done, one file")
def _f02c(ctx):
    s = ctx.write("tiny.toml", spec())
    target, link = ctx.dir / "sym.h5", ctx.dir / "deep" / "link.h5"
    link.parent.mkdir()
    link.symlink_to(target)
    ctx.must(ctx.sph("run", s, "-o", target, "--quiet"), "run to the target")
    p = ctx.sph("run", s, "-o", link)
    return accepted(p, lambda p: None if "4 already done, 0 to run" in p.err and
                    link.is_symlink() else "not resumed through the link: " + first_line(p.err))


@case("F02d-symlink-loop", "F2 symlinked -o", "-o x.h5 where x.h5 -> y.h5 -> x.h5")
def _f02d(ctx):
    (ctx.dir / "x.h5").symlink_to("y.h5")
    (ctx.dir / "y.h5").symlink_to("x.h5")
    s = ctx.write("tiny.toml", spec())
    return refused(ctx.sph("run", s, "-o", ctx.dir / "x.h5"), "x.h5", "loop")


@case("F02e-symlinked-table", "F2 symlinked -o",
      "reduce -o table.md (-> real.md): the table goes into real.md, the link stays")
def _f02e(ctx):
    _, result = fx_tiny()
    link = ctx.dir / "table.md"
    link.symlink_to("real.md")
    p = ctx.sph("reduce", result, "-o", link)
    return accepted(p, lambda p: None if link.is_symlink() and "L2 error along" in
                    (ctx.dir / "real.md").read_text() else "real.md not written through the link")


# =================================================================== finding 3
@case("F03a-dropped-value", "F3 completeness",
      "drop an h/λ value from a spec and rerun on the same -o: the attributes follow the "
      "rows (cases_stored, cases_beyond_spec) and the run says what it kept")
def _f03a(ctx):
    out = ctx.dir / "grid.h5"
    three = ctx.write("three.toml", spec(h_over_lambda="[0.2, 0.1, 0.05]"))
    two = ctx.write("two.toml", spec(h_over_lambda="[0.2, 0.1]"))
    ctx.must(ctx.sph("run", three, "-o", out, "--quiet"), "run of 3 h/λ")
    before = metrics(out)
    p = ctx.sph("run", two, "-o", out)

    def check(p):
        a, rows = attrs(out), table_rows(out)
        if metrics(out) != before:
            return "cases were lost or changed"
        want = {"complete": True, "cases_expected": 4, "cases_done": 4, "cases_stored": 6,
                "cases_beyond_spec": 2}
        got = {k: a.get(k) for k in want}
        if got != want or rows != 6:
            return f"attributes {got}, {rows} rows; expected {want} and 6 rows"
        if "kept" not in p.out:
            return "the closing line does not say cases beyond the spec were kept"
        return None
    return accepted(p, check)


@case("F03b-reduce-says-beyond", "F3 completeness",
      "reduce a file holding cases beyond its spec: it says so on stderr")
def _f03b(ctx):
    out = ctx.dir / "grid.h5"
    ctx.must(ctx.sph("run", ctx.write("a.toml", spec(h_over_lambda="[0.2, 0.1, 0.05]")), "-o",
                     out, "--quiet"), "run of 3 h/λ")
    ctx.must(ctx.sph("run", ctx.write("b.toml", spec(h_over_lambda="[0.2]")), "-o", out,
                     "--quiet"), "run of 1 h/λ")
    p = ctx.sph("reduce", out)
    return accepted(p, lambda p: None if "holds 6 cases: 2 of the 2 its spec asks for" in p.err
                    else "no note of the cases beyond the spec: " + first_line(p.err))


# =================================================================== finding 4
@case("F04a-roundoff-dx-plan", "F4 round-off axis values",
      "plan with dx_over_h = [0.7, 0.7000000000000001]")
def _f04a(ctx):
    return plan_refused(ctx, spec(dx_over_h="[0.7, 0.7000000000000001]"), "grid.dx_over_h",
                        "0.7000000000000001")


@case("F04b-roundoff-dx-run", "F4 round-off axis values",
      "run with dx_over_h = [0.7, 0.7000000000000001]: refused before any output")
def _f04b(ctx):
    return run_refused(ctx, spec(dx_over_h="[0.7, 0.7000000000000001]"), "grid.dx_over_h")


@case("F04c-roundoff-sigma", "F4 round-off axis values",
      "sigma_over_dx = [0.1, 0.10000000000000002]")
def _f04c(ctx):
    return plan_refused(ctx, spec(sigma_over_dx="[0.1, 0.10000000000000002]"),
                        "grid.sigma_over_dx")


@case("F04d-roundoff-zip", "F4 round-off axis values",
      "a [[zip]] of (dx_over_h, h_over_lambda) rows equal to round-off")
def _f04d(ctx):
    extra = ('[[zip]]\naxes = ["dx_over_h", "h_over_lambda"]\n'
             "values = [[0.7, 0.1], [0.7000000000000001, 0.1]]\n")
    return plan_refused(ctx, spec(dx_over_h=None, h_over_lambda=None, extra=extra), "zip",
                        "dx_over_h")


@case("F04e-roundoff-reduce", "F4 round-off axis values",
      "dx_over_h = [0.7, 0.70000001] (far above round-off): two rows in the table, seed 0 each")
def _f04e(ctx):
    s = ctx.write("s.toml", spec(dx_over_h="[0.7, 0.70000001]", h_over_lambda="[0.2]",
                                 estimator='["standard"]'))
    out = ctx.dir / "r.h5"
    ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run")
    p = ctx.sph("reduce", out, "--along", "dx_over_h", "--format", "json")

    def check(p):
        text = p.out
        if text.count('"seeds": 2') or "±95" in text:
            return "two seed-0 cases were averaged as two seeds"
        return None
    return accepted(p, check)


# =================================================================== finding 5
def _planes(ctx, side, dim, box):
    snap = snapshot(ctx.dir / "cube.h5", side=side, dim=dim, box=box, jitter=0.0)
    s = ctx.write("f.toml", file_spec(snap, dim=dim, estimator='["standard"]'))
    out = ctx.dir / "r.h5"
    p = ctx.sph("run", s, "-o", out, "--quiet")

    def check(p):
        with h5py.File(out, "r") as f:
            ns = {int(f[f"cases/{c}/geometry"].attrs["n"]) for c in f["cases"]}
        return None if ns == {side} else f"geometry/n = {sorted(ns)} for a {side}^{dim} snapshot"
    return accepted(p, check)


@case("F05a-16-cubed", "F5 planes of a snapshot", "a 16³ snapshot in the unit box: geometry/n")
def _f05a(ctx):
    return _planes(ctx, 16, 3, 1.0)


@case("F05b-12-squared", "F5 planes of a snapshot", "a 12² snapshot in a box of 0.3")
def _f05b(ctx):
    return _planes(ctx, 12, 2, 0.3)


@case("F05c-10-cubed", "F5 planes of a snapshot", "a 10³ snapshot in a box of 7")
def _f05c(ctx):
    return _planes(ctx, 10, 3, 7.0)


# =================================================================== finding 6 (and 12)
def _glass_entry_edit(ctx, edit):
    cache = ctx.dir / "cache"
    s = ctx.write("g.toml", glass_spec(cache, h_over_lambda="[0.2]", estimator='["standard"]'))
    ctx.must(ctx.sph("run", s, "-o", ctx.dir / "first.h5", "--quiet"), "first run")
    (entry,) = [p for p in cache.glob("glass-*.h5") if ".checkpoint" not in p.name]
    truth = next(iter(records(ctx.dir / "first.h5").values()))["metrics"]
    edit(entry)
    p = ctx.sph("run", s, "-o", ctx.dir / "second.h5")

    def check(p):
        if "rebuilding it" not in p.err:
            return "the edited entry was not rebuilt: " + first_line(p.err)
        rec = next(iter(records(ctx.dir / "second.h5").values()))["metrics"]
        for key in ("relax_settled", "relax_steps", "relax_cached"):
            if rec[key] != (0.0 if key == "relax_cached" else truth[key]):
                return f"recorded {key} = {rec[key]} (the real relaxation: {truth[key]})"
        return None
    return accepted(p, check)


def _edit_info(entry):
    with h5py.File(entry, "r+") as f:
        info = json.loads(f.attrs["info"])
        f.attrs["info"] = json.dumps(info | {"settled": True, "steps": 50})


@case("F06a-glass-info-edited", "F6 glass cache",
      "edit a glass cache entry's info (settled = True, steps = 50) and run again")
def _f06a(ctx):
    return _glass_entry_edit(ctx, _edit_info)


@case("F06b-glass-history-edited", "F6 glass cache", "edit an entry's history")
def _f06b(ctx):
    def edit(entry):
        with h5py.File(entry, "r+") as f:
            f["history"][0, 0] = 12345.0
    return _glass_entry_edit(ctx, edit)


@case("F06c-glass-positions-edited", "F6 glass cache", "flip a coordinate of an entry")
def _f06c(ctx):
    def edit(entry):
        with h5py.File(entry, "r+") as f:
            f["positions"][0, 0] = f["positions"][0, 0] + 0.25
    return _glass_entry_edit(ctx, edit)


@case("F06d-glass-garbage", "F6 glass cache", "replace an entry by bytes that are not HDF5")
def _f06d(ctx):
    return _glass_entry_edit(ctx, lambda entry: entry.write_bytes(b"not a glass\n" * 50))


@case("F06e-glass-key-edited", "F6 glass cache", "edit an entry's key attribute")
def _f06e(ctx):
    def edit(entry):
        with h5py.File(entry, "r+") as f:
            key = json.loads(f.attrs["key"])
            key["seed"] = 99
            f.attrs["key"] = json.dumps(key)
    return _glass_entry_edit(ctx, edit)


@case("F12b-glass-entry-directory", "F12 tracebacks",
      "a glass cache entry replaced by a directory: refused naming it")
def _f12b(ctx):
    cache = ctx.dir / "cache"
    s = ctx.write("g.toml", glass_spec(cache, h_over_lambda="[0.2]", estimator='["standard"]'))
    ctx.must(ctx.sph("run", s, "-o", ctx.dir / "first.h5", "--quiet"), "first run")
    (entry,) = [p for p in cache.glob("glass-*.h5") if ".checkpoint" not in p.name]
    entry.unlink()
    entry.mkdir()
    return refused(ctx.sph("run", s, "-o", ctx.dir / "second.h5", "--quiet"), entry.name,
                   "not a regular file")


# =================================================================== finding 7
@case("F07a-cold-warm-bits", "F7 cold and warm runs",
      "an rk1 campaign (Wendland C4, σ/Δx 0 and 0.1) run cold (empty NUMBA_CACHE_DIR and "
      "SPHSTUDY_PASS_CACHE) and warm: the same bits in every row", serial=True)
def _f07a(ctx):
    s = ctx.write("rk1.toml", spec("rk1", 3, kernel='["wendland_c4"]',
                                   sigma_over_dx="[0.0, 0.1]", estimator='["rk1", "corrected"]'))
    env = {"NUMBA_CACHE_DIR": str(ctx.dir / "numba"),
           "SPHSTUDY_PASS_CACHE": str(ctx.dir / "passes"), "XDG_CACHE_HOME": str(ctx.dir / "xdg")}
    ctx.must(ctx.sph("run", s, "-o", ctx.dir / "cold.h5", "--quiet", env=env, timeout=600),
             "cold run")
    p = ctx.sph("run", s, "-o", ctx.dir / "warm.h5", "--quiet", env=env)
    keys = ("l2", "linf", "l2_smoothing", "l2_discretisation", "l2_relative")

    def check(p):
        cold, warm = metrics(ctx.dir / "cold.h5", keys), metrics(ctx.dir / "warm.h5", keys)
        differ = [c for c in cold if cold[c] != warm.get(c)]
        if len(cold) != 8 or differ:
            return f"{len(differ)} of {len(cold)} rows differ between the cold and the warm run"
        return None
    return accepted(p, check)


# =================================================================== finding 8
def _figures(where, along="h_over_lambda"):
    def check(p):
        missing = [n for n in (f"convergence_{along}.png", "work_precision.png")
                   if not (where / n).exists()]
        return f"figures not written: {missing}" if missing else None
    return check


@case("F08a-plot-file", "F8 file and glass views", "sphstudy plot on a file-scene result")
def _f08a(ctx):
    _, result = fx_file()
    return accepted(ctx.sph("plot", result, "-o", ctx.dir / "figs", "--formats", "png"),
                    _figures(ctx.dir / "figs"))


@case("F08b-plot-glass", "F8 file and glass views", "sphstudy plot on a glass-scene result")
def _f08b(ctx):
    _, result = fx_glass()
    return accepted(ctx.sph("plot", result, "-o", ctx.dir / "figs", "--formats", "png"),
                    _figures(ctx.dir / "figs"))


@case("F08c-wp-file", "F8 file and glass views", "reduce --work-precision on a file result")
def _f08c(ctx):
    _, result = fx_file()
    return accepted(ctx.sph("reduce", result, "--work-precision"),
                    lambda p: no_none(p) or (None if "scene file" in p.out else
                                             "no work-precision block of scene file"))


@case("F08d-recommend-file", "F8 file and glass views",
      "reduce --recommend --target-error 1e-2 on a file result")
def _f08d(ctx):
    _, result = fx_file()
    return accepted(ctx.sph("reduce", result, "--recommend", "--target-error", "1e-2"), no_none)


@case("F08e-wp-glass", "F8 file and glass views", "reduce --work-precision on a glass result")
def _f08e(ctx):
    _, result = fx_glass()
    return accepted(ctx.sph("reduce", result, "--work-precision"), no_none)


@case("F08f-recommend-glass", "F8 file and glass views",
      "reduce --recommend --target-error 1e-2 on a glass result")
def _f08f(ctx):
    _, result = fx_glass()
    return accepted(ctx.sph("reduce", result, "--recommend", "--target-error", "1e-2"), no_none)


@case("F08g-run-glass-lattice", "F8 file and glass views",
      'run a campaign of scene = ["glass", "lattice"]: it prints its closing table')
def _f08g(ctx):
    s = ctx.write("gl.toml", glass_spec(ctx.dir / "cache", scenes='["glass", "lattice"]',
                                        h_over_lambda="[0.1]"))
    p = ctx.sph("run", s, "-o", ctx.dir / "gl.h5")
    return accepted(p, lambda p: no_none(p) or (None if "results: " in p.out and
                                                 "L2 error along" in p.out else
                                                 "no closing table"))


@case("F08h-plot-glass-lattice", "F8 file and glass views",
      "plot a glass + lattice + file result along σ/Δx and along h/λ")
def _f08h(ctx):
    snap = fx_snap()
    extra = (f'[scene.glass]\ncache = "{ctx.dir / "cache"}"\nmax_steps = 40\ncheck_every = 10\n'
             f'[scene.file]\npath = "{snap}"\n')
    s = ctx.write("mix.toml", spec("mix", 2, extra, scene='["file", "glass", "lattice"]',
                                   sigma_over_dx="[0.0, 0.1]"))
    out = ctx.dir / "mix.h5"
    ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run of the mixed campaign")
    ctx.must(ctx.sph("plot", out, "-o", ctx.dir / "a", "--formats", "png", "--along",
                     "sigma_over_dx"), "plot along σ/Δx")
    return accepted(ctx.sph("plot", out, "-o", ctx.dir / "b", "--formats", "png",
                            "--panels", "scene"), _figures(ctx.dir / "b"))


@case("F08i-reduce-file-csv", "F8 file and glass views", "reduce --format csv of a file result")
def _f08i(ctx):
    _, result = fx_file()
    return accepted(ctx.sph("reduce", result, "--format", "csv"), no_none)


@case("F08j-reduce-glass-tex", "F8 file and glass views", "reduce --format tex of a glass result")
def _f08j(ctx):
    _, result = fx_glass()
    return accepted(ctx.sph("reduce", result, "--format", "tex"), no_none)


@case("F08k-reduce-glass-json-by-scene", "F8 file and glass views",
      "reduce --format json --by scene,kernel of a glass result: valid JSON")
def _f08k(ctx):
    _, result = fx_glass()

    def check(p):
        try:
            json.loads(p.out)
        except ValueError as exc:
            return f"not JSON: {exc}"
        return None
    return accepted(ctx.sph("reduce", result, "--format", "json", "--by", "scene,kernel"),
                    check)


# =================================================================== finding 9 and 13 (API)
@case("F09a-api-open-axis", "F9 API open axis",
      "estimate(..., box=[1, 1, 1], periodic=[True, False, True])")
def _f09a(ctx):
    p = ctx.api("""
        r = sphstudy.estimate(P, H, V, box=[1, 1, 1], periodic=[True, False, True],
                              gradients=["standard"])
        w = sphstudy.estimate(P, H, V, box=1.0, gradients=["standard"])
        y = P[:, 1]
        inner = (y > 2 * H) & (y < 1 - 2 * H)
        diff = np.abs(r.gradients["standard"] - w.gradients["standard"])
        out["max_inner_diff"] = float(diff[inner].max())
        out["fewer_at_faces"] = bool(np.all(r.neighbours[~inner] <= w.neighbours[~inner]))
        out["some_fewer"] = bool(np.any(r.neighbours < w.neighbours))
    """)
    return api_ok(p, lambda d: None if d["max_inner_diff"] < 1e-10 and d["fewer_at_faces"]
                  and d["some_fewer"] else f"open axis not as expected: {d}")


@case("F09b-api-all-open", "F9 API open axis", "estimate(..., box=[1, 1, 1], periodic=False)")
def _f09b(ctx):
    p = ctx.api("""
        r = sphstudy.estimate(P, H, V, box=[1, 1, 1], periodic=False, gradients=["corrected"])
        out["finite"] = bool(np.isfinite(r.gradients["corrected"]).all())
    """)
    return api_ok(p, lambda d: None if d["finite"] else "non-finite gradients")


@case("F09c-api-2d-open", "F9 API open axis", "2D, box=[1, 2], periodic=[False, True]")
def _f09c(ctx):
    p = ctx.api("""
        Q = lattice(2, 16) * np.array([1.0, 2.0])
        r = sphstudy.estimate(Q, 1.3 / 16, np.sin(np.pi * Q[:, 1]), box=[1, 2],
                              periodic=[False, True], gradients=["standard"])
        out["n"] = int(r.gradients["standard"].shape[0])
    """)
    return api_ok(p, lambda d: None if d["n"] == 256 else f"{d}")


API_REFUSALS = [
    ("F13c-api-zero-particles", "estimate of zero particles",
     "sphstudy.estimate(np.zeros((0, 3)), H, np.zeros(0), box=1.0)", ("positions",)),
    ("F13d-api-gradients-string", 'gradients="corrected" as a string',
     'sphstudy.estimate(P, H, V, box=1.0, gradients="corrected")', ("gradients",)),
    ("F13e-api-2d-3-sided-box", "2D positions with a 3-sided box",
     "sphstudy.estimate(lattice(2), H, V[:64], box=[1, 1, 1])", ("box",)),
    ("F13f-api-periodic-length", "periodic of the wrong length",
     "sphstudy.estimate(P, H, V, box=1.0, periodic=[True, False])", ("periodic",)),
    ("F13g-api-tiny-h", "h = 1e-9", "sphstudy.estimate(P, 1e-9, V, box=1.0)", ("h",)),
    ("F13h-api-periodic-yes", 'periodic="yes"',
     'sphstudy.estimate(P, H, V, box=1.0, periodic="yes")', ("periodic",)),
    ("F13i-api-laplacians-string", 'laplacians="brookshaw" as a string',
     'sphstudy.estimate(P, H, V, box=1.0, laplacians="brookshaw")', ("laplacians",)),
    ("N-api-nan-positions", "a NaN position",
     "Q = P.copy(); Q[3, 1] = np.nan\nsphstudy.estimate(Q, H, V, box=1.0)", ("positions",)),
    ("N-api-values-length", "values of the wrong length",
     "sphstudy.estimate(P, H, V[:10], box=1.0)", ("values",)),
    ("N-api-kernel-unknown", 'kernel="nope"',
     'sphstudy.estimate(P, H, V, box=1.0, kernel="nope")', ("nope",)),
    ("N-api-negative-h", "h = -0.1", "sphstudy.estimate(P, -0.1, V, box=1.0)", ("h",)),
    ("N-api-gradient-unknown", 'gradients=["nope"]',
     'sphstudy.estimate(P, H, V, box=1.0, gradients=["nope"])', ("nope",)),
    ("N-api-h-length", "h of the wrong length",
     "sphstudy.estimate(P, np.full(7, H), V, box=1.0)", ("h",)),
    ("N-api-volumes-negative", "negative volumes",
     "sphstudy.estimate(P, H, V, box=1.0, volumes=-np.ones(len(P)))", ("volumes",)),
    ("N-api-outside-box", "a particle outside the periodic box",
     "Q = P.copy(); Q[0, 0] = 1.5\nsphstudy.estimate(Q, H, V, box=1.0)", (("box", "positions"),)),
    ("N-api-huge-h", "h of half the box", "sphstudy.estimate(P, 0.6, V, box=1.0)", ("h", "box")),
    ("N-api-positions-1d-array", "positions as a flat array",
     "sphstudy.estimate(P[:, 0], H, V, box=1.0)", ("positions",)),
    ("N-api-precision", 'precision="float16"',
     'sphstudy.estimate(P, H, V, box=1.0, precision="float16")', ("precision",)),
    ("N-api-exact-gradient-shape", "exact_gradient of the wrong shape",
     "sphstudy.estimate(P, H, V, box=1.0, exact_gradient=np.zeros((5, 3)))", ("exact_gradient",)),
    ("N-api-string-values", "values given as a string",
     'sphstudy.estimate(P, H, "abc", box=1.0)', ("values",)),
    ("N-api-box-negative", "box = -1", "sphstudy.estimate(P, H, V, box=-1.0)", ("box",)),
    ("N-api-load-text", "sphstudy.load of a text file",
     'open("t.txt", "w").write("x\\n"); sphstudy.load("t.txt")', ("t.txt",)),
    ("N-api-load-missing", "sphstudy.load of a missing file",
     'sphstudy.load("missing.h5")', ("missing.h5",)),
]


def _api_refusal(snippet, names):
    def fn(ctx):
        return api_refused(ctx.api(snippet), *names)
    return fn


for _ident, _what, _snippet, _names_ in API_REFUSALS:
    _cat = "F13 API arguments" if _ident.startswith("F13") else "new: API"
    case(_ident, _cat, _what)(_api_refusal(_snippet, _names_))


@case("F13j-api-validate-empty", "F13 API arguments",
      "validate_snapshot of a snapshot of no particles")
def _f13j(ctx):
    path = snapshot(ctx.dir / "empty.h5", positions=np.zeros((0, 3)), h=np.zeros(0), dim=3)
    return api_refused(ctx.api(f"""
        from sphstudy.particles.snapshots import validate_snapshot
        validate_snapshot({str(path)!r})
    """), "empty.h5")


@case("N-api-estimate-ok", "new: API", "the README's estimate example (positive control)")
def _n_api_ok(ctx):
    p = ctx.api("""
        rng = np.random.default_rng(1)
        box = np.array([1.0, 2.0, 0.5]); shape = (12, 24, 6)
        dx = box / np.array(shape)
        grid = np.stack(np.meshgrid(*[np.arange(m) * d for m, d in zip(shape, dx)],
                                    indexing="ij"), axis=-1).reshape(-1, 3)
        pos = (grid + rng.normal(0, 0.05 * dx[0], grid.shape)) % box
        k = 2 * np.pi * np.array([1.0, 0.5, 2.0])
        r = sphstudy.estimate(pos, 1.3 * dx[0], np.sin(pos @ k), box=box, kernel="wendland_c2",
                              gradients=("standard", "corrected"),
                              exact_gradient=np.cos(pos @ k)[:, None] * k)
        out["l2"] = r.norms["corrected"]["l2_relative"]
    """)
    return api_ok(p, lambda d: None if 0 < d["l2"] < 1 else f"l2_relative {d['l2']}")


# =================================================================== finding 10
def _out_refused(ctx, args, option, path, *more, quick=None):
    before = tree(ctx.dir)
    return unchanged(refused(ctx.sph(*args, timeout=90 if quick else TIMEOUT), option,
                             Path(path).name, *more, quick=quick), before, ctx.dir)


@case("F10a-report-o-file", "F10 output paths",
      "report --quick -o <a file>: refused within seconds", serial=True)
def _f10a(ctx):
    b = blocker(ctx)
    return _out_refused(ctx, ["report", "--quick", "-o", b, "--results", ctx.dir / "res"],
                        "-o/--output", b, quick=20)


@case("F10b-report-o-sys", "F10 output paths",
      "report --quick -o /sys/sphstudy-report (unwritable): refused within seconds", serial=True)
def _f10b(ctx):
    return _out_refused(ctx, ["report", "--quick", "-o", "/sys/sphstudy-report", "--results",
                              ctx.dir / "res"], "-o/--output", "/sys", quick=20)


@case("F10c-report-results-proc", "F10 output paths",
      "report --quick --results /proc/sphstudy-results: refused within seconds", serial=True)
def _f10c(ctx):
    return _out_refused(ctx, ["report", "--quick", "-o", ctx.dir / "rep", "--results",
                              "/proc/sphstudy-results"], "--results", "/proc", quick=20)


@case("F10d-report-results-under-file", "F10 output paths",
      "report --quick --results <file>/sub: refused within seconds", serial=True)
def _f10d(ctx):
    b = blocker(ctx)
    return _out_refused(ctx, ["report", "--quick", "-o", ctx.dir / "rep", "--results",
                              b / "sub"], "--results", b, quick=20)


def _simple_out(ident, what, make):
    @case(ident, "F10 output paths", what)
    def fn(ctx):
        args, option, path = make(ctx)
        return _out_refused(ctx, args, option, path)
    return fn


_simple_out("F10e-reduce-o-uncreatable", "reduce -o <file>/sub/t.md",
            lambda c: (["reduce", fx_tiny()[1], "-o", blocker(c) / "sub" / "t.md"],
                       "-o/--output", "notes.txt"))
_simple_out("F10f-reduce-o-directory", "reduce -o <an existing directory>",
            lambda c: (["reduce", fx_tiny()[1], "-o", c.dir], "-o/--output", c.dir))
_simple_out("F10g-plot-o-uncreatable", "plot -o <file>/sub",
            lambda c: (["plot", fx_tiny()[1], "-o", blocker(c) / "sub"], "-o/--output",
                       "notes.txt"))
_simple_out("F10h-plot-o-file", "plot -o <an existing file>",
            lambda c: (["plot", fx_tiny()[1], "-o", blocker(c)], "-o/--output", "notes.txt"))
_simple_out("F10i-merge-o-uncreatable", "merge -o <file>/sub/m.h5",
            lambda c: (["merge", fx_tiny()[1], "-o", blocker(c) / "sub" / "m.h5"],
                       "-o/--output", "notes.txt"))
_simple_out("F10j-case-dump-uncreatable", "case --dump <file>/sub/d.npz",
            lambda c: (["case", "--dim", "1", "--dump", blocker(c) / "sub" / "d.npz"],
                       "--dump", "notes.txt"))
_simple_out("F10k-copy-unwritable", "campaigns copy demo /sys",
            lambda c: (["campaigns", "copy", "demo", "/sys"], "DIR", "/sys"))
_simple_out("F10l-copy-uncreatable", "campaigns copy demo <file>/sub",
            lambda c: (["campaigns", "copy", "demo", blocker(c) / "sub"], "DIR", "notes.txt"))
_simple_out("F10m-copy-onto-file", "campaigns copy demo <a file>",
            lambda c: (["campaigns", "copy", "demo", blocker(c)], "DIR", "notes.txt"))
_simple_out("F10o-plot-o-proc", "plot -o /proc/sphstudy-figs",
            lambda c: (["plot", fx_tiny()[1], "-o", "/proc/sphstudy-figs"], "-o/--output",
                       "/proc"))
_simple_out("F10p-merge-o-sys", "merge -o /sys/m.h5",
            lambda c: (["merge", fx_tiny()[1], "-o", "/sys/m.h5"], "-o/--output", "/sys"))
_simple_out("F10q-case-dump-proc", "case --dump /proc/d.npz",
            lambda c: (["case", "--dim", "1", "--dump", "/proc/d.npz"], "--dump", "/proc"))
_simple_out("F10r-reduce-o-sys", "reduce -o /sys/t.md",
            lambda c: (["reduce", fx_tiny()[1], "-o", "/sys/t.md"], "-o/--output", "/sys"))
_simple_out("F10s-merge-o-directory", "merge -o <an existing directory>",
            lambda c: (["merge", fx_tiny()[1], "-o", c.dir], "-o/--output", c.dir))


@case("F10n-reduce-o-result", "F10 output paths",
      "reduce -o <an HDF5 result>: refused, the result kept")
def _f10n(ctx):
    _, result = fx_tiny()
    copy = ctx.dir / "keep.h5"
    shutil.copyfile(result, copy)
    return _out_refused(ctx, ["reduce", copy, "-o", copy], "-o/--output", copy, "HDF5")


@case("F10t-plot-o-then-reduce", "F10 output paths",
      "plot -o into a new nested directory (positive control): figures written")
def _f10t(ctx):
    _, result = fx_tiny()
    where = ctx.dir / "a" / "b" / "figs"
    return accepted(ctx.sph("plot", result, "-o", where, "--formats", "png"), _figures(where))


# =================================================================== finding 11
def _phantom_damaged(ctx, damage):
    if not have_sarracen():
        raise Stop(Outcome("clean", "skipped: sarracen is not importable"))
    raw = fx_phantom_bytes()
    bad = raw[: len(raw) // 2] if damage == "truncated" else (
        raw[:40] + np.random.default_rng(4).integers(0, 256, 400, dtype=np.uint8).tobytes())
    return ctx.write("bad.dump", bad)


@case("F11a-phantom-truncated-plan", "F11 Phantom dumps",
      "plan a file campaign on a truncated Phantom dump")
def _f11a(ctx):
    path = _phantom_damaged(ctx, "truncated")
    return plan_refused(ctx, file_spec(path, dim=3), "bad.dump")


@case("F11b-phantom-garbage-run", "F11 Phantom dumps",
      "run a file campaign on the Phantom magic followed by garbage")
def _f11b(ctx):
    path = _phantom_damaged(ctx, "garbage")
    return run_refused(ctx, file_spec(path, dim=3), "bad.dump")


@case("F11c-phantom-truncated-info", "F11 Phantom dumps",
      "snapshot_info of a truncated Phantom dump")
def _f11c(ctx):
    path = _phantom_damaged(ctx, "truncated")
    return api_refused(ctx.api(f"""
        from sphstudy.particles.snapshots import snapshot_info
        snapshot_info({str(path)!r})
    """), "bad.dump")


@case("F11d-phantom-garbage-validate", "F11 Phantom dumps",
      "validate_snapshot of the Phantom magic followed by garbage")
def _f11d(ctx):
    path = _phantom_damaged(ctx, "garbage")
    return api_refused(ctx.api(f"""
        from sphstudy.particles.snapshots import validate_snapshot
        validate_snapshot({str(path)!r})
    """), "bad.dump")


@case("F11e-phantom-ok", "F11 Phantom dumps",
      "run a file campaign on a good Phantom dump (positive control)")
def _f11e(ctx):
    if not have_sarracen():
        return Outcome("clean", "skipped: sarracen is not importable")
    path = ctx.write("ok.dump", fx_phantom_bytes())
    s = ctx.write("p.toml", file_spec(path, dim=3, estimator='["standard"]'))
    out = ctx.dir / "p.h5"
    return accepted(ctx.sph("run", s, "-o", out, "--quiet"), lambda p: complete_problem(out, 1))


@case("F11f-phantom-empty-after-magic", "F11 Phantom dumps",
      "a Phantom dump cut right after its first record")
def _f11f(ctx):
    if not have_sarracen():
        return Outcome("clean", "skipped: sarracen is not importable")
    path = ctx.write("bad.dump", fx_phantom_bytes()[:40])
    return plan_refused(ctx, file_spec(path, dim=3), "bad.dump")


# =================================================================== finding 12
@case("F12a-plot-panels-nonsense", "F12 tracebacks", "plot --panels nonsense")
def _f12a(ctx):
    _, result = fx_tiny()
    out = refused(ctx.sph("plot", result, "-o", ctx.dir / "figs", "--panels", "nonsense"),
                  "--panels", "nonsense", "allowed")
    if out.kind == "clean" and (ctx.dir / "figs").exists() and any((ctx.dir / "figs").iterdir()):
        return Outcome("wrong", "refused after drawing figures", out.proc)
    return out


def _full(ctx, args, *names, check=None, mpi=0):
    with open("/dev/full", "w") as full:
        p = ctx.mpi(mpi, *args, stdout=full) if mpi else ctx.sph(*args, stdout=full)
    # under mpiexec the launcher, not a rank, writes to the full device: any non-zero status
    outcome = refused(p, "cannot write to standard output", "No space left", *names,
                      code=None if mpi else 1)
    if check and outcome.kind in ("clean", "unclear"):
        problem = check()
        if problem:
            return Outcome("wrong", f"{problem}; {outcome.note}", p)
        if outcome.kind != "clean":
            outcome.note += " (the results are complete on disk)"
    return outcome


@case("F12c-reduce-dev-full", "F12 full stdout", "reduce with stdout on /dev/full")
def _f12c(ctx):
    return _full(ctx, ["reduce", fx_tiny()[1]])


@case("F12d-plan-dev-full", "F12 full stdout", "plan with stdout on /dev/full")
def _f12d(ctx):
    return _full(ctx, ["plan", fx_tiny()[0]])


@case("F12e-run-dev-full", "F12 full stdout",
      "run with stdout on /dev/full: status 1, one line, the results complete on disk")
def _f12e(ctx):
    out = ctx.dir / "full.h5"
    return _full(ctx, ["run", fx_tiny()[0], "-o", out, "--quiet"], "full.h5",
                 check=lambda: complete_problem(out, 4))


@case("F12f-run-2-ranks-dev-full", "F12 full stdout", "mpiexec -n 2 run, stdout on /dev/full")
def _f12f(ctx):
    out = ctx.dir / "full.h5"
    return _full(ctx, ["run", fx_tiny()[0], "-o", out, "--quiet"], "full.h5", mpi=2,
                 check=lambda: complete_problem(out, 4))


@case("N-theory-dev-full", "new: full stdout", "theory with stdout on /dev/full")
def _n_theory_full(ctx):
    return _full(ctx, ["theory"])


@case("N-campaigns-list-dev-full", "new: full stdout", "campaigns list, stdout on /dev/full")
def _n_list_full(ctx):
    return _full(ctx, ["campaigns", "list"])


@case("N-case-dev-full", "new: full stdout", "case --dim 1, stdout on /dev/full")
def _n_case_full(ctx):
    return _full(ctx, ["case", "--dim", "1"])


@case("N-reduce-json-dev-full", "new: full stdout", "reduce --format json, stdout /dev/full")
def _n_reduce_json_full(ctx):
    return _full(ctx, ["reduce", fx_tiny()[1], "--format", "json"])


@case("N-submit-dev-full", "new: full stdout", "submit --dry-run, stdout on /dev/full")
def _n_submit_full(ctx):
    return _full(ctx, ["submit", fx_tiny()[0], "--dry-run", "-o", ctx.dir / "s.h5"])


@case("N-reduce-closed-pipe", "new: closed pipe",
      "reduce into a pipe whose reader is gone: status 0 (a view), no traceback")
def _n_reduce_pipe(ctx):
    r, w = os.pipe()
    os.close(r)
    with os.fdopen(w, "w") as wf:
        p = ctx.sph("reduce", fx_tiny()[1], stdout=wf)
    return accepted(p, lambda p: None if not p.err.strip() else "said: " + first_line(p.err))


@case("N-run-closed-pipe", "new: closed pipe",
      "run into a pipe whose reader is gone: non-zero status, every case kept")
def _n_run_pipe(ctx):
    r, w = os.pipe()
    os.close(r)
    out = ctx.dir / "p.h5"
    with os.fdopen(w, "w") as wf:
        p = ctx.sph("run", fx_tiny()[0], "-o", out, "--quiet", stdout=wf)
    if p.timed_out:
        return Outcome("hang", "no answer", p)
    if _tb(p):
        return Outcome("traceback", _tb(p), p)
    if p.rc == 0:
        return Outcome("wrong", "a run whose table never arrived says success", p)
    problem = complete_problem(out, 4)
    return Outcome("wrong", problem, p) if problem else Outcome("clean", f"exit {p.rc}", p)


# =================================================================== finding 13 and 14: snapshots
@case("F13a-empty-snapshot-plan", "F13 snapshots", "plan a file campaign on zero particles")
def _f13a(ctx):
    path = snapshot(ctx.dir / "empty.h5", positions=np.zeros((0, 3)), h=np.zeros(0), dim=3)
    return plan_refused(ctx, file_spec(path, dim=3), "empty.h5", "no gas")


@case("F13b-empty-snapshot-run", "F13 snapshots", "run a file campaign on zero particles")
def _f13b(ctx):
    path = snapshot(ctx.dir / "empty.h5", positions=np.zeros((0, 2)), h=np.zeros(0), dim=2)
    return run_refused(ctx, file_spec(path), "empty.h5")


@case("F14a-boxsize-string", "F14 snapshots", "a SWIFT-like snapshot whose BoxSize is a string")
def _f14a(ctx):
    path = swift_like(ctx.dir / "box.hdf5", box=np.bytes_("big"))
    return plan_refused(ctx, file_spec(path, dim=3), "box.hdf5", "BoxSize")


@case("F14b-swapped-nan", "F14 snapshots",
      "a snapshot swapped in the compile window for one with NaN coordinates")
def _f14b(ctx):
    snap = snapshot(ctx.dir / "particles.h5", seed=1)
    pos = lattice_positions(12, 2, 1.0, 0.1, 9)
    pos[5, 0] = np.nan
    other = snapshot(ctx.dir / "nan.h5", positions=pos, side=12)
    s = ctx.write("f.toml", file_spec(snap))
    return refused(swap_run(ctx, other, snap, s, ctx.dir / "out.h5"), "particles.h5")


@case("F14c-spec-not-utf8", "F14 specs", "a spec saved as Latin-1")
def _f14c(ctx):
    path = ctx.write("latin1.toml", spec().replace("[grid]", "# café\n[grid]").encode("latin-1"))
    return refused(ctx.sph("plan", path), "latin1.toml", "UTF-8")


@case("F14d-rank-grid-abc", "F14 options", "case --rank-grid abc")
def _f14d(ctx):
    return refused(ctx.sph("case", "--rank-grid", "abc"), "--rank-grid", "abc")


@case("F14e-rank-grid-short", "F14 options", "case --dim 3 --rank-grid 2,1")
def _f14e(ctx):
    return refused(ctx.sph("case", "--dim", "3", "--rank-grid", "2,1"), "--rank-grid")


@case("F14f-rank-grid-zero", "F14 options", "case --dim 1 --rank-grid 0")
def _f14f(ctx):
    return refused(ctx.sph("case", "--dim", "1", "--rank-grid", "0"), "--rank-grid")


@case("F14g-boxsize-string-info", "F14 snapshots", "snapshot_info of a string BoxSize")
def _f14g(ctx):
    path = swift_like(ctx.dir / "box.hdf5", box=np.bytes_("big"))
    return api_refused(ctx.api(f"""
        from sphstudy.particles.snapshots import snapshot_info
        snapshot_info({str(path)!r})
    """), "box.hdf5", "BoxSize")


@case("F14h-gadget-boxsize-string", "F14 snapshots", "a GADGET snapshot whose BoxSize is text")
def _f14h(ctx):
    path = gadget(ctx.dir / "g.hdf5", header={"BoxSize": np.bytes_("2.0 Mpc")})
    return plan_refused(ctx, file_spec(path, dim=3), "g.hdf5", "BoxSize")


# =================================================================== finding 15
@case("F15a-unused-scene-table", "F15 specs", "[scene.glass] keys in a lattice campaign")
def _f15a(ctx):
    return plan_refused(ctx, spec(extra="[scene.glass]\nmax_steps = 50\n"), "[scene.glass]")


@case("F15b-name-non-ascii", "F15 specs", 'campaign name "café"')
def _f15b(ctx):
    return plan_refused(ctx, spec(name="café"), "campaign.name")


@case("F15c-name-quote", "F15 specs", "campaign name with a quote")
def _f15c(ctx):
    return plan_refused(ctx, spec(name='a\\"b'), "campaign.name")


@case("F15d-name-path", "F15 specs", 'campaign name "../up"')
def _f15d(ctx):
    return plan_refused(ctx, spec(name="../up"), "campaign.name")


def sbatch_words(line: str) -> list:
    """The words sbatch reads from an ``#SBATCH`` line (Slurm's src/sbatch/opt.c,
    ``_get_argument``): whitespace ends a word unless quoted (' or "), a backslash escapes
    the next character, an unquoted ``#`` ends the line."""
    rest, words = line[len("#SBATCH"):], []
    while rest := rest.lstrip():
        word, quote, escape, j = [], None, False, 0
        while j < len(rest) and (quote or not rest[j].isspace()):
            c, j = rest[j], j + 1
            if escape:
                escape = False
            elif c == "\\":
                escape = True
                continue
            elif c == "#" and not quote:
                return words + ["".join(word)] if word else words
            elif quote and c == quote:
                quote = None
                continue
            elif not quote and c in "\"'":
                quote = c
                continue
            word.append(c)
        words.append("".join(word))
        rest = rest[j:]
    return words


@case("F15e-sbatch-output-spaces", "F15 submit",
      "submit --dry-run -o 'my runs #1 100%/x.h5': #SBATCH --output reads back as one word")
def _f15e(ctx):
    folder = ctx.dir / "my runs #1 100%"
    p = ctx.sph("submit", fx_tiny()[0], "--dry-run", "-o", folder / "x.h5")

    def check(p):
        lines = [ln for ln in p.out.splitlines() if ln.startswith("#SBATCH --output")]
        if not lines:
            return "no #SBATCH --output line"
        words = sbatch_words(lines[0])
        want = f"--output={str(folder).replace('%', '%%')}/x.slurm/"
        if len(words) != 1 or not words[0].startswith(want):
            return f"sbatch would read {words} from {lines[0]!r}"
        return None
    return accepted(p, check)


@case("F15f-partition-injection", "F15 submit", "submit --partition $'comp\\n#SBATCH --wrap=id'")
def _f15f(ctx):
    p = ctx.sph("submit", fx_tiny()[0], "--dry-run", "-o", ctx.dir / "x.h5", "--partition",
                "comp\n#SBATCH --wrap=id")
    out = refused(p, "--partition")
    if out.kind == "clean" and "--wrap" in p.out:
        return Outcome("wrong", "the injected line was printed", p)
    return out


# one refused option value each: (id, category, what, command, arguments after the spec,
# the option the one line must name); submit's run with --dry-run, so nothing is submitted
_OPTION_REFUSALS = [
    ("F15g-launch-mpi-none", "F15 submit", 'submit --launch "srun --mpi=none"', "submit",
     ("--launch", "srun --mpi=none"), "--launch"),
    ("F15h-time-factor-nan", "F15 submit", "submit --time-factor nan", "submit",
     ("--time-factor", "nan"), "--time-factor"),
    ("F15i-min-time-huge", "F15 submit", "submit --min-time 100000000", "submit",
     ("--min-time", "100000000"), "--min-time"),
    ("F15j-memory-budget-negative", "F15 options", "run --memory-budget-gib -1", "run",
     ("--memory-budget-gib", "-1"), "--memory-budget-gib"),
    ("F15k-memory-budget-nan", "F15 options", "run --memory-budget-gib nan", "run",
     ("--memory-budget-gib", "nan"), "--memory-budget-gib"),
    ("F15l-account-carriage-return", "F15 submit", "submit --account $'p1\\r'", "submit",
     ("--account", "p1\r"), "--account"),
    ("F15m-time-factor-negative", "F15 submit", "submit --time-factor -2", "submit",
     ("--time-factor", "-2"), "--time-factor"),
    ("F15n-plan-memory-inf", "F15 options", "plan --memory-budget-gib inf", "plan",
     ("--memory-budget-gib", "inf"), "--memory-budget-gib"),
    ("F15o-launch-newline", "F15 submit", "submit --launch $'srun --mpi=pmi2\\n'", "submit",
     ("--launch", "srun --mpi=pmi2\n"), "--launch"),
]


def _option_refusal(command, arguments, option):
    def run(ctx):
        output = {"submit": ("--dry-run", "-o", ctx.dir / "x.h5"),
                  "run": ("-o", ctx.dir / "x.h5")}.get(command, ())
        return refused(ctx.sph(command, fx_tiny()[0], *output, *arguments), option)
    return run


for _ident, _category, _what, _command, _arguments, _option in _OPTION_REFUSALS:
    case(_ident, _category, _what)(_option_refusal(_command, _arguments, _option))


@case("F15p-sbatch-job-name", "F15 submit",
      "submit --dry-run of a good spec: the #SBATCH --job-name is the campaign name")
def _f15p(ctx):
    p = ctx.sph("submit", fx_tiny()[0], "--dry-run", "-o", ctx.dir / "x.h5")
    return accepted(p, lambda p: None if re.search(r"^#SBATCH --job-name=\S*tiny", p.out, re.M)
                    else "no #SBATCH --job-name=…tiny line")


# =================================================================== finding 16
def _flip(journal: Path, line: int) -> None:
    lines = journal.read_bytes().split(b"\n")
    raw = bytearray(lines[line - 1])
    mid = len(raw) // 2
    raw[mid:mid + 3] = bytes(b ^ 0xFF for b in raw[mid:mid + 3])
    lines[line - 1] = bytes(raw)
    journal.write_bytes(b"\n".join(lines))


def _damaged_copy(ctx):
    s, result = fx_tiny()
    out = ctx.dir / "damaged.h5"
    shutil.copyfile(result, out)
    journal = Path(f"{out}.journal")
    shutil.copyfile(f"{result}.journal", journal)
    case_id = json.loads(journal.read_bytes().split(b"\n")[2])["case_id"]
    _flip(journal, 3)
    return s, result, out, journal, case_id


@case("F16a-journal-flipped", "F16 journal",
      "a journal with bytes flipped mid-file: names the line, its case and the way on")
def _f16a(ctx):
    s, _, out, journal, case_id = _damaged_copy(ctx)
    damaged = journal.read_bytes()
    outcome = refused(ctx.sph("run", s, "-o", out), "line 3", case_id,
                      "--drop-corrupt-journal-lines")
    if outcome.kind == "clean" and journal.read_bytes() != damaged:
        return Outcome("wrong", "the refusal changed the journal", outcome.proc)
    return outcome


@case("F16b-journal-drop-lines", "F16 journal",
      "the same with --drop-corrupt-journal-lines: the lost case taken back, nothing lost")
def _f16b(ctx):
    s, result, out, _, case_id = _damaged_copy(ctx)
    p = ctx.sph("run", s, "-o", out, "--drop-corrupt-journal-lines")

    def check(p):
        if case_id not in p.err or "dropped 1 corrupt journal line" not in p.err:
            return "does not say which line it dropped: " + first_line(p.err)
        if metrics(out) != metrics(result):
            return "the results differ from the undamaged file"
        return None
    return accepted(p, check)


@case("F16c-journal-alone-flipped", "F16 journal",
      "a journal alone (no result file) with its header damaged")
def _f16c(ctx):
    s, result = fx_tiny()
    out = ctx.dir / "alone.h5"
    journal = Path(f"{out}.journal")
    shutil.copyfile(f"{result}.journal", journal)
    _flip(journal, 1)
    return refused(ctx.sph("run", s, "-o", out), "line 1", "corrupt")


def _flag_text(ctx, positions, h, name):
    snap = snapshot(ctx.dir / name, positions=positions, h=h, dim=2)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "r.h5"
    p = ctx.sph("run", s, "-o", out)
    if p.rc != 0:
        return either(p, (name,))
    return accepted(ctx.sph("reduce", out), lambda q: (
        "seed None in the table" if "seed None" in q.out else no_none(q)
        or (None if "⚠ fallback" in q.out else "no fallback flag in the table")))


@case("F16d-coincident-flag", "F16 flags",
      "a snapshot of 16 coincident particles: the fallback flag names no 'seed None'")
def _f16d(ctx):
    return _flag_text(ctx, np.full((16, 2), 0.5), np.full(16, 0.1), "coincident.h5")


@case("F16e-single-particle-flag", "F16 flags",
      "a snapshot of one particle: refused naming the file, or a flag without 'seed None'")
def _f16e(ctx):
    return _flag_text(ctx, np.full((1, 2), 0.5), np.full(1, 0.3), "single.h5")


@case("F16f-run-o-empty", "F16 options", 'run -o "": refused, nothing written')
def _f16f(ctx):
    before = tree(ctx.dir)
    return unchanged(refused(ctx.sph("run", fx_tiny()[0], "-o", ""), "-o/--output"), before,
                     ctx.dir)


@case("F16g-reduce-o-empty", "F16 options", 'reduce -o ""')
def _f16g(ctx):
    return refused(ctx.sph("reduce", fx_tiny()[1], "-o", ""), "-o/--output")


@case("F16h-plot-o-blank", "F16 options", 'plot -o " "')
def _f16h(ctx):
    return refused(ctx.sph("plot", fx_tiny()[1], "-o", " "), "-o/--output")


@case("F16i-merge-o-empty", "F16 options", 'merge -o ""')
def _f16i(ctx):
    return refused(ctx.sph("merge", fx_tiny()[1], "-o", ""), "-o/--output")


@case("F16j-case-dump-empty", "F16 options", 'case --dump ""')
def _f16j(ctx):
    return refused(ctx.sph("case", "--dim", "1", "--dump", ""), "--dump")


# =================================================================== before: broken snapshots
SNAPSHOT_REFUSALS = [
    ("B-snap-missing", "a snapshot path that does not exist", None, "missing.h5"),
    ("B-snap-text", "a text file as snapshot", b"positions, h\n1, 2\n", "snap.h5"),
    ("B-snap-zero-bytes", "a snapshot of 0 bytes", b"", "snap.h5"),
]


def _snap_refusal(content, name):
    def fn(ctx):
        path = ctx.dir / name if content is None else ctx.write(name, content)
        return plan_refused(ctx, file_spec(path), name)
    return fn


for _ident, _what, _content, _nm in SNAPSHOT_REFUSALS:
    _cat = "new: snapshots" if "zero-bytes" in _ident else "before: broken snapshots"
    case(_ident, _cat, _what)(_snap_refusal(_content, _nm))


@case("B-snap-truncated-hdf5", "before: broken snapshots", "an HDF5 snapshot cut in half")
def _b_snap_trunc(ctx):
    path = snapshot(ctx.dir / "cut.h5")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return plan_refused(ctx, file_spec(path), "cut.h5")


def _snap_layout(ident, what, build, *names, dim=2, category="before: broken snapshots"):
    @case(ident, category, what)
    def fn(ctx):
        path = build(ctx)
        return plan_refused(ctx, file_spec(path, dim=dim), path.name, *names)
    return fn


def _sph_file(ctx, name, **arrays):
    path = ctx.dir / name
    with h5py.File(path, "w") as f:
        f.attrs["sphstudy_snapshot"] = 1
        f.attrs["dim"] = 2
        f.attrs["box"] = np.array([1.0, 1.0])
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
    return path


_POS = lattice_positions(8, 2, 1.0, 0.1, 1)
_snap_layout("B-snap-no-h", "a snapshot without h",
             lambda c: _sph_file(c, "noh.h5", positions=_POS), "h")
_snap_layout("B-snap-nan", "a NaN coordinate",
             lambda c: _sph_file(c, "nan.h5", positions=np.where(np.arange(128).reshape(64, 2)
                                                                  == 7, np.nan, _POS),
                                 h=np.full(64, 0.16)), "positions")
_snap_layout("B-snap-outside", "a position outside the box",
             lambda c: _sph_file(c, "out.h5", positions=_POS + np.array([[0.0, 0.0]] * 63
                                                                         + [[3.0, 0.0]]),
                                 h=np.full(64, 0.16)), "positions")
_snap_layout("B-snap-negative-h", "a negative h",
             lambda c: _sph_file(c, "negh.h5", positions=_POS,
                                 h=np.where(np.arange(64) == 3, -0.1, 0.16)), "h")
_snap_layout("B-snap-h-length", "h shorter than positions",
             lambda c: _sph_file(c, "hlen.h5", positions=_POS, h=np.full(10, 0.16)), "h")
_snap_layout("B-snap-gadget-count", "GADGET NumPart_ThisFile that does not match the arrays",
             lambda c: gadget(c.dir / "count.hdf5", header={
                 "NumPart_ThisFile": np.array([65, 0, 0, 0, 0, 0], dtype=np.int32)}),
             dim=3)
_snap_layout("B-snap-gadget-multifile", "one part of a multi-file GADGET snapshot",
             lambda c: gadget(c.dir / "part.0.hdf5", header={"NumFilesPerSnapshot": 2}), dim=3)
_snap_layout("B-snap-gadget-no-h", "GADGET without SmoothingLength",
             lambda c: gadget(c.dir / "noh.hdf5", change=lambda a: {"SmoothingLength": None}),
             "SmoothingLength", dim=3)
_snap_layout("B-snap-unknown-hdf5", "an HDF5 file of no known layout",
             lambda c: _h5_foo(c.dir / "foo.h5"))
_snap_layout("N-snap-h-zero", "every h zero",
             lambda c: _sph_file(c, "h0.h5", positions=_POS, h=np.zeros(64)), "h",
             category="new: snapshots")
_snap_layout("N-snap-h-inf", "an infinite h",
             lambda c: _sph_file(c, "hinf.h5", positions=_POS,
                                 h=np.where(np.arange(64) == 0, np.inf, 0.16)), "h",
             category="new: snapshots")
_snap_layout("N-snap-3d-in-2d-campaign", "a 3D snapshot in a dim = 2 campaign",
             lambda c: snapshot(c.dir / "three.h5", side=5, dim=3), "dim",
             category="new: snapshots")


def _h5_foo(path):
    with h5py.File(path, "w") as f:
        f.create_dataset("foo", data=np.arange(3))
    return path


@case("B-snap-directory", "before: broken snapshots", "a directory as the snapshot path")
def _b_snap_dir(ctx):
    (ctx.dir / "snapdir").mkdir()
    return plan_refused(ctx, file_spec(ctx.dir / "snapdir"), "snapdir")


@case("B-snap-format-unknown", "before: broken snapshots", '[scene.file] format = "nope"')
def _b_snap_format(ctx):
    return plan_refused(ctx, file_spec(fx_snap(), extra='format = "nope"'), "format", "nope")


@case("B-snap-box-negative", "before: broken snapshots", "[scene.file] box = [-1.0, 1.0]")
def _b_snap_box(ctx):
    return plan_refused(ctx, file_spec(fx_snap(), extra="box = [-1.0, 1.0]"), "box")


@case("B-snap-no-path", "before: broken snapshots", "[scene.file] without path")
def _b_snap_nopath(ctx):
    text = spec("f", 2, "[scene.file]\nformat = \"auto\"\n", scene='["file"]', dx_over_h=None,
                sigma_over_dx=None)
    return plan_refused(ctx, text, "path")


# =================================================================== before: bad specs
SPEC_REFUSALS = [
    ("B-spec-toml-syntax", "a TOML syntax error", "[campaign\nname = 'x'\n", ("s.toml", "TOML")),
    ("B-spec-unknown-campaign-key", "an unknown [campaign] key",
     spec(campaign="colour = 'red'"), ("colour",)),
    ("B-spec-unknown-axis", "an unknown grid axis", spec(wobble="[1]"), ("wobble",)),
    ("B-spec-unknown-kernel", "an unknown kernel", spec(kernel='["cubik"]'), ("cubik",)),
    ("B-spec-unknown-estimator", "an unknown estimator", spec(estimator='["best"]'), ("best",)),
    ("B-spec-dim-4", "dim = 4", spec(dim=4), ("dim",)),
    ("B-spec-string-for-list", 'kernel = "cubic" (not a list)', spec(kernel='"cubic"'),
     ("kernel",)),
    ("B-spec-empty-list", "h_over_lambda = []", spec(h_over_lambda="[]"), ("h_over_lambda",)),
    ("B-spec-no-grid", "no [grid] table", "[campaign]\nname = 'x'\n", ("grid",)),
    ("B-spec-negative-dx", "dx_over_h = [-0.5]", spec(dx_over_h="[-0.5]"), ("dx_over_h",)),
    ("B-spec-zero-h-over-lambda", "h_over_lambda = [0.0]", spec(h_over_lambda="[0.0]"),
     ("h_over_lambda",)),
    ("B-spec-negative-sigma", "sigma_over_dx = [-0.1]", spec(sigma_over_dx="[-0.1]"),
     ("sigma_over_dx",)),
    ("B-spec-float-seed", "seed = [0.5]", spec(seed="[0.5]"), ("seed",)),
    ("B-spec-zip-and-grid", "an axis both zipped and in [grid]",
     spec(extra='[[zip]]\naxes = ["dx_over_h", "seed"]\nvalues = [[0.7, 0]]\n'), ("dx_over_h",)),
    ("B-spec-exclude-unknown", "[[exclude]] of an unknown key",
     spec(extra="[[exclude]]\nflavour = 1\n"), ("flavour",)),
    ("B-spec-precision", 'precision = "float16"', spec(campaign='precision = "float16"'),
     ("precision",)),
    ("B-spec-direction-zero", "direction = [0, 0]", spec(campaign="direction = [0, 0]"),
     ("direction",)),
    ("B-spec-too-many-particles", "h_over_lambda = [1e-4] in 3D: over max_particles",
     spec(dim=3, h_over_lambda="[0.0001]"), ("particles",)),
    ("B-spec-couple-rule", "[[couple]] with rule = 'exp'",
     spec(extra='[[couple]]\naxis = "dx_over_h"\nof = "h_over_lambda"\nrule = "exp"\n'
                'coefficient = 0.9\nreference = 0.1\nexponent = 0.1\n', dx_over_h=None),
     ("rule", "exp")),
    ("B-spec-timing", 'timing = "sometimes"', spec(campaign='timing = "sometimes"'), ("timing",)),
    ("B-spec-operators", 'operators = ["curl"]', spec(campaign='operators = ["curl"]'), ("curl",)),
    ("B-spec-test-function", 'test_function = "cosine"', spec(campaign='test_function = "cosine"'),
     ("test_function",)),
    ("B-spec-volume", 'volume = ["guessed"]', spec(volume='["guessed"]'), ("guessed",)),
    ("B-spec-no-name", "[campaign] without name", spec().replace('name = "tiny"\n', ""), ("name",)),
    ("B-spec-h-rule", 'h_rule = ["magic"]', spec(h_rule='["magic"]'), ("magic",)),
    ("B-spec-scene-unknown", 'scene = ["ocean"]', spec(scene='["ocean"]'), ("ocean",)),
    ("B-spec-gradh-scene-h", "standard_gradh with h_rule scene",
     spec(estimator='["standard_gradh"]'), ("standard_gradh",)),
    ("B-spec-free-surface-direction", "free_surface with the wave across the open axis",
     spec(scene='["free_surface"]', campaign="direction = [0, 1]"), ("direction",)),
    ("N-spec-nan", "dx_over_h = [nan]", spec(dx_over_h="[nan]"), ("dx_over_h",)),
    ("N-spec-inf", "h_over_lambda = [inf]", spec(h_over_lambda="[inf]"), ("h_over_lambda",)),
    ("N-spec-negative-inf-sigma", "sigma_over_dx = [-inf]", spec(sigma_over_dx="[-inf]"),
     ("sigma_over_dx",)),
    ("N-spec-huge-grid", "h_over_lambda = [1e-6] in 3D (10^18 particles)",
     spec(dim=3, h_over_lambda="[1e-6]"), ("particles",)),
    ("N-spec-seed-negative", "seed = [-1]", spec(seed="[-1]"), ("seed",)),
    ("N-spec-amplitude-zero", "amplitude = 0.0", spec(campaign="amplitude = 0.0"), ("amplitude",)),
    ("N-spec-gaussian-kappa", "gaussian_kappa = -3.0", spec(campaign="gaussian_kappa = -3.0"),
     ("gaussian_kappa",)),
    ("N-spec-max-particles-zero", "max_particles = 0", spec(campaign="max_particles = 0"),
     ("max_particles",)),
    ("N-spec-h-tolerance-nan", "h_tolerance = nan", spec(campaign="h_tolerance = nan"),
     ("h_tolerance",)),
    ("N-spec-sigma-huge", "sigma_over_dx = [1e6]", spec(sigma_over_dx="[1e6]"),
     ("sigma_over_dx",)),
    ("N-spec-dx-huge", "dx_over_h = [100.0]", spec(dx_over_h="[100.0]"), ("dx_over_h",)),
    ("N-spec-duplicate-value", "h_over_lambda = [0.1, 0.1]", spec(h_over_lambda="[0.1, 0.1]"),
     ("h_over_lambda",)),
    ("N-spec-exclude-everything", "an [[exclude]] that leaves no case",
     spec(extra='[[exclude]]\nkernel = "cubic"\n'), (("case", "exclude"),)),
    ("N-spec-empty-file", "an empty spec file", "", (("s.toml", "[campaign]"),)),
    ("N-spec-binary", "a spec of random bytes",
     bytes(np.random.default_rng(2).integers(0, 256, 300, dtype=np.uint8)), ("s.toml",)),
    ("N-spec-dim-string", 'dim = "three"', spec().replace("dim = 2", 'dim = "three"'), ("dim",)),
    ("N-spec-grid-not-table", "grid = 3", "[campaign]\nname = 'x'\ngrid = 3\n", ("grid",)),
    ("N-spec-poly0", 'kernel = ["poly0"]', spec(kernel='["poly0"]'), ("poly0",)),
    ("N-spec-direction-float", "direction = [0.5, 0]", spec(campaign="direction = [0.5, 0]"),
     ("direction",)),
    ("N-spec-grading-on-lattice", "grading = [0.3, 0.6] in a campaign of lattices only",
     spec(grading="[0.3, 0.6]"), ("grading",)),
]


def _spec_refusal(text, names):
    def fn(ctx):
        return plan_refused(ctx, text, *names)
    return fn


for _ident, _what, _text, _nms in SPEC_REFUSALS:
    _cat = "new: specs" if _ident.startswith("N-") else "before: bad specs"
    case(_ident, _cat, _what)(_spec_refusal(_text, _nms))


@case("B-spec-missing-file", "before: bad specs", "plan of a spec that does not exist")
def _b_spec_missing(ctx):
    return refused(ctx.sph("plan", ctx.dir / "nowhere.toml"), "nowhere.toml")


@case("N-spec-is-directory", "new: specs", "run of a directory as the spec")
def _n_spec_dir(ctx):
    (ctx.dir / "spec.toml").mkdir()
    return refused(ctx.sph("run", ctx.dir / "spec.toml", "-o", ctx.dir / "x.h5"), "spec.toml")


@case("B-spec-max-cases", "before: bad specs", "run --max-cases 2 of a 4-case spec")
def _b_max_cases(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", ctx.dir / "x.h5", "--max-cases", "2"),
                   "--max-cases")


@case("B-spec-memory-budget", "before: bad specs", "plan --memory-budget-gib 1e-7")
def _b_memory(ctx):
    return refused(ctx.sph("plan", fx_tiny()[0], "--memory-budget-gib", "1e-7"), "memory")


# =================================================================== before: views
VIEW_REFUSALS = [
    ("B-where-unknown-key", ["--where", "flavour=1"], ("--where", "flavour")),
    ("B-where-no-equals", ["--where", "kernel"], ("--where",)),
    ("B-where-no-match", ["--where", "kernel=quintic"], ("quintic",)),
    ("B-where-bad-number", ["--where", "dx_over_h=abc"], ("dx_over_h", "abc")),
    ("B-by-unknown", ["--by", "nope"], ("--by", "nope")),
    ("B-format-xml", ["--format", "xml"], ("--format", "xml")),
    ("B-along-unknown", ["--along", "time"], ("--along", "time")),
    ("B-metric-unknown", ["--metric", "l3"], ("--metric", "l3")),
    ("B-fit-range-reversed", ["--fit-range", "1:0"], ("--fit-range",)),
    ("B-fit-range-text", ["--fit-range", "abc"], ("--fit-range",)),
    ("B-recommend-no-target", ["--recommend"], ("--target-error",)),
    ("B-target-error-negative", ["--recommend", "--target-error", "-1"], ("--target-error",)),
    ("N-target-error-nan", ["--recommend", "--target-error", "nan"], ("--target-error",)),
    ("N-fit-range-nan", ["--fit-range", "nan:1"], ("--fit-range",)),
    ("N-where-empty-value", ["--where", "kernel="], ("--where",)),
    ("N-along-seed", ["--along", "seed"], ("--along", "seed")),
    ("N-metric-laplacian-absent", ["--metric", "laplacian_brookshaw_l2"], ("laplacian",)),
    ("N-tex-standalone-csv", ["--tex-standalone", "--format", "csv"],
     (("--tex-standalone", "--format"),)),
]


def _view_refusal(args, names, command="reduce"):
    def fn(ctx):
        return refused(ctx.sph(command, fx_tiny()[1], *args, *(
            ["-o", ctx.dir / "figs"] if command == "plot" else [])), *names)
    return fn


for _ident, _args, _nms in VIEW_REFUSALS:
    _cat = "new: views" if _ident.startswith("N-") else "before: bad view options"
    case(_ident, _cat, "reduce " + " ".join(_args))(_view_refusal(_args, _nms))

PLOT_REFUSALS = [
    ("N-plot-kind-unknown", ["--kind", "pie"], ("--kind", "pie")),
    ("B-plot-formats", ["--formats", "bmp"], ("--formats", "bmp")),
    ("B-plot-where-unknown", ["--where", "flavour=1"], ("--where", "flavour")),
    ("B-plot-by-unknown", ["--by", "nope"], ("--by", "nope")),
    ("B-plot-along-unknown", ["--along", "time"], ("--along", "time")),
    ("N-plot-metric-unknown", ["--metric", "l3"], ("--metric", "l3")),
    ("N-plot-where-no-match", ["--panels", "sigma_over_dx", "--where", "sigma_over_dx=7"],
     ("sigma_over_dx",)),
]
for _ident, _args, _nms in PLOT_REFUSALS:
    _cat = "new: views" if _ident.startswith("N-") else "before: bad view options"
    case(_ident, _cat, "plot " + " ".join(_args))(_view_refusal(_args, _nms, "plot"))


@case("B-reduce-ok", "before: views", "reduce --by none --format json (positive control)")
def _b_reduce_ok(ctx):
    def check(p):
        try:
            json.loads(p.out)
        except ValueError as exc:
            return f"not JSON: {exc}"
        return None
    return accepted(ctx.sph("reduce", fx_tiny()[1], "--by", "none", "--format", "json"), check)


@case("B-reduce-missing-file", "before: result files", "reduce of a file that does not exist")
def _b_reduce_missing(ctx):
    return refused(ctx.sph("reduce", ctx.dir / "gone.h5"), "gone.h5")


@case("B-reduce-text-file", "before: result files", "reduce of a text file")
def _b_reduce_text(ctx):
    return refused(ctx.sph("reduce", ctx.write("notes.h5", "not hdf5\n")), "notes.h5")


@case("B-reduce-foreign-hdf5", "before: result files", "reduce of an HDF5 file not sphstudy's")
def _b_reduce_foreign(ctx):
    return refused(ctx.sph("reduce", _h5_foo(ctx.dir / "foo.h5")), "foo.h5")


@case("B-reduce-truncated", "before: result files",
      "reduce of a result cut in half: names it and how it is rebuilt")
def _b_reduce_trunc(ctx):
    _, result = fx_tiny()
    cut = ctx.dir / "cut.h5"
    data = Path(result).read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    return refused(ctx.sph("reduce", cut), "cut.h5")


@case("B-plot-foreign-hdf5", "before: result files", "plot of an HDF5 file not sphstudy's")
def _b_plot_foreign(ctx):
    return refused(ctx.sph("plot", _h5_foo(ctx.dir / "foo.h5"), "-o", ctx.dir / "f"), "foo.h5")


@case("N-reduce-empty-file", "new: result files", "reduce of a 0-byte file")
def _n_reduce_empty(ctx):
    return refused(ctx.sph("reduce", ctx.write("empty.h5", b"")), "empty.h5")


@case("N-reduce-directory", "new: result files", "reduce of a directory")
def _n_reduce_dir(ctx):
    (ctx.dir / "res.h5").mkdir()
    return refused(ctx.sph("reduce", ctx.dir / "res.h5"), "res.h5")


@case("N-reduce-snapshot", "new: result files", "reduce of a snapshot (HDF5, not a result)")
def _n_reduce_snap(ctx):
    return refused(ctx.sph("reduce", fx_snap()), "snap.h5")


@case("B-merge-different-campaigns", "before: result files",
      "merge results of two different campaigns")
def _b_merge_diff(ctx):
    other = ctx.write("other.toml", spec("other"))
    ctx.must(ctx.sph("run", other, "-o", ctx.dir / "other.h5", "--quiet"), "run other")
    return refused(ctx.sph("merge", fx_tiny()[1], ctx.dir / "other.h5", "-o", ctx.dir / "m.h5"),
                   ("other", "tiny", "campaign"))


@case("N-merge-into-input", "new: result files", "merge tiny.h5 -o tiny.h5 (output is an input)")
def _n_merge_self(ctx):
    _, result = fx_tiny()
    copy = ctx.dir / "t.h5"
    shutil.copyfile(result, copy)
    shutil.copyfile(f"{result}.journal", f"{copy}.journal")
    before = metrics(copy)
    p = ctx.sph("merge", copy, "-o", copy)
    return either(p, ("t.h5",), lambda p: None if metrics(copy) == before else
                  "merging a file into itself changed it")


@case("N-merge-ok", "new: result files", "merge of two shards (positive control)")
def _n_merge_ok(ctx):
    s = ctx.write("tiny.toml", spec())
    for i in (0, 1):
        ctx.must(ctx.sph("run", s, "-o", ctx.dir / f"s{i}.h5", "--shard", f"{i}/2", "--quiet"),
                 f"shard {i}")
    out = ctx.dir / "m.h5"
    p = ctx.sph("merge", ctx.dir / "s0.h5", ctx.dir / "s1.h5", "-o", out)
    return accepted(p, lambda p: complete_problem(out, 4))


# =================================================================== before: output safety
@case("B-run-over-text-file", "before: output safety", "run -o <a text file>: refused and kept")
def _b_run_text(ctx):
    target = ctx.write("notes.h5", "precious\n")
    out = refused(ctx.sph("run", fx_tiny()[0], "-o", target), "notes.h5")
    if out.kind == "clean" and target.read_text() != "precious\n":
        return Outcome("wrong", "the file was changed", out.proc)
    return out


@case("B-run-over-foreign-hdf5", "before: output safety", "run -o <an HDF5 file not sphstudy's>")
def _b_run_foreign(ctx):
    target = _h5_foo(ctx.dir / "foo.h5")
    data = target.read_bytes()
    out = refused(ctx.sph("run", fx_tiny()[0], "-o", target), "foo.h5")
    if out.kind == "clean" and target.read_bytes() != data:
        return Outcome("wrong", "the file was changed", out.proc)
    return out


@case("B-run-over-other-campaign", "before: output safety", "run -o <another campaign's result>")
def _b_run_other(ctx):
    _, result = fx_tiny()
    copy = ctx.dir / "tiny.h5"
    shutil.copyfile(result, copy)
    s = ctx.write("other.toml", spec("other"))
    return refused(ctx.sph("run", s, "-o", copy), "tiny.h5", ("tiny", "other"))


@case("B-run-other-settings", "before: output safety",
      "run the same campaign name with another fixed setting on its result")
def _b_run_settings(ctx):
    _, result = fx_tiny()
    copy = ctx.dir / "tiny.h5"
    shutil.copyfile(result, copy)
    s = ctx.write("tiny.toml", spec(campaign="amplitude = 2.0"))
    return refused(ctx.sph("run", s, "-o", copy), "amplitude")


@case("B-run-o-proc", "before: output safety", "run -o /proc/sphstudy.h5")
def _b_run_proc(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", "/proc/sphstudy.h5"), "/proc",
                   "nothing was computed")


@case("B-run-o-sys", "before: output safety", "run -o /sys/sphstudy.h5")
def _b_run_sys(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", "/sys/sphstudy.h5"), "/sys",
                   "nothing was computed")


@case("B-run-o-sys-2-ranks", "before: output safety", "mpiexec -n 2 run -o /sys/sphstudy.h5")
def _b_run_sys2(ctx):
    return refused(ctx.mpi(2, "run", fx_tiny()[0], "-o", "/sys/sphstudy.h5"), "/sys")


@case("B-run-o-under-file", "before: output safety", "run -o <file>/sub/r.h5")
def _b_run_under(ctx):
    b = blocker(ctx)
    return refused(ctx.sph("run", fx_tiny()[0], "-o", b / "sub" / "r.h5"), "notes.txt")


@case("B-run-o-directory", "before: output safety", "run -o <an existing directory>")
def _b_run_dir(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", ctx.dir), ctx.dir.name)


@case("N-run-o-dev-null", "new: output paths", "run -o /dev/null")
def _n_run_devnull(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", "/dev/null"), "/dev/null")


@case("N-run-o-unicode-spaces", "new: output paths",
      "spec and result under 'ünï cødé/with spaces/': the run and reduce work")
def _n_unicode(ctx):
    where = ctx.dir / "ünï cødé" / "with spaces"
    where.mkdir(parents=True)
    s = where / "my spec.toml"
    s.write_text(spec())
    out = where / "résultat 1.h5"
    ctx.must(ctx.sph("run", s, "-o", out, "--quiet"), "run")
    return accepted(ctx.sph("reduce", out), lambda p: None if "L2 error along" in p.out
                    else "no table")


@case("N-run-o-newline-name", "new: output paths", "run -o $'a\\nb.h5' (a newline in the name)")
def _n_newline(ctx):
    out = ctx.dir / "a\nb.h5"
    p = ctx.sph("run", fx_tiny()[0], "-o", out, "--quiet")
    return either(p, ("-o/--output",), lambda p: complete_problem(out, 4))


@case("N-plot-o-unicode", "new: output paths", "plot -o 'figures ü/'")
def _n_plot_unicode(ctx):
    where = ctx.dir / "figures ü"
    return accepted(ctx.sph("plot", fx_tiny()[1], "-o", where, "--formats", "png"),
                    _figures(where))


@case("N-reduce-o-dev-full", "new: output paths", "reduce -o /dev/full")
def _n_reduce_o_full(ctx):
    return refused(ctx.sph("reduce", fx_tiny()[1], "-o", "/dev/full"), "/dev/full")


@case("B-two-runs-one-output", "before: output safety",
      "a second run on an output a run holds: refused at once; the first completes",
      serial=True)
def _b_two_runs(ctx):
    out = ctx.dir / "shared.h5"
    first, _ = background(ctx, [*CLI, "run", fx_slow_spec(), "-o", out, "--quiet"], "first.log")
    try:
        wait_for(lambda: Path(f"{out}.journal").exists(), first, what="the first run starts")
        os.killpg(first.pid, signal.SIGSTOP)
        try:
            p = ctx.sph("run", fx_slow_spec(), "-o", out, timeout=60)
        finally:
            os.killpg(first.pid, signal.SIGCONT)
        rc = finish(first, timeout=240)
    except BaseException:
        os.killpg(first.pid, signal.SIGKILL)
        raise
    outcome = refused(p, "another sphstudy run", quick=15)
    if outcome.kind == "clean":
        if rc != 0:
            return Outcome("wrong", f"the first run ended {rc} after the refusal", p)
        problem = complete_problem(out, SLOW_CASES)
        if problem:
            return Outcome("wrong", problem, p)
    return outcome


# =================================================================== before: signals
def _interrupt(ctx, ranks, how):
    out = ctx.dir / "slow.h5"
    cmd = ([MPIEXEC, "-n", str(ranks)] if ranks > 1 else []) + [*CLI, "run", fx_slow_spec(),
                                                               "-o", out]
    proc, log = background(ctx, cmd, "interrupted.log")
    try:
        wait_for(lambda: journal_cases(out) >= 1, proc, what="the first case is journalled")
        if how == "rank":
            ranks_ = rank_pids(proc.pid)
            os.kill(ranks_[1], signal.SIGKILL)
        elif how == "SIGTERM-launcher":
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, getattr(signal, how))
        rc = finish(proc, timeout=60)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    err = log.read_text(errors="replace")
    stopped = Proc(cmd, rc, "", err, 0.0, 60, rc is None)
    ctx.procs.append(stopped)
    if rc is None:
        return Outcome("hang", f"the run did not stop after {how}", stopped)
    tb_note = None
    if TRACEBACK in err:
        ignored = " (printed as 'Exception ignored')" if "Exception ignored" in err else ""
        tb_note = (f"{_tb(stopped)}{ignored}; the run then ended with exit {rc} after "
                   f"{journal_cases(out)} of {SLOW_CASES} cases")
        if rc == 0 or journal_cases(out) >= SLOW_CASES:  # the signal was lost: nothing to resume
            return Outcome("traceback", tb_note, stopped)
    if rc == 0:
        return Outcome("wrong", f"the run ended 0 after {how}", stopped)
    said = "rerun the same command" in err
    if not tb_note and how.startswith(("SIGINT", "SIGTERM")) and not said:
        return Outcome("unclear", f"no word on how to resume after {how}: "
                       + " | ".join(message_lines(err)[-2:]), stopped)
    kept = journal_cases(out)
    if kept >= SLOW_CASES:
        return Outcome("wrong", f"the run had finished before {how} landed; nothing tested",
                       stopped)
    ref, table = fx_reference(ranks)
    resume = ([MPIEXEC, "-n", str(ranks)] if ranks > 1 else []) + [*CLI, "run", fx_slow_spec(),
                                                                  "-o", out]
    p = ctx.run(resume)

    def check(p):
        if f"{kept} already done" not in p.err:
            return f"the rerun did not reuse the {kept} journalled cases: {first_line(p.err)}"
        problem = complete_problem(out, SLOW_CASES)
        if problem:
            return problem
        if metrics(out) != metrics(ref):
            mine, theirs = metrics(out), metrics(ref)
            differ = sum(mine[c] != theirs.get(c) for c in mine)
            return f"{differ} rows differ in their bits from an uninterrupted run"
        if ctx.must(ctx.sph("reduce", out), "reduce").out != table:
            return "the reduce table differs from an uninterrupted run's"
        return None
    resumed = accepted(p, check)
    if tb_note:  # the stop itself printed a traceback; say how the resume went beside it
        return Outcome("traceback", f"{tb_note}; the resume: {resumed.kind}", stopped)
    return resumed


for _ident, _ranks, _how, _what in [
    ("B-sigint-1-rank", 1, "SIGINT", "SIGINT to a 1-rank run, then resume"),
    ("B-sigterm-1-rank", 1, "SIGTERM", "SIGTERM to a 1-rank run, then resume"),
    ("B-sigint-2-ranks", 2, "SIGINT", "SIGINT to the process group of a 2-rank run (Ctrl-C)"),
    ("B-sigterm-2-ranks", 2, "SIGTERM", "SIGTERM to every process of a 2-rank run (a scheduler)"),
    ("B-sigkill-2-ranks", 2, "SIGKILL", "SIGKILL to every process of a 2-rank run"),
    ("B-killed-rank", 2, "rank", "SIGKILL to rank 1 of a 2-rank run"),
    ("N-sigterm-launcher", 2, "SIGTERM-launcher", "SIGTERM to mpiexec alone"),
]:
    case(_ident, "new: signals" if _ident.startswith("N-") else "before: signals", _what,
         serial=True)(lambda ctx, r=_ranks, h=_how: _interrupt(ctx, r, h))


# =================================================================== new: command-line values
CLI_REFUSALS = [
    ("N-case-dx-nan", ["case", "--dx-over-h", "nan"], ("dx",)),
    ("N-case-hl-negative", ["case", "--h-over-lambda", "-0.1"], ("h",)),
    ("N-case-sigma-inf", ["case", "--sigma-over-dx", "inf"], ("sigma",)),
    ("N-case-dim-4", ["case", "--dim", "4"], ("dim",)),
    ("N-case-kernel-unknown", ["case", "--kernels", "nope"], ("nope",)),
    ("N-case-estimator-unknown", ["case", "--estimators", "nope"], ("nope",)),
    ("N-case-huge", ["case", "--h-over-lambda", "1e-5"], ("particles",)),
    ("N-case-seed-negative", ["case", "--seed", "-1"], ("seed",)),
    ("N-case-laplacians-unknown", ["case", "--laplacians", "nope"], ("nope",)),
    ("N-case-h-rule-unknown", ["case", "--h-rule", "nope"], ("nope",)),
    ("N-case-volume-unknown", ["case", "--volume", "nope"], ("--volume",)),
    ("N-case-ranks-per-case-zero", ["case", "--ranks-per-case", "0"],
     (("--ranks-per-case", "ranks_per_case"),)),
    ("N-theory-dim-0", ["theory", "--dim", "0"], ("dim",)),
    ("N-theory-poly0", ["theory", "--kernel", "poly0"], ("poly0",)),
    ("N-theory-dx-zero", ["theory", "--dx-over-h", "0"], ("dx",)),
    ("N-theory-direction-zero", ["theory", "--direction", "0,0,0"], ("direction",)),
    ("N-theory-hl-nan", ["theory", "--h-over-lambda", "nan"], ("h",)),
    ("N-theory-kappa-nan", ["theory", "--kernel", "gaussian", "--kappa", "nan"], ("kappa",)),
    ("N-theory-direction-text", ["theory", "--direction", "x"], ("direction",)),
    ("N-campaigns-copy-unknown", ["campaigns", "copy", "nonesuch"], ("nonesuch",)),
    ("N-campaigns-copy-no-name", ["campaigns", "copy"], ("NAME",)),
    ("N-bench-n-zero", ["bench", "--n", "0"], ("--n",)),
    ("N-bench-repeat-zero", ["bench", "--n", "8", "--repeat", "0"], ("--repeat",)),
    ("N-unknown-command", ["frobnicate"], ("frobnicate",)),
    ("N-run-no-spec", ["run"], ("spec",)),
    ("N-run-no-output", ["run", "SPEC"], ("-o/--output",)),
    ("N-run-shard-out-of-range", ["run", "SPEC", "-o", "OUT", "--shard", "3/2"], ("--shard",)),
    ("N-run-shard-text", ["run", "SPEC", "-o", "OUT", "--shard", "abc"], ("--shard",)),
    ("N-run-max-cases-zero", ["run", "SPEC", "-o", "OUT", "--max-cases", "0"], ("--max-cases",)),
    ("N-run-ranks-per-case-text", ["run", "SPEC", "-o", "OUT", "--ranks-per-case", "abc"],
     (("--ranks-per-case", "ranks_per_case"),)),
    ("N-plan-simulate-ranks-zero", ["plan", "SPEC", "--simulate", "--ranks", "0"], ("--ranks",)),
    ("N-plan-times-from-missing", ["plan", "SPEC", "--simulate", "--times-from", "gone.h5"],
     ("gone.h5",)),
    ("N-plan-cores-negative", ["plan", "SPEC", "--simulate", "--cores", "-2"], ("--cores",)),
    ("N-submit-array-zero", ["submit", "SPEC", "--dry-run", "-o", "OUT", "--array", "0"],
     ("--array",)),
    ("N-submit-ntasks-negative", ["submit", "SPEC", "--dry-run", "-o", "OUT", "--ntasks", "-1"],
     ("--ntasks",)),
    ("N-submit-templates-missing", ["submit", "SPEC", "--dry-run", "-o", "OUT", "--templates",
                                    "nowhere"], ("nowhere",)),
    ("N-submit-no-sbatch", ["submit", "SPEC", "-o", "OUT", "--sbatch", "no-such-sbatch"],
     ("no-such-sbatch",)),
]


def _cli_refusal(args, names):
    def fn(ctx):
        subs = {"SPEC": str(fx_tiny()[0]) if "SPEC" in args else "",
                "OUT": str(ctx.dir / "x.h5")}
        return refused(ctx.sph(*[subs.get(a, a) for a in args]), *names)
    return fn


for _ident, _args, _nms in CLI_REFUSALS:
    case(_ident, "new: command line", " ".join(_args))(_cli_refusal(_args, _nms))


@case("N-campaigns-copy-twice", "new: command line",
      "campaigns copy demo twice into one directory: the second refused, the first kept")
def _n_copy_twice(ctx):
    ctx.must(ctx.sph("campaigns", "copy", "demo", ctx.dir), "first copy")
    (ctx.dir / "demo.toml").write_text("# mine now\n")
    out = refused(ctx.sph("campaigns", "copy", "demo", ctx.dir), "demo.toml")
    if out.kind == "clean" and (ctx.dir / "demo.toml").read_text() != "# mine now\n":
        return Outcome("wrong", "the copy went over the file", out.proc)
    return out


@case("N-no-arguments", "new: command line", "sphstudy with no arguments")
def _n_no_args(ctx):
    p = ctx.sph()
    if p.rc == 0:
        return accepted(p, lambda p: None if "usage" in (p.out + p.err) else "no usage shown")
    return refused(p, ("COMMAND", "command"))


@case("N-warm-only-missing-spec", "new: command line", "run --warm-only of a missing spec")
def _n_warm_missing(ctx):
    return refused(ctx.sph("run", ctx.dir / "nope.toml", "--warm-only"), "nope.toml")


@case("N-by-duplicate", "new: views", "reduce --by kernel,kernel: as --by kernel")
def _n_by_dup(ctx):
    _, result = fx_tiny()
    once = ctx.must(ctx.sph("reduce", result, "--by", "kernel"), "reduce --by kernel").out
    return either(ctx.sph("reduce", result, "--by", "kernel,kernel"), ("--by",),
                  lambda p: None if p.out == once else "not the table of --by kernel")


@case("N-spec-name-300-submit", "new: specs",
      "submit (sbatch = true) of a campaign named by 300 letters: the scripts' folder name is "
      "too long for the file system")
def _n_name_300(ctx):
    s = ctx.write("long.toml", spec(name="a" * 300))
    p = ctx.sph("submit", s, "--sbatch", "true")
    return either(p, ("name",), lambda p: None)


@case("N-run-o-long-name", "new: output paths", "run -o <a file name of 300 letters>")
def _n_run_long(ctx):
    return refused(ctx.sph("run", fx_tiny()[0], "-o", ctx.dir / ("b" * 300 + ".h5")),
                   "-o/--output")


# Python's KeyboardInterrupt lands wherever the interpreter is: in a weakref callback it is
# printed as ignored and the run goes on, inside a numba function it comes out as a
# SystemError; measured here about 1 time in 10 near a group's end, so the moments are many
SIGINT_MOMENTS = [(n, delay) for n in (2, 4) for delay in (0, 0.02, 0.05, 0.1, 0.2)]


@case("N-sigint-1-rank-repeated", "new: signals",
      f"SIGINT to a 1-rank run at {len(SIGINT_MOMENTS)} moments (0 to 0.2 s after its 2nd "
      "and 4th case; no resume): each stop is 'stopped by interrupt', status 130, no "
      "traceback", serial=True)
def _n_sigint_repeat(ctx):
    bad = []  # (kind, note, proc) of each attempt that did not stop cleanly
    for n, delay in SIGINT_MOMENTS:
        out = ctx.dir / f"slow{n}-{delay}.h5"
        cmd = [*CLI, "run", fx_slow_spec(), "-o", out]
        proc, log = background(ctx, cmd, f"sigint{n}-{delay}.log")
        try:
            wait_for(lambda out=out, n=n: journal_cases(out) >= n, proc,
                     what=f"case {n} is journalled")
            time.sleep(delay)
            os.killpg(proc.pid, signal.SIGINT)
            rc = finish(proc, timeout=60)
        except BaseException:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
        err = log.read_text(errors="replace")
        stopped = Proc(cmd, rc, "", err, 0.0, 60, rc is None)
        when = f"{delay} s after case {n}"
        if rc is None:
            bad.append(("hang", f"{when}: the run did not stop", stopped))
        elif TRACEBACK in err:
            ignored = " printed as 'Exception ignored'" if "Exception ignored" in err else ""
            bad.append(("traceback", f"{when}: {_tb(stopped)}{ignored}, then exit {rc} after "
                        f"{journal_cases(out)} of {SLOW_CASES} cases", stopped))
        elif rc != 130 or "stopped by interrupt" not in err:
            bad.append(("wrong", f"{when}: exit {rc}, " + " | ".join(message_lines(err)[-1:]),
                        stopped))
    if not bad:
        return Outcome("clean", f"{len(SIGINT_MOMENTS)} interrupts, as many clean stops")
    ctx.procs.extend(p for _, _, p in bad)
    worst = next(k for k in ("traceback", "hang", "wrong") if any(b[0] == k for b in bad))
    return Outcome(worst, f"{len(bad)} of {len(SIGINT_MOMENTS)} SIGINTs not a clean stop: "
                   + "; ".join(note for _, note, _ in bad), bad[0][2])


# =================================================================== new: odd particle sets
@case("N-snap-duplicates", "new: snapshots",
      "a snapshot where every particle is doubled: refused naming it, or run with flags")
def _n_snap_dup(ctx):
    pos = lattice_positions(10, 2, 1.0, 0.1, 4)
    pos = np.concatenate([pos, pos])
    snap = snapshot(ctx.dir / "dup.h5", positions=pos, h=np.full(len(pos), 0.13))
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "r.h5"
    p = ctx.sph("run", s, "-o", out)

    def check(p):
        for rec in records(out).values():
            m = rec["metrics"]
            if not np.isfinite(m["l2"]) and rec.get("status", "ok") == "ok":
                return f"a non-finite l2 with status ok ({rec.get('name')})"
        return no_none(p)
    return either(p, ("dup.h5",), check)


@case("N-snap-1d-ok", "new: snapshots", "a 1D snapshot (positive control)")
def _n_snap_1d(ctx):
    pos = lattice_positions(40, 1, 1.0, 0.05, 4)
    snap = snapshot(ctx.dir / "line.h5", positions=pos, h=np.full(40, 1.3 / 40), dim=1)
    s = ctx.write("f.toml", file_spec(snap, dim=1))
    out = ctx.dir / "r.h5"
    return accepted(ctx.sph("run", s, "-o", out, "--quiet"), lambda p: complete_problem(out, 2))


@case("N-snap-h-huge", "new: snapshots", "a snapshot whose h is as large as the box")
def _n_snap_h_huge(ctx):
    snap = snapshot(ctx.dir / "bigh.h5", h_factor=12.0)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "r.h5"
    return either(ctx.sph("run", s, "-o", out, "--quiet"), ("bigh.h5",),
                  lambda p: complete_problem(out, 2))


@case("N-snap-h-tiny", "new: snapshots",
      "a snapshot whose h is 1e-9 of the spacing (no particle has a neighbour): refused "
      "naming h, as sphstudy.estimate refuses it, or every case flagged")
def _n_snap_h_tiny(ctx):
    snap = snapshot(ctx.dir / "tinyh.h5", h_factor=1e-9)
    s = ctx.write("f.toml", file_spec(snap))
    out = ctx.dir / "r.h5"

    def check(p):
        problem = complete_problem(out, 2)
        if problem:
            return problem
        alone = [r["name"] for r in records(out).values()
                 if r.get("status") == "ok" and int(r["neighbours"]["pairs"]) == 0]
        if alone:
            return (f"computed and recorded as status ok with 0 neighbour pairs: {alone} "
                    "(sphstudy.estimate refuses this h: 'no particle has a neighbour')")
        return None
    return either(ctx.sph("run", s, "-o", out, "--quiet"), ("tinyh.h5", "h"), check)


@case("N-case-tiny-1d", "new: command line", "case --dim 1 (positive control)")
def _n_case_ok(ctx):
    return accepted(ctx.sph("case", "--dim", "1", "--h-over-lambda", "0.1,0.05"),
                    lambda p: None if "L2 error along" in p.out else "no table")


@case("N-case-json", "new: command line", "case --dim 1 --format json is JSON")
def _n_case_json(ctx):
    def check(p):
        try:
            json.loads(p.out)
        except ValueError as exc:
            return f"not JSON: {exc}"
        return None
    return accepted(ctx.sph("case", "--dim", "1", "--format", "json"), check)


@case("N-run-force-foreign", "new: output paths",
      "run --force over a text file: replaced by the result (documented)")
def _n_force(ctx):
    target = ctx.write("old.h5", "scratch\n")
    p = ctx.sph("run", fx_tiny()[0], "-o", target, "--force", "--quiet")
    return accepted(p, lambda p: complete_problem(target, 4))


# ------------------------------------------------------------------ running
def run_input(inp: Input) -> tuple[Input, Outcome, Ctx]:
    ctx = Ctx(TRIAL, inp.ident)
    ctx.started = time.perf_counter()
    try:
        outcome = inp.fn(ctx)
    except Stop as exc:
        outcome = exc.outcome
    except Exception as exc:  # noqa: BLE001 - a fault of the trial itself, reported as such
        import traceback

        outcome = Outcome("wrong", f"the trial itself failed: {type(exc).__name__}: {exc}")
        (ctx.dir / "trial-error.txt").write_text(traceback.format_exc())
    ctx.seconds = time.perf_counter() - ctx.started
    return inp, outcome, ctx


def _short(text, root) -> str:
    return text.replace(str(root), "$T").replace("\n", "\\n")


def main(argv=None) -> int:
    global TRIAL
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", metavar="PATTERN",
                        help="run the inputs whose id or category matches (a regular "
                        "expression, or a glob with * or ?)")
    parser.add_argument("--list", action="store_true", help="list the inputs and stop")
    parser.add_argument("--keep", action="store_true", help="keep the temporary directory")
    parser.add_argument("--jobs", type=int, default=2, help="inputs at a time (default 2)")
    args = parser.parse_args(argv)

    chosen = INPUTS
    if args.only:
        pattern = (re.compile(fnmatch.translate(args.only), re.I) if any(c in args.only for c in
                   "*?") and not re.search(r"[\\^$()|+{}]", args.only)
                   else re.compile(args.only, re.I))
        chosen = [i for i in INPUTS if pattern.search(i.ident) or pattern.search(i.category)]
    if args.list:
        for inp in chosen:
            print(f"{inp.ident:34} {inp.category:26} {inp.what}")
        print(f"{len(chosen)} inputs")
        return 0
    if not chosen:
        print(f"no input matches {args.only!r}", file=sys.stderr)
        return 2
    root = Path(tempfile.mkdtemp(prefix="sphstudy-hostile-"))
    TRIAL = Trial(root)
    print(f"hostile trial of sphstudy ({ROOT}), {len(chosen)} inputs, in {root}", flush=True)
    t0 = time.perf_counter()
    done: list = []
    lock = threading.Lock()

    def report(result):
        inp, outcome, ctx = result
        with lock:
            done.append(result)
            print(f"{inp.ident:34} {inp.category:26} {outcome.kind:9} {ctx.seconds:5.1f}s "
                  f"{_short(outcome.note, root)[:170]}", flush=True)

    try:
        parallel = [i for i in chosen if not i.serial]
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            for future in [pool.submit(run_input, i) for i in parallel]:
                report(future.result())
        for inp in (i for i in chosen if i.serial):
            report(run_input(inp))
    finally:
        if args.keep:
            print(f"kept {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)

    counts = {k: sum(o.kind == k for _, o, _ in done)
              for k in ("clean", "unclear", "traceback", "wrong", "hang")}
    bad = [(i, o, c) for i, o, c in done if o.kind != "clean"]
    if bad:
        print("\nnot clean:")
        for inp, outcome, ctx in sorted(bad, key=lambda r: r[0].ident):
            print(f"- {inp.ident} ({outcome.kind}): {inp.what}")
            print(f"    {_short(outcome.note, root)[:600]}")
            for proc in ctx.procs[-2:]:
                print(f"    ran: {_short(proc.text(), root)}  (exit {proc.rc}, {proc.secs:.1f} s)")
                tail = [ln for ln in proc.err.splitlines() if ln.strip()][-3:]
                for line in tail:
                    print(f"      stderr: {_short(line, root)[:300]}")
    slowest = sorted(done, key=lambda r: -r[2].seconds)[:8]
    print(f"\nran in {time.perf_counter() - t0:.0f} s with --jobs {args.jobs}; slowest: "
          + ", ".join(f"{i.ident} {c.seconds:.0f} s" for i, _, c in slowest))
    print(f"{len(done)} inputs: {counts['clean']} clean, {counts['unclear']} unclear, "
          f"{counts['traceback']} tracebacks, {counts['wrong']} wrong, {counts['hang']} hangs")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
