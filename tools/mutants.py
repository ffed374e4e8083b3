"""Mutation testing of the numerical modules with cosmic-ray (``make mutants``).

    .venv/bin/python tools/mutants.py                 # all 16 modules, ~1.5 hours on 2 cores
    .venv/bin/python tools/mutants.py --modules metrics --sample 20
    .venv/bin/python tools/mutants.py --check-jit     # only the compiled-mutant check

Each module of :data:`MODULES` has a short name (the report's, ``--modules``') and its
file under ``sphstudy/`` (``kernels`` is ``core/kernels.py``); the names are the files'
stems, but for ``lattice``, which is ``core/lattice.py`` (not the scene
``scenes/lattice.py``).  Two were renamed with their files: ``glass`` is ``relaxation``
(``dynamics/relaxation.py``; ``scenes/glass.py`` is the scene) and ``dynamics`` is
``motion`` (``dynamics/motion.py``); an earlier ``mutants/results.json`` that holds the old
names is read under the new ones.  For each module the driver lets cosmic-ray enumerate
its mutants (``cosmic_ray.commands.init``: one work item per operator and occurrence,
stored in ``mutants/<name>.sqlite``), drops the operator pairs listed in :func:`_pointless`,
draws a fixed-seed sample of them, sets aside the ones that
``tools/mutants_equivalent.toml`` declares equivalent, and runs each other one with
cosmic-ray's ``mutate_and_test``: the mutant is written to the source file on disk, the
module's fast tests run in a fresh interpreter (``-x -q -p no:cacheprovider``, a
per-mutant timeout), and the file is put back.  ``mutants/REPORT.md`` gets the counts per
module, the score with the 95% Clopper–Pearson lower bound on the detection rate that the
sample allows, and every survivor's diff.

Numba.  The operators, the pass contract and the lattice (and the passes of smoothing
and motion) are ``@njit(cache=True)`` code, and a mutant must be compiled to count.
Numba's on-disk cache (0.6x) keys a function's index by the sha256 of its file's source
and each entry by the function's own bytecode (``co_code``: not its constants), never by
the functions it calls in other files: a caller whose file is untouched keeps its cached
machine code, with the *original* callee compiled into it (the generated passes of
``sphstudy.core.passes`` call ``contract.finish_target``; they name its module's source
in their text for that reason, but the driver does not rely on it).  A fresh cache per
mutant would be right but costs about 7 minutes of compilation per mutant of
``operators.py`` on this machine.  So each mutant gets a hard-linked copy of a cache
warmed once on the unmutated tree (``mutants/.cache/warm``) from which every entry of
the mutated module and of every module that imports it, directly or through others, is
deleted: exactly those are compiled afresh, from the mutated source.  The import graph
(:func:`_imports`) is read from each file's syntax tree and keyed by dotted name
(``sphstudy.core.lattice``, not ``lattice``: two files share that stem), and a cache
entry is told to its file by its folder as well as its stem (numba files it under
``<folder>_<sha1 of the folder's path>``, :func:`_cache_key`).  Finer than that, by the
call graph of the mutated module (:func:`_call_graph`): only the function that holds the
mutant and its callers are compiled again; the other functions' indexes are stamped with
the mutated file's hash (numba keys an index by its source file's sha256 and an entry by
its own bytecode) and load as before.  A generated pass imports one function of
``contract`` (``finish_target``) and holds the machine code of it and what it calls, no
other: its entries go only for a mutant inside those functions (or outside every
function).  The passes are generated at one path in every run (:data:`PASSES`), since
numba files a module's cache under a hash of its directory.  A mutant of
``operators.py`` then costs 8–30 s (its tests), where every mutant used to cost 2–6
minutes; one of ``contract.py`` that the tests do not stop at once costs ~4 minutes
wherever it lies: the general passes' text carries a digest of the whole contract
module's source (``passes._finishing_digest``), so a mutated contract makes new pass
files, each compiled again.  After each mutant the
file's original modification time is put back too.  ``--check-jit`` runs one deliberate
mutant per module of :data:`JIT_CHECKS` (operators, lattice) through the same scheme
(the tests must fail, or the driver stops), then once more against the whole warm cache
with the file's original stamp restored (it reports what happened: the index's source
hash recompiles the mutated module).
``NUMBA_DISABLE_JIT`` is not used: it changes integer and float semantics and would
test other code than the one that runs.

Score = (killed + timed out + incompetent) / run: equivalent mutants are never run, so
the denominator is the sample less the equivalents; a mutant whose tests hang past the
timeout is detected (as cosmic-ray itself counts it) and listed apart.
"""

from __future__ import annotations

import argparse
import difflib
import fnmatch
import hashlib
import json
import os
import random
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "sphstudy"
OUT = REPO / "mutants"
CACHE = OUT / ".cache"
# the generated passes live at one path in every run: numba files a module's cache under
# a hash of its directory, so passes copied elsewhere would find none of their entries
PASSES = CACHE / "passes"
EQUIVALENT_FILE = REPO / "tools" / "mutants_equivalent.toml"
SEED = 20261215
PYTEST_ARGS = ["-x", "-q", "-p", "no:cacheprovider", "-m", "not slow and not slurm"]


@dataclass
class Module:
    """One mutated module: its short name, its file (relative to ``sphstudy/``), the fast
    tests that are its specification and its sample size.

    ``sample`` is chosen so that each module's mutants take a few minutes, the 16
    together about an hour and a half of mutant runs on this machine's 2 shared cores
    (per-mutant cost: the tests' wall time, plus, for compiled modules, recompiling the
    module and its importers).
    """

    name: str
    path: str
    tests: list[str]
    sample: int
    deselect: list[str] = field(default_factory=list)

    @property
    def file(self) -> Path:
        return PACKAGE / self.path

    @property
    def dotted(self) -> str:
        return _dotted(self.file)


_OPERATORS_TESTS = ["tests/test_operators.py", "tests/test_h_forms.py",
                    "tests/test_nearest_distance_support.py"]  # fmt: skip

MODULES = {
    m.name: m
    for m in [
        Module("kernels", "core/kernels.py",
               ["tests/test_kernels.py", "tests/test_kernel_literature.py"], 60),
        Module("metrics", "core/metrics.py",
               ["tests/test_metrics.py",
                "tests/test_conditioning.py::test_condition_stats_quantiles_within_"
                "one_bin_and_counts_exact", "tests/test_disorder.py::test_quantiles_"
                "are_exact_where_the_extremes_agree_and_within_a_bin_otherwise"], 60),
        Module("lattice", "core/lattice.py", ["tests/test_lattice.py"], 50),
        Module("theory", "core/theory.py", ["tests/test_theory.py"], 20),
        # the command-line test spawns interpreters (25 s of the file's 30); the functions
        # it prints through are tested in process
        Module("reduce", "analysis/reduce.py", ["tests/test_reduce.py"], 30, deselect=[
            "tests/test_reduce.py::test_command_line_writes_each_format_and_refuses_bad_requests"]),
        # the nine below are specified mostly by in-process tests written against their
        # survivors (the second file of each, named by what it checks); the tests that
        # launch mpiexec are left out (seconds each, and the suite may move them to slow)
        Module("rules", "analysis/rules.py",
               ["tests/test_rules.py", "tests/test_rules_thresholds.py"], 25),
        Module("smoothing", "core/smoothing.py",
               ["tests/test_smoothing.py", "tests/test_smoothing_solve.py"], 25,
               deselect=["tests/test_smoothing.py::test_one_and_three_ranks_give_the_same_"
                         "adaptive_h_and_estimates"]),
        # was "dynamics" (sphstudy/dynamics.py)
        Module("motion", "dynamics/motion.py",
               ["tests/test_dynamics.py", "tests/test_dynamics_forces.py"], 25,
               deselect=["tests/test_dynamics.py::test_the_plus_form_conserves_momentum_to_"
                         "round_off_over_100_steps",
                         "tests/test_dynamics.py::test_the_difference_form_does_not_conserve_"
                         "momentum",
                         "tests/test_dynamics.py::test_one_and_three_ranks_give_the_same_"
                         "trajectory_for_20_steps"]),
        # was "glass" (sphstudy/glass.py; scenes/glass.py is the scene): glasses made in
        # process on one rank (test_glass_relaxation)
        Module("relaxation", "dynamics/relaxation.py",
               ["tests/test_glass.py", "tests/test_glass_relaxation.py"], 25,
               deselect=["tests/test_glass.py::test_a_glass_built_twice_from_the_same_key_is_"
                         "identical_and_then_comes_from_the_cache",
                         "tests/test_glass.py::test_a_corrupt_or_unreadable_cache_entry_is_"
                         "rebuilt",
                         "tests/test_glass.py::test_a_killed_relaxation_resumes_from_its_last_"
                         "checkpoint",
                         "tests/test_glass.py::test_the_plus_form_orders_a_random_start_and_the_"
                         "difference_form_does_not"]),
        Module("disorder", "particles/disorder.py",
               ["tests/test_disorder.py", "tests/test_disorder_statistics.py"], 25),
        Module("snapshots", "particles/snapshots.py",
               ["tests/test_snapshots.py", "tests/test_snapshot_conventions.py"], 25),
        # several ranks' exchanges in process, on threads (test_domain_exchange)
        Module("domain", "parallel/domain.py",
               ["tests/test_domain.py", "tests/test_domain_exchange.py"], 25),
        Module("store", "campaign/store.py", ["tests/test_store_guards.py"], 25),
        # the message protocol in process, on threads (test_schedule_protocol)
        Module("schedule", "parallel/schedule.py",
               ["tests/test_schedule.py", "tests/test_schedule_thresholds.py",
                "tests/test_schedule_protocol.py"], 25,
               deselect=["tests/test_schedule.py::test_1_and_3_ranks_give_the_same_file_and_"
                         "every_group_runs_once",
                         "tests/test_schedule.py::test_a_large_box_runs_on_every_rank_and_the_"
                         "small_ones_side_by_side"]),
        # the h forms' dense references are the only fast tests of the variable-h pass's
        # scatter and mean-h branches
        Module("operators", "core/operators.py", _OPERATORS_TESTS, 15),
        # the finishing step, the scratch layout and the need bits, moved out of operators:
        # its tests are the operators', and the passes' (a general pass takes its finishing
        # step from the contract).  Last: each mutant recompiles the general passes
        Module("contract", "core/contract.py", [*_OPERATORS_TESTS, "tests/test_passes.py"],
               10),
    ]
}
# the old names of modules renamed with their files (earlier results.json rows)
RENAMED = {"glass": "relaxation", "dynamics": "motion"}

# One deliberate mutant per compiled module for --check-jit: (function, source line,
# replacement of the same length); the tests must fail when it is compiled.  The same
# length lets the second run restore the file's whole stamp (mtime and size).
JIT_CHECKS = {
    "operators": ("kernel_f_df", "        return e, -2.0 * q * e",
                  "        return e, +2.0 * q * e"),
    "lattice": ("philox4x32", "    for rnd in range(10):", "    for rnd in range( 9):"),
}

_ARITH = {"Add", "Sub", "Mul", "Div", "FloorDiv", "Mod", "Pow"}
_BITS = {"BitAnd", "BitOr", "BitXor", "LShift", "RShift"}


def _pointless(operator: str) -> bool:
    """Operator pairs left out of the sample: they test Python's type errors, not the tests.

    An arithmetic operator turned bitwise (``a * b`` -> ``a << b``) on a float raises
    ``TypeError`` at once, and ``==`` turned ``is`` compares identities of numbers; such
    mutants are "killed" by any test that runs the line and would inflate the score.
    Bitwise operators among themselves (the Philox rounds) stay.
    """
    parts = operator.split("/")[-1].split("_")
    if parts[0] == "ReplaceBinaryOperator":
        src, dst = parts[1], parts[2]
        return src in _ARITH and dst in _BITS
    if parts[0] == "ReplaceComparisonOperator":
        src, dst = parts[1], parts[2]
        return dst in {"Is", "IsNot"} and src not in {"Is", "IsNot"}
    return False


# ------------------------------------------------------------------ numba cache handling
def _dotted(path: Path) -> str:
    """``sphstudy/core/lattice.py`` → ``sphstudy.core.lattice`` (a package by its
    ``__init__.py``: ``sphstudy/core/__init__.py`` → ``sphstudy.core``)."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package_modules() -> dict[str, Path]:
    """Every module of the package, by dotted name."""
    return {_dotted(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(source_file: Path, known) -> dict[str, set[str] | None]:
    """The package's modules that a source file imports, by dotted name, each with the
    names it takes from that module, or None where it takes the module whole.

    Read from the syntax tree, imports inside functions included: ``import
    sphstudy.core.x`` and ``from sphstudy.core import x`` (``x`` a module) take
    ``sphstudy.core.x`` whole, ``from sphstudy.core.x import y, z`` takes ``{y, z}`` of it
    (``from sphstudy.core import y``, ``y`` no module: ``{y}`` of the package
    ``sphstudy.core``); relative imports are resolved against the file's package (a file
    outside the package, a generated pass, has none).  ``known``: the dotted names of the
    package's modules; imports of anything else are left out.  The parent packages that
    an import runs are not counted: the importer takes nothing of theirs.
    """
    import ast

    tree = ast.parse(source_file.read_text())
    try:
        package = _dotted(source_file)
        if source_file.name != "__init__.py":
            package = package.rpartition(".")[0]
    except ValueError:  # outside the package
        package = None
    found: dict[str, set[str] | None] = {}

    def take(module: str, names: set[str] | None) -> None:
        if module not in known:
            return
        if names is None or (module in found and found[module] is None):
            found[module] = None
        else:
            found[module] = found.get(module, set()) | names

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                take(alias.name, None)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                if package is None:
                    continue
                parts = package.split(".")
                anchor = parts[:len(parts) - (node.level - 1)]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for alias in node.names:
                if alias.name == "*":
                    take(base, None)
                elif f"{base}.{alias.name}" in known:  # a submodule
                    take(f"{base}.{alias.name}", None)
                else:
                    take(base, {alias.name})
    return found


def _importers(target: Module, pass_dir: Path, function: str | None = None) -> set[Path]:
    """Files whose compiled code may hold ``target``'s: itself and its importers.

    Transitive over the package, by dotted name.  A generated pass (a file in ``pass_dir``)
    imports named functions of ``target``; it is stale when ``function``, the top-level
    function that holds the mutant, is one of those or one they call (transitively, in
    ``target``), and always when ``function`` is None (a mutant outside every function: a
    constant, an import) or when it takes ``target`` whole or only through another stale
    module.  Its compiled code holds no other code of ``target``'s, so the ~100 passes
    that the operators tests compile (about 5 minutes) are compiled again only for a
    mutant that can reach them.
    """
    files = _package_modules()
    graph = {name: set(_imports(path, files)) for name, path in files.items()}
    stale, grew = {target.dotted}, True
    while grew:
        grew = False
        for name, deps in graph.items():
            if name not in stale and deps & stale:
                stale.add(name)
                grew = True
    result = {files[name] for name in stale}
    calls = _call_graph(target.file.read_text()) if function else {}
    for generated in sorted(pass_dir.glob("*.py")):
        deps = _imports(generated, files)
        if not set(deps) & stale:
            continue
        names = deps.get(target.dotted)
        if function is None or not names or function in _reachable(calls, names):
            result.add(generated)
    return result


def _cache_key(source_file: Path) -> tuple[str, str]:
    """(folder, stem) of a source file's numba cache entries under ``NUMBA_CACHE_DIR``.

    numba (``_CacheLocator.get_suitable_cache_subpath``) files them in a folder named
    ``<folder's name>_<sha1 of its absolute path>`` and names them ``<stem>.<function>-
    <line>.py311.nb[ic]``: ``core/lattice.py`` and ``scenes/lattice.py`` share the stem.
    """
    folder = os.path.dirname(os.path.abspath(source_file))
    digest = hashlib.sha1(folder.encode()).hexdigest()
    return f"{os.path.basename(folder)}_{digest}", source_file.stem


def _call_graph(source: str) -> dict[str, set[str]]:
    """Each top-level function of a module and the names it calls or reads."""
    import ast

    tree = ast.parse(source)
    return {node.name: {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            for node in tree.body if isinstance(node, ast.FunctionDef)}  # fmt: skip


def _reachable(calls: dict[str, set[str]], roots: set[str]) -> set[str]:
    """The top-level functions that ``roots`` reach through the call graph (roots included)."""
    seen, todo = set(), [r for r in roots if r in calls]
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += [c for c in calls[name] if c in calls and c not in seen]
    return seen


def _enclosing_function(source: str, lineno: int) -> str | None:
    """The top-level function whose definition (decorators included) holds line ``lineno``."""
    import ast

    for node in ast.parse(source).body:
        if isinstance(node, ast.FunctionDef):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            if first <= lineno <= node.end_lineno:
                return node.name
    return None


def _mutant_caches(module: Module, scratch: Path, function: str | None = None,
                   mutated_source: str | None = None) -> dict[str, str]:  # fmt: skip
    """Environment for one mutant's test run: warm caches less what the mutant makes stale.

    ``function``: the top-level function that holds the mutant (None if none or unknown);
    ``mutated_source``: the module's text with the mutant.  Given both, the module's own
    entries are deleted only for ``function`` and the functions that call it, directly or
    not (their machine code holds its code); the others' indexes are stamped with the
    mutated file's hash (numba keys a module's index by the sha256 of its source, and each
    entry by its function's bytecode), so they load as they would after a recompilation
    of an unchanged function.  Otherwise every entry of the module goes.
    """
    if scratch.exists():
        shutil.rmtree(scratch)
    warm = CACHE / "warm"
    # numba replaces cache files (write to a temporary name, then os.replace), so links
    # into the warm cache are never written through
    shutil.copytree(warm / "numba", scratch / "numba", copy_function=os.link)
    if PASSES.exists():
        shutil.rmtree(PASSES)  # the previous mutant's, new ones included
    shutil.copytree(warm / "passes", PASSES, copy_function=os.link)
    stale = {_cache_key(f) for f in _importers(module, PASSES, function)}
    own = _cache_key(module.file)
    keep, stamps = set(), None
    if function is not None and mutated_source is not None:
        original = module.file.read_text()
        calls = _call_graph(original)
        keep = {g for g in calls if function not in _reachable(calls, {g})}
        stamps = (hashlib.sha256(original.encode()).digest(),
                  hashlib.sha256(mutated_source.encode()).digest())  # fmt: skip
    for entry in (scratch / "numba").rglob("*.nb[ic]"):
        key = (entry.parent.name, entry.name.split(".")[0])
        if key not in stale:
            continue
        if key == own and _entry_function(entry.name) in keep:
            if entry.suffix == ".nbi" and not _restamp(entry, *stamps):
                entry.unlink()  # an index of other source: let it compile
            continue
        entry.unlink()
    (scratch / "work").mkdir()
    return {"NUMBA_CACHE_DIR": str(scratch / "numba"),
            "SPHSTUDY_PASS_CACHE": str(PASSES)}  # fmt: skip


def _entry_function(name: str) -> str:
    """``operators._fused_pass-431.py311.nbi`` → ``_fused_pass``."""
    return name.split(".")[1].rsplit("-", 1)[0]


def _restamp(index: Path, old: bytes, new: bytes) -> bool:
    """Give a numba index written for source ``old`` (sha256) the stamp ``new``; False
    (and nothing written) when it was not written for ``old``."""
    import pickle

    from numba.core.serialize import dumps

    with open(index, "rb") as f:
        version = pickle.load(f)
        stamp, overloads = pickle.loads(f.read())
    if stamp != old:
        return False
    index.unlink()  # a hard link into the warm cache: write a file of its own
    with open(index, "wb") as f:
        pickle.dump(version, f, protocol=-1)
        f.write(dumps((new, overloads)))
    return True


def _environment(extra: dict[str, str]) -> dict[str, str]:
    env = dict(os.environ)
    env.update(extra)
    # the checkout's own package, whatever the environment's editable install points at
    rest = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *rest])
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _test_command(module: Module) -> str:
    args = [sys.executable, "-m", "pytest", *PYTEST_ARGS, "--rootdir", str(REPO),
            "-c", str(REPO / "pyproject.toml")]  # fmt: skip
    for test in module.deselect:
        args += ["--deselect", test]
    args += [str(REPO / t) for t in module.tests]
    return shlex.join(args)


def _run_tests(module: Module, env_extra: dict[str, str], cwd: Path, timeout: float):
    """(passed, seconds, output) of the module's tests in a fresh interpreter."""
    start = time.perf_counter()
    try:
        proc = subprocess.run(shlex.split(_test_command(module)), env=_environment(env_extra),
                              cwd=cwd, capture_output=True, text=True, timeout=timeout)  # fmt: skip
    except subprocess.TimeoutExpired:
        return False, time.perf_counter() - start, "timeout"
    return proc.returncode == 0, time.perf_counter() - start, proc.stdout + proc.stderr


# ------------------------------------------------------------------ equivalents
def _load_equivalents() -> list[dict]:
    if not EQUIVALENT_FILE.exists():
        return []
    entries = tomllib.loads(EQUIVALENT_FILE.read_text()).get("equivalent", [])
    for e in entries:
        missing = {"module", "operator", "line", "reason"} - set(e)
        if missing:
            raise SystemExit(f"{EQUIVALENT_FILE.name}: an entry lacks {sorted(missing)}: {e}")
    return entries


def _annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """(start, end) (line, character column) of every annotation, if they are never evaluated.

    Under ``from __future__ import annotations`` (PEP 563) annotations stay strings, so a
    mutant inside one (``float | None`` → ``float // None``) cannot change any result.
    """
    import ast

    tree = ast.parse(source)
    future = any(isinstance(n, ast.ImportFrom) and n.module == "__future__"
                 and any(a.name == "annotations" for a in n.names) for n in tree.body)  # fmt: skip
    if not future:
        return []
    lines = source.splitlines()

    def char_col(lineno, byte_col):
        return len(lines[lineno - 1].encode()[:byte_col].decode(errors="ignore"))

    spans = []
    for node in ast.walk(tree):
        notes = []
        if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
            notes.append(node.annotation)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.returns:
            notes.append(node.returns)
        for a in notes:
            spans.append(((a.lineno, char_col(a.lineno, a.col_offset)),
                          (a.end_lineno, char_col(a.end_lineno, a.end_col_offset))))  # fmt: skip
    return spans


def _operator(name: str) -> str:
    return name.split("/")[-1]


def _match_equivalent(entries, module, operator, line, mutated):
    """The entry declaring this mutant equivalent: same module, operator (a glob pattern),
    stripped line (and mutated line when the entry names one, to tell occurrences on a
    line apart)."""
    for e in entries:
        if (e["module"] == module
                and fnmatch.fnmatchcase(_operator(operator), _operator(e["operator"]))
                and e["line"].strip() == line.strip()
                and ("mutant" not in e or e["mutant"].strip() == mutated.strip())
                and ("mutant_any" not in e
                     or mutated.strip() in {m.strip() for m in e["mutant_any"]})):
            return e
    return None


# ------------------------------------------------------------------ one module
@dataclass
class Outcome:
    job_id: str
    operator: str
    occurrence: int
    lineno: int
    line: str
    mutated: str
    diff: str
    status: str  # killed, timeout, survived, equivalent, incompetent, not-run
    seconds: float = 0.0
    reason: str = ""
    output: str = ""


def _mutant_text(source: str, operator_name: str, occurrence: int):
    import cosmic_ray.plugins
    from cosmic_ray.mutating import mutate_code

    operator = cosmic_ray.plugins.get_operator(operator_name)()
    return mutate_code(source, operator, occurrence)


def _sample(module: Module, n: int, seed: int):
    """cosmic-ray's work items for the module, pointless pairs out, a fixed-seed sample."""
    from cosmic_ray.commands.init import init
    from cosmic_ray.work_db import WorkDB, use_db

    db_path = OUT / f"{module.name}.sqlite"
    with use_db(str(db_path), WorkDB.Mode.create) as db:
        init([module.file], db, {})
        items = list(db.work_items)
    total = len(items)
    kept = [i for i in items if not _pointless(i.mutations[0].operator_name)]
    kept.sort(key=lambda i: (i.mutations[0].operator_name, i.mutations[0].occurrence))
    rng = random.Random(f"{seed}:{module.name}")
    return total, len(kept), rng.sample(kept, min(n, len(kept))), db_path


def run_module(module: Module, n: int, seed: int, budget: float, equivalents, log,
               previous=None) -> dict:
    """Run the module's sample; ``previous``: an earlier result of the same source whose
    detected mutants are taken over (``--rerun-survivors``)."""
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    path = module.file
    source = path.read_text()
    digest = hashlib.sha256(source.encode()).hexdigest()
    done = {}
    if previous and previous.get("source_sha256") == digest:
        done = {(o["operator"], o["occurrence"]): o for o in previous["outcomes"]
                if o["status"] in ("killed", "timeout", "incompetent")}  # fmt: skip
    stat = path.stat()
    lines = source.splitlines()
    total, kept, sample, db_path = _sample(module, n, seed)

    # a "mutant" that changes nothing but the file's stamp: the tests must pass with the
    # module recompiled, and its time sets the timeout
    scratch = CACHE / "mutant"
    env = _mutant_caches(module, scratch)
    path.write_text(source)
    ok, base, output = _run_tests(module, env, scratch / "work", timeout=1800)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    if not ok:
        raise SystemExit(f"{module.name}: the unmutated tests fail:\n{output[-3000:]}")
    timeout = 3 * base + 30
    log(f"{module.name}: {total} mutants, {kept} kept, {len(sample)} sampled; "
        f"recompiled baseline {base:.1f} s, timeout {timeout:.0f} s")  # fmt: skip

    notes = _annotation_spans(source)
    outcomes, start = [], time.perf_counter()
    for item in sample:
        spec = item.mutations[0]
        mutated_source = _mutant_text(source, spec.operator_name, spec.occurrence)
        mutated_lines = (mutated_source or source).splitlines()
        lineno = spec.start_pos[0]
        line = lines[lineno - 1]
        mutated = mutated_lines[lineno - 1] if lineno <= len(mutated_lines) else ""
        diff = "".join(difflib.unified_diff(source.splitlines(True),
                                            (mutated_source or source).splitlines(True),
                                            f"a/sphstudy/{module.path}",
                                            f"b/sphstudy/{module.path}",
                                            n=1))  # fmt: skip
        out = Outcome(item.job_id, _operator(spec.operator_name), spec.occurrence, lineno,
                      line, mutated, diff, "not-run")  # fmt: skip
        outcomes.append(out)
        match = _match_equivalent(equivalents, module.name, spec.operator_name, line, mutated)
        if match:
            out.status, out.reason = "equivalent", match["reason"]
            continue
        if any(a <= tuple(spec.start_pos) and tuple(spec.end_pos) <= b for a, b in notes):
            out.status = "equivalent"
            out.reason = ("inside an annotation, never evaluated "
                          "(from __future__ import annotations)")
            continue
        earlier = done.get((out.operator, out.occurrence))
        if earlier:
            out.status, out.seconds, out.output = (earlier["status"], earlier["seconds"],
                                                   earlier["output"])  # fmt: skip
            continue
        if time.perf_counter() - start > budget:
            continue
        env = _mutant_caches(module, scratch, _enclosing_function(source, lineno),
                             mutated_source)  # fmt: skip
        cwd = os.getcwd()
        os.chdir(scratch / "work")  # hypothesis' example database and stray files go here
        saved = {k: os.environ.get(k) for k in _environment(env)}
        os.environ.update(_environment(env))
        t0 = time.perf_counter()
        try:
            result = mutate_and_test(item.mutations, _test_command(module), timeout)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            os.chdir(cwd)
            if path.read_text() != source:  # cosmic-ray restores it; never leave a mutant
                path.write_text(source)
            # the original stamp back: the warm numba cache stays valid for this file
            os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        out.seconds = time.perf_counter() - t0
        if result.worker_outcome != WorkerOutcome.NORMAL:
            out.status = "incompetent"
        elif result.test_outcome == TestOutcome.SURVIVED:
            out.status = "survived"
        elif result.output == "timeout":
            out.status = "timeout"
        else:
            out.status = "killed"
        out.output = (result.output or "")[-1500:]
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            db.set_result(item.job_id, result)
        log(f"  {module.name}:{lineno} {out.operator}: {out.status} ({out.seconds:.1f} s)")
    wall = time.perf_counter() - start
    counts = {s: sum(o.status == s for o in outcomes)
              for s in ("killed", "timeout", "survived", "incompetent", "equivalent", "not-run")}
    scored = counts["killed"] + counts["timeout"] + counts["survived"] + counts["incompetent"]
    detected = counts["killed"] + counts["timeout"] + counts["incompetent"]
    score = detected / scored if scored else None
    return {"module": module.name, "path": module.path, "total": total, "kept": kept,
            "sampled": len(sample),
            "counts": counts, "score": score, "wall_s": wall, "baseline_s": base,
            "timeout_s": timeout, "tests": module.tests, "source_sha256": digest,
            "outcomes": [o.__dict__ for o in outcomes]}  # fmt: skip


# ------------------------------------------------------------------ warm-up and checks
def warm_caches(modules, log) -> None:
    """Compile everything the selected tests need once, from the unmutated tree."""
    env = {"NUMBA_CACHE_DIR": str(CACHE / "warm" / "numba"), "SPHSTUDY_PASS_CACHE": str(PASSES)}
    for sub in ("numba", "passes", "work"):
        (CACHE / "warm" / sub).mkdir(parents=True, exist_ok=True)
    if (CACHE / "warm" / "passes").exists():  # an earlier warm-up's passes, to add to
        shutil.rmtree(PASSES, ignore_errors=True)
        shutil.copytree(CACHE / "warm" / "passes", PASSES)
    for module in modules:
        ok, seconds, output = _run_tests(module, env, CACHE / "warm" / "work", timeout=3600)
        if not ok:
            raise SystemExit(f"{module.name}: the unmutated tests fail:\n{output[-3000:]}")
        log(f"warm cache: {module.name}'s tests pass in {seconds:.1f} s")
    # the pristine copy that each mutant's run starts from
    shutil.copytree(PASSES, CACHE / "warm" / "passes", dirs_exist_ok=True)
    probe = subprocess.run([sys.executable, "-c", "import sphstudy; print(sphstudy.__file__)"],
                           env=_environment(env), capture_output=True, text=True)  # fmt: skip
    if not probe.stdout.strip().startswith(str(PACKAGE)):
        raise SystemExit(f"the tests would import {probe.stdout.strip()}, not {PACKAGE}")


def check_jit(names, log) -> dict[str, str]:
    """The deliberate mutants of :data:`JIT_CHECKS`: killed when compiled, or the driver stops."""
    lines = {}
    for name, (function, old, new) in JIT_CHECKS.items():
        if name not in names:
            continue
        module = MODULES[name]
        path = module.file
        source, stat = path.read_text(), path.stat()
        if source.count(old + "\n") != 1:
            raise SystemExit(f"--check-jit: {old.strip()!r} is not once in {module.path}")
        mutated = source.replace(old + "\n", new + "\n")
        scratch = CACHE / "mutant"
        try:
            env = _mutant_caches(module, scratch, function, mutated)
            path.write_text(mutated)
            ok_fresh, t_fresh, _ = _run_tests(module, env, scratch / "work", 1800)
            # the hazard: the same mutant, the warm cache untouched and the file's stamp
            # (mtime and size) the original's; numba then loads the original machine code
            env = _mutant_caches(module, scratch, function)
            shutil.rmtree(scratch / "numba")
            shutil.copytree(CACHE / "warm" / "numba", scratch / "numba", copy_function=os.link)
            assert len(mutated) == len(source)
            path.write_text(mutated)
            os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            ok_stale, t_stale, _ = _run_tests(module, env, scratch / "work", 1800)
        finally:
            path.write_text(source)
            os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        if ok_fresh:
            raise SystemExit(f"--check-jit: the {function} mutant of {name} survived its "
                             "recompilation: the compiled code is not the mutated source")
        line = (f"`{name}.{function}`: `{old.strip()}` → `{new.strip()}` — killed when "
                f"compiled ({t_fresh:.0f} s)")
        line += (f"; against the whole warm cache with the file's original stamp the tests "
                 f"{'pass (stale machine code)' if ok_stale else 'fail too'} ({t_stale:.0f} s)")
        log("check-jit: " + line)
        lines[name] = line
    return lines


# ------------------------------------------------------------------ report
def _pct(x):
    return "—" if x is None else f"{100 * x:.0f} %"


def clopper_pearson_lower(detected: int, run: int, confidence: float = 0.95) -> float | None:
    """Lower end of the two-sided Clopper–Pearson interval on the detection rate.

    The exact binomial bound: the rate p at which ``detected`` or more of ``run`` would be
    detected with probability (1 − confidence)/2, i.e. the (1 − confidence)/2 quantile of
    Beta(detected, run − detected + 1); 0 when none was detected, None when none ran.
    All ``run`` detected gives ((1 − confidence)/2)^(1/run): 13 of 13 → 75 %.
    """
    if run == 0:
        return None
    if detected == 0:
        return 0.0
    from scipy.stats import beta

    return float(beta.ppf((1 - confidence) / 2, detected, run - detected + 1))


def write_report(results) -> Path:
    """REPORT.md and results.json from each module's latest result (runs of some modules
    keep the others' earlier results; each row names the command that measured it)."""
    md = ["# Mutation testing report", "",
          f"tools/mutants.py (`make mutants`): cosmic-ray mutants of each module, a sample drawn "
          f"with seed {SEED}, run against the module's fast tests.  Score = (killed + timed "
          "out + incompetent) / run; equivalent mutants (tools/mutants_equivalent.toml, and "
          "mutants inside never-evaluated annotations) are set aside before running.  "
          "Lower bound: the 95% Clopper–Pearson interval's lower end on the detection rate "
          "of the module's non-equivalent mutants, from the sample (detected of run).  "
          "Wall: the module's mutant runs, without the one-off cache warm-up.", "",
          "| module | mutants | kept | sampled | killed | timeout | survived | incompetent "
          "| equivalent | not run | score | lower bound | wall | measured by |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in results:
        c = r["counts"]
        detected = c["killed"] + c["timeout"] + c["incompetent"]
        lower = clopper_pearson_lower(detected, detected + c["survived"])
        md.append(f"| {r['module']} (`{r.get('path', '?')}`) | {r['total']} | {r['kept']} | "
                  f"{r['sampled']} | "
                  f"{c['killed']} | {c['timeout']} | {c['survived']} | {c['incompetent']} | "
                  f"{c['equivalent']} | {c['not-run']} | {_pct(r['score'])} | {_pct(lower)} | "
                  f"{r['wall_s'] / 60:.1f} min | `{r.get('command', '?')}`, "
                  f"{r.get('finished', '?')} |")  # fmt: skip
    md += ["", "Tests per module: " + "; ".join(
        f"{r['module']}: {', '.join(r['tests'])} (timeout {r['timeout_s']:.0f} s)"
        for r in results) + "."]  # fmt: skip
    jit_lines = [r["check_jit"] for r in results if r.get("check_jit")]
    if jit_lines:
        md += ["", "## Compiled mutants (--check-jit)", ""] + [f"- {x}" for x in jit_lines]
    md += ["", "## Survivors", ""]
    survivors = [(r["module"], o) for r in results for o in r["outcomes"]
                 if o["status"] == "survived"]  # fmt: skip
    if not survivors:
        md.append("None.")
    for module, o in survivors:
        md += [f"### {module}:{o['lineno']} {o['operator']} (occurrence {o['occurrence']})",
               "", "```diff", o["diff"].rstrip(), "```", ""]
    md += ["", "## Equivalent (not run)", ""]
    for r in results:
        for o in r["outcomes"]:
            if o["status"] == "equivalent":
                md.append(f"- {r['module']}:{o['lineno']} {o['operator']}: `{o['line'].strip()}`"
                          f" → `{o['mutated'].strip()}` — {o['reason']}")
    others = [(r["module"], o) for r in results for o in r["outcomes"]
              if o["status"] == "incompetent"]  # fmt: skip
    if others:
        md += ["", "## Incompetent (the worker failed; counted as detected)", ""]
        md += [f"- {m}:{o['lineno']} {o['operator']}" for m, o in others]
    path = OUT / "REPORT.md"
    path.write_text("\n".join(md) + "\n")
    (OUT / "results.json").write_text(json.dumps(results, indent=1))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", default=",".join(MODULES),
                        help=f"comma-separated, of {', '.join(MODULES)} (default: all)")
    parser.add_argument("--sample", type=int, help="mutants per module (default: each module's)")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--budget", type=float, default=4800.0,
                        help="seconds of mutant runs in all; each module gets its share")
    parser.add_argument("--check-jit", action="store_true", help="only the compiled-mutant check")
    parser.add_argument("--no-check-jit", action="store_true")
    parser.add_argument("--rerun-survivors", action="store_true",
                        help="the same samples; take over the mutants that mutants/results.json "
                             "records as detected (for an unchanged module) and run the rest")
    args = parser.parse_args(argv)
    names = args.modules.split(",")
    unknown = set(names) - set(MODULES)
    if unknown:
        renamed = {n: RENAMED[n] for n in sorted(unknown) if n in RENAMED}
        parser.error(f"unknown modules {sorted(unknown)}"
                     + (f" (renamed: {renamed})" if renamed else "")
                     + f"; the modules are {', '.join(MODULES)}")
    modules = [MODULES[n] for n in names]
    OUT.mkdir(exist_ok=True)

    def log(msg):
        print(msg, flush=True)

    t0 = time.perf_counter()
    warm_caches(modules, log)
    jit_lines = {} if args.no_check_jit else check_jit(names, log)
    if args.check_jit:
        return 0
    equivalents = _load_equivalents()
    # each module gets an equal share of what the modules before it left of the budget
    # (operators, the costly one, comes last and takes what the cheap ones did not use);
    # the budget only stops a slow machine
    spent = 0.0
    previous = {}
    if (OUT / "results.json").exists():
        for r in json.loads((OUT / "results.json").read_text()):
            # a result from before the layout measured the flat sphstudy/<name>.py
            r.setdefault("path", f"{r['module']}.py")
            r["module"] = RENAMED.get(r["module"], r["module"])
            previous[r["module"]] = r
    command = ("make mutants" if len(sys.argv) == 1 and argv is None
               else "tools/mutants.py " + " ".join(sys.argv[1:] if argv is None else argv))
    results = []
    for i, module in enumerate(modules):
        n = args.sample if args.sample is not None else module.sample
        earlier = previous.get(module.name) if args.rerun_survivors else None
        share = max(args.budget - spent, 0.0) / (len(modules) - i)
        r = run_module(module, n, args.seed, 1.5 * share, equivalents, log, earlier)
        spent += r["wall_s"]
        r["command"] = command
        r["finished"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        r["check_jit"] = jit_lines.get(module.name) or (previous.get(module.name) or {}).get(
            "check_jit")
        results.append(r)
        previous[module.name] = r
        write_report([previous[m] for m in MODULES if m in previous])
    for r in results:
        c = r["counts"]
        detected = c["killed"] + c["timeout"] + c["incompetent"]
        lower = clopper_pearson_lower(detected, detected + c["survived"])
        log(f"{r['module']}: score {_pct(r['score'])} (95% lower bound {_pct(lower)}) {c}")
    log(f"report: {OUT / 'REPORT.md'} ({(time.perf_counter() - t0) / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
