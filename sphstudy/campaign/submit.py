"""``sphstudy submit``: Slurm batch scripts filled from a campaign spec and its plan.

The templates in ``slurm/`` are plain batch scripts (a user may ``sbatch`` them by hand);
this module fills their ``#SBATCH`` values and their ``SPHSTUDY_*`` variables:

* **tasks**: enough ranks for the largest box (the runner's ``auto`` rule, one rank per
  :data:`~sphstudy.campaign.runner.PARTICLES_PER_RANK` particles), times the rank groups that run
  geometry groups side by side (a single job: up to :data:`DEFAULT_RANK_GROUPS`; an array:
  one per shard, the shards being the parallelism);
* **time limit**: the cost model's estimate of the job, replayed round by round as the
  runner schedules it (largest box first, one group per rank group and round), plus
  :data:`STARTUP_S`, times a safety factor, never below a floor;
* **memory** per CPU: the planner's memory of the largest group, spread over the ranks
  of its box, times :data:`MEMORY_SAFETY`, plus :data:`PROCESS_MIB` per rank.

The filled scripts are written beside the results (``OUTPUT`` without ``.h5``, plus
``.slurm/``) and submitted with ``sbatch``; an array's merge job depends on it with
``--dependency=afterok:<array job id>``.  Submitting again resumes: each job skips the
cases its result file's journal already holds.
"""

from __future__ import annotations

import math
import re
import shlex
import shutil
import subprocess
import sys
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from sphstudy.campaign.resources import shipped_dir
from sphstudy.campaign.runner import PARTICLES_PER_RANK, plan_campaign, plan_shards
from sphstudy.campaign.spec import check_memory_budget_gib, load_spec

__all__ = ["Job", "plan_jobs", "job_estimate", "render", "slurm_time", "submit_jobs",
           "shard_output", "main", "TEMPLATES"]  # fmt: skip

TEMPLATES = shipped_dir("slurm")  # the batch templates: package data (sphstudy.campaign.resources)
# A single job runs at most this many geometry groups side by side unless --ntasks says
# otherwise: beyond that a campaign queues better as an array of small jobs (--array).
DEFAULT_RANK_GROUPS = 16
# Interpreter, MPI and HDF5 start-up plus loading the compiled kernels: about 2 s with the
# numba cache on this project's machine, 14 s when the cache is cold and everything compiles
# (measured with `mpiexec -n 2 sphstudy run campaigns/demo.toml`); generous for slow nodes.
STARTUP_S = 60.0
# The cost model is calibrated on one 2-core machine; cluster cores and file systems differ.
DEFAULT_TIME_FACTOR = 3.0
DEFAULT_MIN_TIME_MIN = 10
# A safety factor past 100 says the cost model is not trusted at all (then --min-time is
# the way to set a limit), and a limit past a year is a typo: Slurm keeps limits in
# minutes and no site's MaxTime comes near one.
MAX_TIME_FACTOR = 100.0
MAX_TIME_MIN = 365 * 24 * 60
# One rank of `sphstudy run` peaks at about 300 MiB resident before its particles
# (numpy, numba, h5py, mpi4py loaded; measured on the demo campaign).
PROCESS_MIB = 512
MEMORY_SAFETY = 2.0
MERGE_BYTES_PER_CASE = 8192  # a journal record with every parameter, metric and timing
_SAFE_LAUNCH = re.compile(r"[A-Za-z0-9_./=:,+@% ${}-]+")
# sbatch reads an #SBATCH line as shell-like words (src/sbatch/opt.c, _get_argument):
# whitespace ends a word unless quoted, a backslash escapes the next character, an
# unquoted # starts a comment (older versions: any #), and only double quotes group in
# every version.  A value holding none of these is written bare, any other in double
# quotes with \, " and # escaped.
_SBATCH_BARE = re.compile(r"[^\s\\\"'#]+")


@dataclass
class Job:
    """One filled batch script and how to submit it."""

    kind: str  # "campaign", "array" or "merge"
    script: str
    path: Path
    summary: str


def slurm_time(seconds: float) -> str:
    """Seconds as a Slurm time limit, rounded up to whole minutes (``[D-]HH:MM:00``)."""
    minutes = max(1, math.ceil(seconds / 60.0))
    days, rest = divmod(minutes, 24 * 60)
    text = f"{rest // 60:02d}:{rest % 60:02d}:00"
    return f"{days}-{text}" if days else text


def ranks_per_box(rows, ntasks: int) -> int:
    """The runner's ``auto`` rule: enough ranks for the largest box, at most ``ntasks``."""
    largest = max(r["particles"] for r in rows)
    return max(1, min(ntasks, math.ceil(largest / PARTICLES_PER_RANK)))


def job_estimate(rows, ntasks: int) -> float:
    """Estimated wall seconds of one job running the geometry groups ``rows`` on ``ntasks``.

    The runner takes groups largest box first, ``ntasks // ranks_per_box`` at a time (one
    round), and every rank group waits for the round's slowest; a box decomposed over k
    ranks is taken to run k times faster.
    """
    rpb = ranks_per_box(rows, ntasks)
    side_by_side = ntasks // rpb
    ordered = sorted(rows, key=lambda r: -r["particles"])  # stable: the planner's order
    rounds = [ordered[i:i + side_by_side] for i in range(0, len(ordered), side_by_side)]
    return STARTUP_S + sum(max(r["seconds"] for r in rnd) / rpb for rnd in rounds)


def _resources(rows, ntasks, time_factor, min_time_min) -> dict:
    rpb = ranks_per_box(rows, ntasks)
    estimate = job_estimate(rows, ntasks)
    limit = max(min_time_min * 60.0, time_factor * estimate)
    if limit > MAX_TIME_MIN * 60.0:
        raise ValueError(f"the time limit would be {slurm_time(limit)} (--time-factor "
                         f"{time_factor:g} × the estimate of {estimate:.0f} s), over a year; "
                         "lower --time-factor, or split the campaign with --array N")  # fmt: skip
    per_rank = max(r["memory_bytes"] for r in rows) / rpb * MEMORY_SAFETY
    return {"ntasks": ntasks, "estimate_s": estimate, "time": slurm_time(limit),
            "mem_per_cpu": f"{PROCESS_MIB + math.ceil(per_rank / 2**20)}M",
            "ranks_per_box": rpb}  # fmt: skip


def shard_output(output: Path, index: int, count: int) -> Path:
    """Result file of shard ``index`` of ``count``; the same rule as slurm/array.sbatch."""
    stem = str(output)[:-3] if str(output).endswith(".h5") else str(output)
    return Path(f"{stem}.shard-{index}-of-{count}.h5")


def _slurm_dir(output: Path) -> Path:
    stem = str(output)[:-3] if str(output).endswith(".h5") else str(output)
    return Path(stem + ".slurm")


def sbatch_value(option: str, value) -> str:
    """``value`` as sbatch reads it back from ``#SBATCH --option=...``: bare or quoted.

    Parameters
    ----------
    option : str
        The option (``output``, ``partition``, …), for the message.
    value : object
        Its value; ``str(value)`` is written.

    Returns
    -------
    str
        The text after ``=``: the value itself when sbatch takes it as one word, else in
        double quotes with ``\\``, ``"`` and ``#`` escaped by a backslash.

    Raises
    ------
    ValueError
        A value with a newline or another control character, which would end the
        ``#SBATCH`` line (and begin another) or corrupt it, or an empty one.
    """
    text = str(value)
    bad = next((c for c in text if unicodedata.category(c) == "Cc"), None)
    if bad is not None:
        raise ValueError(f"#SBATCH --{option} value {text!r} holds the control character "
                         f"{bad!r}; a batch-script value must be one line of printable "
                         "characters")  # fmt: skip
    if not text:
        raise ValueError(f"#SBATCH --{option} value is empty")
    if _SBATCH_BARE.fullmatch(text):
        return text
    return '"' + re.sub(r'([\\"#])', r"\\\1", text) + '"'


def _log_pattern(folder: Path, pattern: str) -> str:
    # % begins a Slurm filename pattern (%j: the job id): a % of the folder's own name is
    # written %% so that it stays itself
    return str(folder).replace("%", "%%") + "/" + pattern


def render(template: str, options: dict, variables: dict) -> str:
    """Fill a template: ``#SBATCH --key=value`` lines and ``NAME=...`` variable lines.

    An option the template has is replaced in place, one it lacks goes after its last
    ``#SBATCH`` line, each value written by :func:`sbatch_value`; every variable must
    have its line (``NAME=${NAME:...}``), which becomes a plain assignment of the given
    text (already quoted for the shell), so the filled script records exactly what ran.

    Raises
    ------
    ValueError
        A variable the template does not define (a template edited out of step), or an
        option value :func:`sbatch_value` refuses.
    """
    lines = template.splitlines()
    pending = {key: sbatch_value(key, value) for key, value in options.items()}
    for i, line in enumerate(lines):
        m = re.match(r"^#SBATCH\s+--([a-z-]+)(=|\s|$)", line)
        if m and m.group(1) in pending:
            lines[i] = f"#SBATCH --{m.group(1)}={pending.pop(m.group(1))}"
    last = max((i for i, ln in enumerate(lines) if ln.startswith("#SBATCH")), default=0)
    lines[last + 1:last + 1] = [f"#SBATCH --{k}={v}" for k, v in pending.items()]
    for name, value in variables.items():
        hits = [i for i, ln in enumerate(lines) if ln.startswith(f"{name}=")]
        if not hits:
            raise ValueError(f"template has no line {name}=...; it does not match this "
                             "sphstudy (compare it with slurm/ of the checkout)")  # fmt: skip
        lines[hits[0]] = f"{name}={value}"
    return "\n".join(lines) + "\n"


def _launch_value(launch: str) -> str:
    # double quotes keep $SLURM_NTASKS for the job to expand; nothing else may be special
    # (fullmatch: re's $ would let a trailing newline through)
    if not _SAFE_LAUNCH.fullmatch(launch):
        raise ValueError(f"--launch {launch!r} may hold only letters, digits, spaces, $VARS and "
                         "./=:,+@%{}- (quotes and backslashes would break the script)")  # fmt: skip
    words = launch.split()
    if not words:
        raise ValueError("--launch is blank; give the command that starts the MPI ranks, e.g. "
                         "'srun --mpi=pmi2', or leave it out for mpiexec")
    if Path(words[0]).name == "srun" and any(
            w == "--mpi=none" or (w == "--mpi" and nxt == "none")
            for w, nxt in zip(words, words[1:] + [""], strict=True)):  # fmt: skip
        raise ValueError(f"--launch {launch!r} starts every task as an independent one-rank "
                         "program that would compute the whole campaign (sphstudy run refuses "
                         "it); use 'srun --mpi=pmi2', 'srun --mpi=pmix' or leave --launch out "
                         "for mpiexec -n $SLURM_NTASKS (slurm/README.md)")  # fmt: skip
    return f'"{launch}"'


def _check_numbers(time_factor, min_time_min, ntasks, memory_budget_gib) -> None:
    """Refuse the numeric options before any work; ``not lo <= x <= hi`` also catches nan."""
    if not 1 <= time_factor <= MAX_TIME_FACTOR:
        raise ValueError(f"--time-factor must be at least 1 (a safety factor) and at most "
                         f"{MAX_TIME_FACTOR:g}, got {time_factor}")
    if not 1 <= min_time_min <= MAX_TIME_MIN:
        raise ValueError(f"--min-time must be at least 1 minute and at most {MAX_TIME_MIN} "
                         f"minutes (a year), got {min_time_min}")
    if ntasks is not None and ntasks < 1:
        raise ValueError(f"--ntasks must be a positive integer, got {ntasks}")
    check_memory_budget_gib(memory_budget_gib)


def _default_launch() -> str:
    # the mpiexec of this environment (the MPICH wheel's), so the job needs no PATH set-up
    here = Path(sys.executable).parent / "mpiexec"
    return f"{here if here.exists() else 'mpiexec'} -n $SLURM_NTASKS"


def _sphstudy_bin() -> str:
    here = Path(sys.executable).parent / "sphstudy"
    return str(here) if here.exists() else "sphstudy"


def plan_jobs(spec_path, output, array=None, ntasks=None, time_factor=DEFAULT_TIME_FACTOR,
              min_time_min=DEFAULT_MIN_TIME_MIN, memory_budget_gib=16.0, partition=None,
              account=None, launch=None, templates=TEMPLATES) -> list[Job]:  # fmt: skip
    """The filled batch scripts for a campaign: one job, or an array and its merge job.

    Parameters
    ----------
    spec_path, output : path
        The campaign TOML and the result file (made absolute: jobs may start elsewhere).
    array : int, optional
        Number of shards of a job array (``--shard I/N``); None for one job.
    ntasks : int, optional
        Tasks per job (per shard for an array); default see the module docstring.
    time_factor, min_time_min : float
        Safety factor on the estimate and the floor of the time limit, in minutes.
    memory_budget_gib : float
        Refuse, as ``sphstudy plan`` does, a group needing more.
    partition, account : str, optional
        ``#SBATCH`` values for the site.
    launch : str, optional
        Command that starts the MPI ranks (default: this environment's ``mpiexec -n
        $SLURM_NTASKS``).
    templates : path
        Directory holding ``campaign.sbatch``, ``array.sbatch`` and ``merge.sbatch``.

    Raises
    ------
    ValueError
        Bad numbers (named, with the allowed range: ``time_factor`` in [1,
        :data:`MAX_TIME_FACTOR`], ``min_time_min`` and the limit at most
        :data:`MAX_TIME_MIN`), a ``launch`` of ``srun --mpi=none``, an ``#SBATCH`` value
        with a control character, a missing template, a spec or plan refusal.
    """
    _check_numbers(time_factor, min_time_min, ntasks, memory_budget_gib)
    # every text that reaches an #SBATCH line or the launcher, checked before any work
    launch_value = _launch_value(launch or _default_launch())
    for option, value in (("partition", partition), ("account", account), ("output", output)):
        if value:
            sbatch_value(option, value)
    spec_path, output = Path(spec_path).resolve(), Path(output).resolve()
    campaign = load_spec(spec_path)
    rows = plan_campaign(campaign, memory_budget_gib * 2**30)  # refuses over budget
    slurm_dir = _slurm_dir(output)
    variables = {"SPHSTUDY_SPEC": shlex.quote(str(spec_path)),
                 "SPHSTUDY_OUTPUT": shlex.quote(str(output)),
                 "SPHSTUDY_BIN": shlex.quote(_sphstudy_bin()),
                 "SPHSTUDY_LAUNCH": launch_value}  # fmt: skip
    site = {k: v for k, v in (("partition", partition), ("account", account)) if v}
    name = f"sphstudy-{campaign.name}"

    def template(kind):
        path = Path(templates) / f"{kind}.sbatch"
        try:
            return path.read_text()
        except OSError:
            raise ValueError(f"template {path} not found; give --templates DIR, the slurm/ "
                             "folder of a sphstudy checkout") from None

    if array is None:
        tasks = ntasks or ranks_per_box(rows, 1 << 30) * min(len(rows), DEFAULT_RANK_GROUPS)
        res = _resources(rows, tasks, time_factor, min_time_min)
        options = {"job-name": name, "ntasks": tasks, "time": res["time"],
                   "mem-per-cpu": res["mem_per_cpu"],
                   "output": _log_pattern(slurm_dir, "campaign-%j.out")} | site  # fmt: skip
        script = render(template("campaign"), options, variables)
        return [Job("campaign", script, slurm_dir / "campaign.sbatch", _summary(
            f"campaign {campaign.name}: {len(campaign.cases)} cases in {len(rows)} geometry "
            f"groups, one job", res))]  # fmt: skip
    if array < 1:
        raise ValueError(f"--array must be a positive number of shards, got {array}")
    shards = plan_shards(campaign, array)  # refuses more shards than geometry groups
    tasks = ntasks or ranks_per_box(rows, 1 << 30)
    per_shard = [_resources(s, tasks, time_factor, min_time_min) for s in shards]
    slowest = max(per_shard, key=lambda r: r["estimate_s"])
    options = {"job-name": f"{name}-shard", "array": f"0-{array - 1}", "ntasks": tasks,
               "time": slowest["time"],
               "mem-per-cpu": max(per_shard, key=lambda r: int(r["mem_per_cpu"][:-1]))[
                   "mem_per_cpu"],
               "output": _log_pattern(slurm_dir, "shard-%A_%a.out")} | site  # fmt: skip
    loads = ", ".join(f"{i}: {sum(r['cases'] for r in s)} cases ~{job_estimate(s, tasks):.0f} s"
                      for i, s in enumerate(shards))  # fmt: skip
    jobs = [Job("array", render(template("array"), options,
                                variables | {"SPHSTUDY_SHARDS": str(array)}),
                slurm_dir / "array.sbatch", _summary(
                    f"campaign {campaign.name}: {len(campaign.cases)} cases in {len(rows)} "
                    f"geometry groups, {array} shards ({loads})", slowest))]  # fmt: skip
    merge_mib = PROCESS_MIB + math.ceil(len(campaign.cases) * MERGE_BYTES_PER_CASE / 2**20)
    merge_options = {"job-name": f"{name}-merge", "ntasks": 1,
                     "time": slurm_time(min_time_min * 60.0), "mem-per-cpu": f"{merge_mib}M",
                     "output": _log_pattern(slurm_dir, "merge-%j.out")} | site  # fmt: skip
    serial = {k: v for k, v in variables.items() if k != "SPHSTUDY_LAUNCH"}  # no MPI in a merge
    jobs.append(Job("merge", render(template("merge"), merge_options,
                                    serial | {"SPHSTUDY_SHARDS": str(array)}),
                    slurm_dir / "merge.sbatch",
                    f"merge of the {array} shard files into {output}, after the array "
                    "succeeds (afterok)"))  # fmt: skip
    return jobs


def _summary(what, res) -> str:
    return (f"{what}; {res['ntasks']} task(s) ({res['ranks_per_box']} per box), estimated "
            f"{res['estimate_s']:.0f} s with {STARTUP_S:.0f} s start-up, time limit "
            f"{res['time']}, {res['mem_per_cpu']} per CPU")  # fmt: skip


def submit_jobs(jobs, dry_run=False, sbatch="sbatch", out=None) -> list[str]:
    """Print (``dry_run``) or write and ``sbatch`` the jobs; returns the job ids submitted.

    A merge job is submitted with ``--dependency=afterok:<id of the array job>``.

    Raises
    ------
    ValueError
        No ``sbatch`` on PATH, or ``sbatch`` refused a script (its message is passed on).
    """
    out = out or sys.stdout
    if dry_run:
        for job in jobs:
            dep = ["--dependency=afterok:<array job id>"] if job.kind == "merge" else []
            print(f"# {job.summary}\n# sbatch {' '.join(dep + [str(job.path)])}\n", file=out)
            print(job.script, file=out)
        return []
    exe = shutil.which(sbatch)
    if exe is None:
        raise ValueError(f"{sbatch!r} not found on PATH: run `sphstudy submit` where Slurm's "
                         "commands are (a login node), or add --dry-run to see the scripts")
    ids = []
    array_id = None
    for job in jobs:
        job.path.parent.mkdir(parents=True, exist_ok=True)
        job.path.write_text(job.script)
        dep = [f"--dependency=afterok:{array_id}"] if job.kind == "merge" else []
        cmd = [exe, "--parsable", *dep, str(job.path)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            done = f" (already submitted: {', '.join(ids)})" if ids else ""
            raise ValueError(f"sbatch refused {job.path}: {proc.stderr.strip()}{done}")
        job_id = proc.stdout.strip().split(";")[0]  # "id;cluster" on multi-cluster sites
        ids.append(job_id)
        if job.kind == "array":
            array_id = job_id
        print(f"submitted {job.kind} job {job_id}: {job.summary}", file=out)
        print(f"  script {job.path}", file=out)
    return ids


def main(args) -> int:
    """``sphstudy submit`` from its parsed arguments."""
    output = args.output
    if output is None:
        output = Path("results") / f"{load_spec(args.spec).name}.h5"
    jobs = plan_jobs(args.spec, output, array=args.array, ntasks=args.ntasks,
                     time_factor=args.time_factor, min_time_min=args.min_time,
                     memory_budget_gib=args.memory_budget_gib, partition=args.partition,
                     account=args.account, launch=args.launch,
                     templates=args.templates or TEMPLATES)  # fmt: skip
    submit_jobs(jobs, dry_run=args.dry_run, sbatch=args.sbatch)
    return 0
