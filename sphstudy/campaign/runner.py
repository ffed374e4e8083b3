"""Executing campaigns over MPI: geometry groups on rank groups, one decomposed box each.

One path for every campaign: ``sphstudy run`` (a spec, a journal, an HDF5 file) and
``sphstudy case`` (a grid from the command line, run in memory) both go through
:func:`run_campaign`.  All communication goes through :mod:`sphstudy.parallel.domain` and the
scheduler's request/grant protocol (:mod:`sphstudy.parallel.schedule`).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from sphstudy.campaign.outputs import check_output_path
from sphstudy.campaign.rows import TIMING_PARTS
from sphstudy.campaign.spec import SETTING_DEFAULTS, box_limit
from sphstudy.core.estimators import GRADIENT_ESTIMATORS as GRADIENTS_ORDER
from sphstudy.core.estimators import GRADIENTS, cost_class
from sphstudy.core.fields import PlaneWave, SineProduct
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import DEFAULT_MAX_PARTICLES, sample_targets, size_box
from sphstudy.core.operators import evaluate
from sphstudy.core.smoothing import adaptive_h, solve_adaptive
from sphstudy.core.version import IMPORTED
from sphstudy.parallel.domain import Domain, rank_grid, split_for_cases
from sphstudy.parallel.schedule import REWRITE_INTERVAL_S, oversubscription, run_groups, simulate
from sphstudy.particles.case import (
    SAMPLE_BATCH_SITES,
    build_periodic_set,
    evaluate_sampled,
    evaluate_set,
    sample_reach,
)
from sphstudy.particles.disorder import (
    DISORDER_KEYS,
    DISORDER_STATISTICS,
    finish_disorder,
    measure_disorder,
)
from sphstudy.scenes import Scene, get_scene, scene_of
from sphstudy.scenes.runs import progress_to

# `sphstudy plan` imports this module but opens no result file and draws no progress bar,
# so the HDF5 store (h5py, ~60 ms) is imported by the functions that write or read a file,
# and tqdm (~35 ms) only when a bar is drawn (on a terminal).

__all__ = [
    "resolve_ranks_per_case", "PARTICLES_PER_RANK", "run_campaign", "warm_up", "plan_campaign",
    "plan_shards", "shard_cases", "parse_shard", "simulate_campaign", "format_simulation",
    "measured_group_seconds", "prebuild", "process_age",
]  # fmt: skip

# Below ~1e5 particles per rank the halo and the reductions outweigh the work.
PARTICLES_PER_RANK = 100_000
# The journal is the durable record of finished cases; the HDF5 file is extended from it
# (the cases new since the last rewrite) at most this often during a run, and at the end.
HDF5_REWRITE_INTERVAL_S = REWRITE_INTERVAL_S  # the simulator replays the same


def resolve_ranks_per_case(size: int, ranks_per_case, boxes, grid=None) -> int:
    """``'auto'`` or N ranks per box, checked against every box before any work.

    ``auto`` gives the largest box enough ranks for ≥ PARTICLES_PER_RANK particles each
    and no more.  Every rank runs the same checks, so a refusal is the same everywhere.
    """
    if ranks_per_case == "auto":
        largest = max((b.n_particles for b in boxes), default=1)
        ranks_per_case = max(1, min(size, math.ceil(largest / PARTICLES_PER_RANK)))
    try:
        ranks_per_case = int(ranks_per_case)
    except ValueError:
        ranks_per_case = 0
    if not 1 <= ranks_per_case <= size:
        raise ValueError(f"ranks_per_case must be auto or an integer in [1, {size}]")
    n_groups = size // ranks_per_case
    for box in boxes:
        for group_size in {ranks_per_case, size - ranks_per_case * (n_groups - 1)}:
            rank_grid(group_size, box.dim, box.planes, grid)
    return ranks_per_case


# ------------------------------------------------------------------ campaigns
def _group_cases(cases, max_particles=DEFAULT_MAX_PARTICLES):
    """Geometry groups, largest box first: ``(kernels, geom, cases)`` sharing one particle set.

    The box of a group is sized for its widest kernel; cases are grouped by the box
    each would get alone, so the shared box is the one every member asked for.
    """
    groups = {}
    for case in cases:
        p = case.params
        scene = scene_of(p)
        kernel = case.kernel
        geom = scene.geometry(kernel.kappa, max_particles)
        rule = case.h_rule
        # an adaptive h is the kernel's own (ρ is its sum), so each kernel has its own set
        key = (scene.name, scene.identity(geom), case.volume, case.precision, rule,
               kernel.label if rule == "adaptive" else None)
        kernels, members = groups.setdefault(key, ({}, []))
        kernels[kernel.label] = kernel
        members.append(case)
    out = []
    for kernels, members in groups.values():
        kappa = max(k.kappa for k in kernels.values())
        box = scene_of(members[0].params).geometry(kappa, max_particles)
        out.append((list(kernels.values()), box, members))
    return sorted(out, key=lambda g: -g[1].n_particles)


def _run_group(kernels, geom, cases, settings, comm, grid=None, dump=False):
    """Every case of one geometry group on one particle set; a record per case.

    ``timing = "fused"`` evaluates all kernels and estimators in one pass (the
    fast way; each record carries the group's timings, shared by its cases);
    ``"separate"`` gives each kernel × estimator its own cell list and pass, so
    each record's timings are that case's cost alone (lattice and halo shared).
    ``grid`` fixes the rank grid; ``dump`` puts every particle's gradients, by global
    id, under ``"particles"`` of the group's first record (on the group's rank 0).
    """
    p0 = cases[0].params
    scene = scene_of(p0)
    if scene.dynamic:  # a run (a shock tube), not a particle set for the estimators
        return scene.run_group(geom, cases, comm, grid)
    laplacians = tuple(settings["laplacians"]) if "laplacian" in settings["operators"] else ()
    dtype = np.dtype(p0["precision"])
    domain = Domain.for_box(comm, geom, grid)
    field_cls = PlaneWave if p0["test_function"] == "sine" else SineProduct
    wave = field_cls(geom.wave_vector, amplitude=p0["amplitude"])
    adaptive = p0.get("h_rule") == "adaptive"
    # the residual against the exact lattice value (at the lattice's h, not a solved one)
    perfect, sampled = _set_kind(p0, geom, settings)
    volume = p0["volume"]
    if sampled:  # this rank's share of the sample; the box itself is never built
        sigma, seed = p0["sigma_over_dx"], p0["seed"]
        share = sample_targets(geom, settings["targets"], seed)[comm.Get_rank()::comm.Get_size()]

        # one h for all: every form is gather's; the disorder statistics need the whole set,
        # which a sample never builds
        def run_pass(ks, gradients, form="gather", disorder=False):
            return evaluate_sampled(geom, share, ks, wave, gradients, laplacians, volume, dtype,
                                    sigma, seed, domain, perfect)  # fmt: skip
    else:
        pset = scene.build(geom, domain, dtype)
        if adaptive:  # one kernel per group (see _group_cases)
            pset = solve_adaptive(pset, kernels[0], settings["h_tolerance"])

        def run_pass(ks, gradients, form="gather", disorder=False):
            return evaluate_set(pset, ks, wave, gradients, laplacians, volume, dtype, perfect,
                                form, disorder)  # fmt: skip

    statistics = settings["disorder_statistics"]
    fuse_sums = _fuses_disorder_sums(settings, perfect, sampled)
    mode = settings["timing"]
    if mode == "separate":
        passes = [([c], run_pass([c.kernel], (c.estimator,), c.h_form))
                  for c in cases]  # fmt: skip
    else:  # one pass per h form (a form is every sum's kernel)
        passes = []
        for form in dict.fromkeys(c.h_form for c in cases):
            members = [c for c in cases if c.h_form == form]
            gradients = tuple(e for e in GRADIENTS_ORDER
                              if any(c.estimator == e for c in members))  # fmt: skip
            # the first pass also adds the disorder statistics' sums where it can (every
            # kernel, one h, the basic forms): a walk fewer, its seconds the pass's
            passes.append((members, run_pass(kernels, gradients, form,
                                             disorder=not passes and fuse_sums)))
    if not sampled:
        # once per particle set, whatever the timing mode; its seconds are its own, not a case's
        # (where the fused pass added its sums, those are in that pass's estimator seconds)
        part, seconds = measure_disorder(pset, kernels, volume, dtype, statistics, perfect)
        disorder = finish_disorder(part.reduced(domain), kernels)
    records = []
    for members, result in passes:
        timings = result["timings"] | {"mode": mode, "cases_sharing": len(members)}
        if not sampled:
            timings["disorder"] = seconds
        for c in members:
            kernel = c.kernel
            res = result["kernels"][kernel.label]
            # each kernel's own support and pairs; the box's κ (the widest kernel's) beside
            record = _record(c, res, geom, comm, domain, timings, res["neighbours"])
            record["geometry"] |= {"kappa": kernel.kappa, "box_kappa": geom.kappa}
            record["geometry"]["exact_lattice"] = perfect
            if sampled:  # the statistics need the whole set; a sample has neighbourhoods only
                record["geometry"]["sampled_targets"] = settings["targets"]
            else:
                record["metrics"] |= disorder[kernel.label] | pset.provenance
            records.append(record)
    if dump and not sampled:
        _dump_particles(records, passes, pset, comm, domain)
    domain.free()
    return records


def _set_kind(p, geom, settings) -> tuple[bool, bool]:
    """``(perfect, sampled)`` for a group whose cases have parameters ``p``: a perfect
    lattice at one h (the closed forms hold, and its particles are alike), and a box only
    sampled (``targets`` below its particles: never built, no disorder statistics)."""
    scene = scene_of(p)
    perfect = scene.exact_lattice() and p.get("h_rule") != "adaptive"
    sampled = scene.sampling and 0 < settings.get("targets", 0) < geom.n_particles
    return perfect, sampled


def _fuses_disorder_sums(settings, perfect: bool, sampled: bool) -> bool:
    """Whether a set's first fused pass adds the disorder statistics' sums: where they are
    asked for, on the whole set (a sample has neighbourhoods only), and not on a perfect
    lattice (measured on one particle there: measure_disorder's ``alike``)."""
    wanted = set(settings.get("disorder_statistics", DISORDER_STATISTICS)) & set(DISORDER_KEYS)
    return bool(wanted) and settings["timing"] == "fused" and not perfect and not sampled


def _dump_particles(records, passes, pset, comm, domain) -> None:
    """Gather every owned particle's gradients (and ghost counts) to the group's rank 0."""
    owned = slice(0, pset.n_owned)
    local = {"gids": pset.gids[owned], "owned": np.array([pset.n_owned]),
             "ghosts": np.array([pset.positions.shape[0] - pset.n_owned]),
             "coords": np.asarray(domain.coords)[None, :]}  # fmt: skip
    for _, result in passes:
        for label, by_name in result["estimates"].gradients.items():
            for name, g in by_name.items():
                local[f"gradient/{label}/{name}"] = g
    parts = comm.gather(local, root=0)
    if comm.Get_rank() == 0 and records:
        records[0]["particles"] = {k: np.concatenate([p[k] for p in parts]) for k in local}


def _record(case, res, geom, comm, domain, timings, neighbours) -> dict:
    """The journal record of one case: parameters, geometry, metrics, status, costs."""
    estimator = case.estimator
    metrics = dict(res["gradient"][estimator])
    for name, norms in res["laplacian"].items():
        metrics[f"laplacian_{name}_l2"] = norms["l2"]
    fallbacks = res["fallbacks"].get(estimator, 0)
    conditioning = res["conditioning"]
    # each estimator's record carries the matrix it inverts (and Shepard's normalisation)
    for entry in GRADIENTS[estimator].records:
        metrics |= conditioning.get(entry, {})
    if "laplacian_corrected" in conditioning:  # its own system, its own fallbacks
        stats = conditioning["laplacian_corrected"] | {
            "fallbacks": res["fallbacks"]["laplacian_corrected"]}
        metrics |= {f"laplacian_corrected_{k}": v for k, v in stats.items()}
    for region, by_estimator in res.get("regions", {}).items():
        norms = by_estimator[estimator]
        metrics |= {f"{key}_{region}": norms[key]
                    for key in ("l2", "linf", "l2_smoothing", "l2_discretisation")}
    if estimator in res.get("profile", {}):
        metrics["profile_l2"] = res["profile"][estimator]
    status, reason = _record_status(metrics, fallbacks)
    if neighbours.get("pairs", 1) == 0:  # every "estimate" is an empty sum: never "ok"
        status, reason = "no-neighbours", (
            f"no particle has a neighbour within its support (0 pairs; Δx/h = "
            f"{geom.dx_over_h:.3g}): h is far below the spacing")
    return {
        "case_id": case.case_id, "name": case.name, "status": status, "reason": reason,
        "params": case.params,
        "geometry": geom.as_dict() | {"ranks": comm.Get_size(), "rank_grid": list(domain.dims)},
        "metrics": metrics | {"fallbacks": fallbacks},
        "timings": timings, "neighbours": neighbours,
    }  # fmt: skip


def _record_status(metrics, fallbacks) -> tuple[str, str]:
    """``("ok" | "fallback" | "non-finite", reason)`` of a case from its metrics (a case
    whose particles have no neighbour at all is ``"no-neighbours"``: :func:`_record`).

    A non-finite norm is never silent: the case is flagged and the reason counts
    the non-finite estimates behind it.  The parts of the error split and the
    conservation residual may be undefined (NaN) by design and do not count.
    """
    bad = [key for key, v in metrics.items()
           if (key in ("l2", "linf", "l2_relative")
               or (key.startswith("laplacian_") and key.endswith("_l2")))
           and not np.isfinite(v)]  # fmt: skip
    if bad:
        values = int(metrics.get("nonfinite_values", 0))
        count = f" ({values} non-finite gradient values)" if values else ""
        return "non-finite", f"non-finite {', '.join(bad)}{count}"
    if fallbacks:
        return "fallback", f"fallback ({fallbacks} particles)"
    return "ok", ""


def warm_up(settings, passes=(), varied_h=True, statistics=None) -> float:
    """Load (or compile) every numba kernel a campaign uses on a tiny box, untimed.

    Without it the first case of each process would carry the cache-load or
    compile time, and a work-precision figure would show it as that case's cost.
    At one h the estimators, the summation volumes and the disorder statistics take
    passes specialised for their kernels and sums (:mod:`sphstudy.core.passes`): ``passes``
    lists them as ``(kernels, gradients, volumes[, disorder])``, as the campaign's groups will
    ask (:func:`_warm_passes`; ``disorder``: whether the pass adds the disorder statistics'
    sums, each flag the groups use, default without), and ``statistics`` the
    ``(kernels, volumes)`` whose disorder statistics they measure (default: those of each
    entry of ``passes``); kernels are data to the passes of an
    h per particle, so one kernel warms those, and only where ``varied_h`` says a case has
    one (on a fresh clone they are ~30 s of compiling, warm 0.2 s of every rank's start-up).
    """
    t0 = time.perf_counter()
    geom = size_box(settings["dim"], 1.0, 0.3, 2.0)
    dtype = np.dtype(settings["precision"])
    pset = build_periodic_set(geom, 0.1, 0, dtype)
    laplacians = tuple(settings["laplacians"]) if "laplacian" in settings["operators"] else ()
    wave = PlaneWave(geom.wave_vector)
    measured = settings.get("disorder_statistics", DISORDER_STATISTICS)
    for kernels, gradients, volumes, *sums in passes:
        for volume in volumes:
            for disorder in sums[0] if sums else (False,):  # with the sums, without, or both
                evaluate_set(pset, list(kernels), wave, gradients, laplacians, volume, dtype,
                             disorder=disorder)  # fmt: skip
    if statistics is None:
        statistics = [(kernels, volumes) for kernels, _, volumes, *_ in passes]
    for kernels, volumes in statistics:
        for volume in volumes:
            measure_disorder(pset, list(kernels), volume, dtype, measured)
    if not varied_h:
        return time.perf_counter() - t0
    varied = geom.h * np.linspace(0.9, 1.0, pset.positions.shape[0])
    for gradients in (("standard",), GRADIENTS_ORDER):  # pair-symmetric, general
        evaluate(pset.positions, pset.n_targets, np.ones(varied.size), np.zeros(varied.size),
                 [get_kernel("cubic")], varied, gradients, laplacians, dtype=dtype,
                 grad_h=np.zeros((pset.n_targets, geom.dim)))  # fmt: skip
    adaptive_h(pset.positions.astype(float), pset.n_targets, geom.dx**geom.dim,
               get_kernel("cubic"), 1.0, varied[: pset.n_targets].astype(float), 2 * geom.h)
    return time.perf_counter() - t0


def _dynamic_kernels(groups) -> dict:
    """Dynamic scene name → the kernels its groups run with, once each."""
    out = {}
    for kernels, _, cases in groups:
        scene = scene_of(cases[0].params)
        if scene.dynamic:
            for k in kernels:
                out.setdefault(scene.name, {})[k.label] = k
    return {name: list(ks.values()) for name, ks in out.items()}


def _warm_passes(groups, settings) -> tuple[list, list]:
    """What :func:`warm_up` loads for ``groups``: the ``(kernels, gradients, volumes,
    disorder)`` each group's passes will ask for (see :func:`_run_group`; ``disorder``: the
    flags of :func:`_fuses_disorder_sums` they use), once each, and the ``(kernels,
    volumes)`` whose disorder statistics a group measures (all its kernels at once, whatever
    its timing mode)."""
    out, statistics = {}, {}
    for kernels, geom, cases in groups:
        volumes = {c.volume for c in cases}
        labels = tuple(k.label for k in kernels)
        statistics.setdefault(labels, (kernels, set()))[1].update(volumes)
        fuse = _fuses_disorder_sums(settings, *_set_kind(cases[0].params, geom, settings))
        if settings["timing"] == "separate":
            asked = [([c.kernel], (c.estimator,)) for c in cases]
        else:
            asked = [(kernels, tuple(e for e in GRADIENTS_ORDER
                                     if any(c.estimator == e for c in cases)))]  # fmt: skip
        for ks, gradients in asked:
            key = (tuple(k.label for k in ks), gradients)
            entry = out.setdefault(key, (ks, gradients, set(), set()))
            entry[2].update(volumes)
            entry[3].add(fuse)
    return ([(kernels, gradients, sorted(volumes), sorted(sums))
             for kernels, gradients, volumes, sums in out.values()],
            [(kernels, sorted(volumes)) for kernels, volumes in statistics.values()])  # fmt: skip


class _MemoryJournal:
    """The records of an in-memory campaign (``output=None``): nothing is written."""

    def __init__(self):
        self.records = {}

    def add(self, *records: dict) -> None:
        for record in records:
            self.records[record["case_id"]] = record


def run_campaign(campaign, output, comm, ranks_per_case="auto", quiet=False, log=None,
                 force=False, shard=None, grid=None, dump=False,
                 drop_corrupt_journal_lines=False):  # fmt: skip
    """Run every case of ``campaign`` not already in ``output``'s journal; write the HDF5 file.

    ``shard = (I, N)`` runs only the cases of shard I of N (:func:`plan_shards`); each shard
    writes its own file and journal, and ``sphstudy merge`` joins them.  ``output=None``
    runs the campaign in memory (``sphstudy case``): the same groups, decomposition and
    records, no journal, no file; ``grid`` fixes the rank grid of every box and ``dump``
    adds each group's per-particle gradients to its first record (:func:`_run_group`).
    Rank 0 first checks the output path (:func:`sphstudy.campaign.outputs.check_output_path`: a
    symlink is followed, so the lock, the journal and the file go to what it names),
    locks it and refuses one that is not this campaign's
    (:func:`sphstudy.campaign.store.check_output`); groups then run in phases of one rank count,
    each scheduled dynamically (:func:`_phases`, :mod:`sphstudy.parallel.schedule`).
    ``drop_corrupt_journal_lines`` keeps the good lines of a journal with corrupt ones
    inside it (:class:`sphstudy.campaign.store.Journal`) instead of refusing it.
    Returns the journal's records on world rank 0 (None elsewhere).
    """
    from sphstudy.campaign.store import OutputLock

    log = log or sys.stderr
    lock, error = None, None
    if comm.Get_rank() == 0 and output is not None:
        try:  # before anything is read or removed: one run per output
            output = check_output_path(output, "-o/--output", atomic=True)
            Path(output).parent.mkdir(parents=True, exist_ok=True)
            lock = OutputLock(output).acquire()
        except OSError as exc:
            error = (f"cannot write the output {output}: {exc.strerror} ({exc.filename}); "
                     "nothing was computed — choose another -o or fix the directory")
        except ValueError as exc:  # a path that cannot be written; another run holds it
            error = str(exc)
    error = comm.bcast(error, root=0)
    if error:
        raise ValueError(error)
    output = comm.bcast(output, root=0)  # the file a symlink names, on every rank
    try:
        return _run_locked(campaign, output, comm, ranks_per_case, quiet, log, force, shard,
                           grid, dump, drop_corrupt_journal_lines)  # fmt: skip
    finally:
        if lock is not None:
            lock.release()


def _run_locked(campaign, output, comm, ranks_per_case, quiet, log, force, shard, grid, dump,
                drop_corrupt=False):  # fmt: skip
    """:func:`run_campaign` once rank 0 holds the output's lock."""
    from sphstudy.campaign.store import Journal, check_output, write_hdf5

    in_memory = output is None
    if in_memory:
        journal = _MemoryJournal()
    else:
        output = Path(output)
    root = comm.Get_rank() == 0
    cases = campaign.cases if shard is None else shard_cases(campaign, *shard)
    expected = [c.case_id for c in cases]

    def write(out, campaign, journal, size):
        if not in_memory:
            write_hdf5(out, campaign, journal, size, expected)

    label = campaign.name if shard is None else f"{campaign.name} shard {shard[0]}/{shard[1]}"
    done = set()
    stale = {}
    error = None
    if root and not in_memory:
        try:
            if force:  # start again: every case is recomputed into a fresh journal and file
                Path(str(output) + ".journal").unlink(missing_ok=True)
                output.unlink(missing_ok=True)
            else:  # never over anything but this campaign's own results
                check_output(output, campaign.name, campaign.fixed_settings, SETTING_DEFAULTS)
            journal = Journal(output, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name,
                              drop_corrupt=drop_corrupt)  # fmt: skip
            journal.start({"campaign": campaign.name, "cases": len(cases)}
                          | ({} if shard is None else {"shard": list(shard)}))
            done = set(journal.records)
            stale = _stale(cases, journal.records, box_limit(campaign.settings))
            done -= set(stale)
            if journal.dropped:  # said before any work, quiet or not: what each line was
                _say_dropped(journal, output, log)
        except OSError as exc:
            error = (f"cannot write the output {output}: {exc.strerror} ({exc.filename}); "
                     "nothing was computed — choose another -o or fix the directory")
        except ValueError as exc:
            error = f"cannot use output {output}: {exc}"
    error = comm.bcast(error, root=0)
    if error:
        raise ValueError(error)
    done = comm.bcast(done, root=0)
    todo = [c for c in cases if c.case_id not in done]
    groups = _group_cases(todo, box_limit(campaign.settings)) if todo else []
    size = comm.Get_size()
    phases = _phases(size, ranks_per_case, groups, grid)
    varied_h = any(scene_of(c.params).varies_h or c.params.get("h_rule") == "adaptive"
                   for _, _, members in groups for c in members)  # fmt: skip
    warm = _warm(groups, campaign.settings, varied_h) if todo else 0.0
    # each rank's start-up (interpreter, imports, MPI, compiled-code cache) up to here: on a
    # shared file system it is what could grow with the number of ranks
    startups = comm.allgather(process_age())
    startup = {"startup_mean": float(np.mean(startups)), "startup_max": float(max(startups))}
    t0 = time.perf_counter()
    # the ETA follows the cost model, not the count of cases: groups differ by orders of
    # magnitude in size (the largest first)
    costs = [_group_cost(*g, campaign.settings)["seconds"] for g in groups]
    say = _Progress(log, quiet or not root, len(todo))
    restored = getattr(journal, "restored", 0) if root else 0
    say(f"sphstudy: {label}: {len(cases)} cases, {len(cases) - len(todo)} already done"
        + (f" ({restored} restored from the copy of the journal in {output})" if restored
           else "")
        + (f", {len(stale)} computed again: {next(iter(stale.values()))}" if stale else "")
        + f", {len(todo)} to run in {len(groups)} geometry groups on {size} ranks "
        f"({_phase_text(phases, size)}); compiled kernels loaded in {warm:.1f} s, "
        f"start-up {startup['startup_mean']:.1f} s per rank (max {startup['startup_max']:.1f} s)")
    state = {"finished": 0, "cost": 0.0, "groups": 0, "last_write": -math.inf}

    def on_records(index, records):  # world rank 0: the books, between groups
        for record in records:  # the run's start-up, in every record it writes
            record["timings"] |= startup
        try:
            journal.add(*records)
            state["finished"] += len(records)
            if time.perf_counter() - state["last_write"] >= HDF5_REWRITE_INTERVAL_S:
                write(output, campaign, journal, size)
                state["last_write"] = time.perf_counter()
        except OSError as exc:  # disk full, directory gone read-only, quota
            return _write_failure(exc, journal)
        state["cost"] += costs[index]
        state["groups"] += 1
        say.update(state["finished"], time.perf_counter() - t0,
                   state["cost"] / (sum(costs) or 1.0), state["groups"], len(groups))
        error = say.lost(journal, output, in_memory)
        if error:  # what is finished goes into the file before the run ends
            _write_quietly(write, output, campaign, journal, size)
        return error

    def run_says(text):  # a long run's own lines (scenes.runs.heartbeat), from its group
        if root:
            say(text)
            return
        try:
            print(text, file=log, flush=True)
        except (OSError, ValueError):  # the stream went away: rank 0's books will say so
            pass

    for per_case, members in phases:  # boxes that need more ranks first
        group_comm, color, n_groups = split_for_cases(comm, per_case)

        def run(j, members=members, group_comm=group_comm):
            return _run_group(*groups[members[j]], campaign.settings, group_comm, grid, dump)

        def books(j, records, members=members):
            return on_records(members[j], records)

        # the planner weighs wall time: a group's core-seconds over the ranks it runs on
        with progress_to(None if quiet else run_says):
            error = run_groups([costs[i] / per_case for i in members], n_groups, run, books,
                               comm, group_comm, color, per_case)  # fmt: skip
        group_comm.Free()
        if error:
            say.close()
            raise ValueError(error)
    say.close()
    if root:
        try:
            write(output, campaign, journal, size)
        except OSError as exc:
            error = _write_failure(exc, journal)
    error = comm.bcast(error, root=0)
    if error:
        raise ValueError(error)
    return journal.records if root else None


def _stale(cases, records, max_particles) -> dict:
    """case id → why, for the finished cases whose input has changed since (a rewritten
    snapshot: :meth:`sphstudy.scenes.Scene.stale`); resuming computes them again."""
    out = {}
    for case in cases:
        record = records.get(case.case_id)
        scene = scene_of(case.params)
        if record is None or type(scene).stale is Scene.stale:  # nothing a file could change
            continue
        why = scene.stale(scene.geometry(case.kernel.kappa, max_particles), record["geometry"])
        if why:
            out[case.case_id] = why
    return out


def process_age() -> float:
    """Seconds since this process started (Linux: ``/proc``; elsewhere since sphstudy was
    imported, :data:`sphstudy.core.version.IMPORTED`)."""
    try:
        start_ticks = float(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - IMPORTED


def prebuild(campaign) -> float:
    """Compile (or load) every pass the campaign's groups will ask for, untimed; the seconds.

    What a site runs once on a login node before a large job, so that every rank loads
    the cache instead of compiling at once (``sphstudy run SPEC --warm-only``).
    """
    groups = _group_cases(list(campaign.cases), box_limit(campaign.settings))
    return _warm(groups, campaign.settings)


def _warm(groups, settings, varied_h=True) -> float:
    """:func:`warm_up` for the static groups, and each dynamic scene's own warm-up for its
    kernels (a run's compiled code); the seconds."""
    t0 = time.perf_counter()
    static = [g for g in groups if not scene_of(g[2][0].params).dynamic]
    if static:
        passes, statistics = _warm_passes(static, settings)
        warm_up(settings, passes, varied_h, statistics)
    for name, kernels in _dynamic_kernels(groups).items():
        get_scene(name).warm_up(kernels)
    return time.perf_counter() - t0


def _phases(size, ranks_per_case, groups, grid) -> list:
    """``[(ranks per case, [group indices])]``, most ranks first.

    ``auto`` gives each box its own count (enough for ≥ PARTICLES_PER_RANK particles per
    rank, and no more), so a few large boxes run on many ranks and the many small ones
    side by side on one each, one phase per count; an explicit N is one phase.  Every
    count is checked against its boxes before any work.
    """
    if not groups:
        return []
    if ranks_per_case == "auto" and grid is not None:  # a fixed rank grid says how many
        ranks_per_case = math.prod(grid)
    if ranks_per_case != "auto":
        per_case = resolve_ranks_per_case(size, ranks_per_case, [g[1] for g in groups], grid)
        return [(per_case, list(range(len(groups))))]
    phases = {}
    for i, (_, geom, _) in enumerate(groups):
        phases.setdefault(resolve_ranks_per_case(size, "auto", [geom], grid), []).append(i)
    return sorted(phases.items(), reverse=True)


def _phase_text(phases, size) -> str:
    """How the rank groups are laid out, phase by phase, for the run's first line."""
    parts = [f"{len(members)} groups on {_rank_groups(size // per_case, per_case)}"
             for per_case, members in phases]
    return "; then ".join(parts) if parts else "nothing to run"


def _rank_groups(n_groups: int, ranks_per_case: int) -> str:
    """``"2 rank groups of 1 rank each"``: how many geometry groups run at once, on how many."""
    return (f"{n_groups} rank group{'s' if n_groups != 1 else ''} of {ranks_per_case} "
            f"rank{'s' if ranks_per_case != 1 else ''}" + (" each" if n_groups != 1 else ""))


class _Progress:
    """Rank 0's progress: a tqdm bar on a terminal, one plain line per group otherwise
    (logs, batch jobs); and the memory of a stream that went away (a closed pipe).

    A lost stream must end the run (its exit status is what a pipeline or a batch
    system sees), but not in the middle of a group: the scheduler asks :meth:`lost`
    after each group (:mod:`sphstudy.parallel.schedule`) and tells every rank.  The ETA is the
    elapsed time scaled by the cost model's share of the work still to do.
    """

    def __init__(self, log, silent: bool, total: int):
        self.log, self.silent, self.total, self.failure, self.bar = log, silent, total, None, None
        if not silent and getattr(log, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = self._guard(lambda: tqdm(
                total=total, file=log, unit="case", dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} cases [{elapsed}{postfix}]"))

    def _guard(self, action):
        if self.silent or self.failure is not None:
            return None
        try:
            return action()
        except (OSError, ValueError) as exc:  # EPIPE, EIO, a closed file object
            self.failure = exc
            return None

    def __call__(self, text: str) -> None:
        if self.bar is not None:
            self._guard(lambda: self.bar.write(text, file=self.log))
        else:
            self._guard(lambda: print(text, file=self.log, flush=True))

    def update(self, finished, elapsed, done_share, groups_done, groups) -> None:
        eta = elapsed * (1.0 - done_share) / done_share if done_share > 0 else float("nan")
        where = f"group {groups_done}/{groups}, ETA {eta:.1f} s (cost model)"
        if self.bar is not None:
            def advance():
                self.bar.set_postfix_str(where, refresh=False)
                self.bar.update(finished - self.bar.n)

            self._guard(advance)
        else:
            self(f"sphstudy: {finished}/{self.total} cases, {where}, elapsed {elapsed:.2f} s")

    def close(self) -> None:
        if self.bar is not None:
            self._guard(self.bar.close)
            self.bar = None

    def lost(self, journal, output, in_memory) -> str | None:
        if self.failure is None:
            return None
        where = "" if in_memory else f" (in {journal.path} and {output})"
        return (f"the output stream went away ({self.failure.__class__.__name__}: "
                f"{self.failure}); stopped after {len(journal.records)} finished cases{where} "
                "— rerun the same command to resume")  # fmt: skip


def _say_dropped(journal, output, log) -> None:
    """One line on the corrupt journal lines a run dropped (--drop-corrupt-journal-lines)."""
    n = len(journal.dropped)
    lines = "; ".join(f"line {number}: {case}" for number, case in journal.dropped)
    back = (f"{journal.recovered} case{'s' if journal.recovered != 1 else ''} taken back from "
            f"the checksummed copy in {output}" if journal.recovered else
            f"{output} holds no copy of them")  # fmt: skip
    try:
        print(f"sphstudy: dropped {n} corrupt journal line{'s' if n != 1 else ''} of "
              f"{journal.path} ({lines}); every good line kept, {back}, any other case "
              "lost is recomputed", file=log, flush=True)  # fmt: skip
    except OSError:
        pass  # stderr is gone; the dropped lines cost no finished work, so the run goes on


def _write_quietly(write, output, campaign, journal, size) -> None:
    try:
        write(output, campaign, journal, size)
    except OSError:
        pass  # the journal holds every finished case; the rerun rewrites the file


def _write_failure(exc: OSError, journal) -> str:
    """The message for a write that failed mid-campaign: what failed, what is safe, what next."""
    return (f"writing results failed: {exc.strerror} ({exc.filename}); the "
            f"{len(journal.records)} cases finished before are safe in {journal.path} — free "
            "space or fix the directory, then rerun the same command to resume")


# ------------------------------------------------------------------ planning
# Cost model, calibrated on this project's 2-core machine (one core, 2026-12-15, the
# specialised passes): seconds per pair interaction of a whole case — its pass and its
# share of lattice, halo, norms and records (`sphstudy bench --whole-run --n 128`: 9.6e-9
# pass + 5e-9 the rest per pair for `standard`), the corrected and rk1 classes adding
# their passes' extra (1.68× and 2.65× the standard pass, `sphstudy bench --n 96`); the
# disorder statistics, once per set, 0.9 of a basic case (7.0 s of a 9.6e-9 × 5.3e8 case);
# bytes per particle for the positions, volumes, fields, sort copies and outputs of a
# fused pass.
SECONDS_PER_PAIR = {"basic": 1.5e-8, "corrected": 2.2e-8, "rk1": 3.2e-8}
DISORDER_CASES = 0.9
BYTES_PER_PARTICLE = 400
# a sampled site: its position (Philox), its place in a batch's cell list, the
# candidate tests of the targets' walks; measured with campaigns/sampled_1024.toml
# (44 s for 1.1e8 sites per rank, 2 ranks on this 2-vCPU machine)
SECONDS_PER_SAMPLED_SITE = 4e-7
# per case, what no timing of a record holds besides the books (the record's assembly,
# its progress share): a short campaign's running time less the Σ of its groups' timed
# parts and rank 0's books, over its cases, on one rank (`sphstudy run
# campaigns/seed3_disorder_1d.toml`: 0.6 ms a case; seed2_h_1d 1.3 ms)
UNTIMED_SECONDS_PER_CASE = 7e-4
# a case's groups and attributes in an HDF5 rewrite (store._write_cases: 5.7–7.4 ms a case
# for the records of seed1_dx_1d, seed3_disorder_1d and seed3_disorder_3d)
HDF5_SECONDS_PER_CASE = 6e-3


def _group_cost(kernels, geom, cases, settings) -> dict:
    """The cost model's row for one geometry group: particles, pairs, memory, seconds."""
    kappa = max(k.kappa for k in kernels)
    neighbours = (4.0 / 3.0 * math.pi if geom.dim == 3 else math.pi if geom.dim == 2
                  else 2.0) * (kappa / geom.dx_over_h) ** geom.dim  # fmt: skip
    scene = scene_of(cases[0].params)
    particles = geom.n_particles
    estimators = {c.estimator for c in cases}
    if scene.dynamic:  # a run per case: its own model of the seconds, its particles once
        built, pairs = particles, particles * neighbours
        seconds = len(cases) * scene.cost_seconds(geom)
        kernels_held = 1
    else:
        built, pairs, seconds = _static_cost(scene, kernels, geom, cases, settings, kappa,
                                             neighbours, estimators)  # fmt: skip
        kernels_held = max(1, len(kernels))
    memory = built * BYTES_PER_PARTICLE * kernels_held
    values = {axis: sorted({c.params[axis] for c in cases if axis in c.params})
              for axis in ("h_over_lambda", "sigma_over_dx", "seed")}  # fmt: skip
    return {"cases": len(cases), "kernels": [k.label for k in kernels],
            "estimators": sorted(estimators), "n": geom.n, "dim": geom.dim,
            "h_over_lambda": values["h_over_lambda"], "sigma_over_dx": values["sigma_over_dx"],
            "seeds": values["seed"],
            "particles": particles, "pairs": pairs, "memory_bytes": memory,
            "seconds": seconds, "example": cases[0].name}  # fmt: skip


def _static_cost(scene, kernels, geom, cases, settings, kappa, neighbours, estimators):
    """``(particles built, pairs, seconds)`` of a particle set's group (:func:`_group_cost`)."""
    halo = scene.halo_fraction(geom, kappa)
    particles = geom.n_particles
    built, evaluated, build_seconds = particles * halo, particles, 0.0
    p = cases[0].params
    perfect, sampled = _set_kind(p, geom, settings)
    if sampled:  # only the targets' neighbourhoods
        sites = (2 * sample_reach(geom, p["sigma_over_dx"], p["volume"]) + 1) ** geom.dim
        evaluated = settings["targets"]
        built = min(evaluated * sites, max(sites, SAMPLE_BATCH_SITES))  # one batch at a time
        build_seconds = evaluated * sites * SECONDS_PER_SAMPLED_SITE
    pairs = evaluated * neighbours
    if settings["timing"] == "separate":  # one pass per case
        seconds = sum(pairs * SECONDS_PER_PAIR[cost_class({c.estimator})]
                      + build_seconds for c in cases)  # fmt: skip
    else:
        seconds = pairs * len(kernels) * SECONDS_PER_PAIR[cost_class(estimators)] + build_seconds
    # the disorder statistics, once per set: none asked for, or a perfect lattice's one particle
    if not sampled and settings.get("disorder_statistics", DISORDER_STATISTICS) and not perfect:
        seconds += DISORDER_CASES * pairs * len(kernels) * SECONDS_PER_PAIR["basic"]
    return built, pairs, seconds


def plan_campaign(campaign, memory_budget_bytes: float):
    """Geometry groups with particles, pairs, memory and time estimates; refuses over budget."""
    rows = [_group_cost(kernels, geom, cases, campaign.settings)
            for kernels, geom, cases in _group_cases(list(campaign.cases),
                                                     box_limit(campaign.settings))]  # fmt: skip
    worst = max(rows, key=lambda r: r["memory_bytes"])
    if worst["memory_bytes"] > memory_budget_bytes:
        raise ValueError(
            f"case {worst['example']} needs about {worst['memory_bytes'] / 2**30:.1f} GiB, over "
            f"the memory budget of {memory_budget_bytes / 2**30:.1f} GiB (--memory-budget-gib)"
        )
    return rows


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` → ``(I, N)``: shard I (counted from 0, as Slurm counts array tasks) of N.

    Raises
    ------
    ValueError
        Anything but two integers with 0 ≤ I < N; the message shows the form.
    """
    index, sep, count = str(text).partition("/")
    try:
        index, count = int(index), int(count)
    except ValueError:
        index = count = -1
    if not sep or count < 1 or not 0 <= index < count:
        raise ValueError(f"--shard must be I/N with 0 <= I < N (e.g. 0/4 .. 3/4, the Slurm "
                         f"array index over N shards), got {text!r}")  # fmt: skip
    return index, count


def plan_shards(campaign, count: int) -> list[list[dict]]:
    """Split a campaign into ``count`` shards of whole geometry groups, balanced by the cost model.

    Greedy longest-processing-time assignment: groups in decreasing estimated time (ties in
    the planner's order), each to the shard with the least load so far (ties to the lowest
    index).  The split depends only on the spec, never on what is already done, so a rerun
    of a shard recomputes exactly its own missing cases.  Groups are not split, because the
    cases of one group share one particle set, halo and neighbour search.

    Returns
    -------
    list of list of dict
        Per shard, the plan rows (see :func:`plan_campaign`) of its groups, each with the
        group's cases under ``"members"``.

    Raises
    ------
    ValueError
        More shards than geometry groups (some shard would have nothing to do).
    """
    groups = _group_cases(list(campaign.cases), box_limit(campaign.settings))
    if not 1 <= count <= len(groups):
        raise ValueError(f"campaign {campaign.name} has {len(groups)} geometry groups (cases "
                         f"sharing one particle set), so it splits into 1 to {len(groups)} "
                         f"shards; got {count}")  # fmt: skip
    rows = [_group_cost(kernels, geom, cases, campaign.settings) | {"members": cases}
            for kernels, geom, cases in groups]  # fmt: skip
    shards = [[] for _ in range(count)]
    loads = [0.0] * count
    for g in sorted(range(len(rows)), key=lambda g: (-rows[g]["seconds"], g)):
        target = min(range(count), key=lambda i: (loads[i], i))
        shards[target].append(rows[g])
        loads[target] += rows[g]["seconds"]
    return shards


def shard_cases(campaign, index: int, count: int) -> list:
    """The cases of shard ``index`` of ``count`` (see :func:`plan_shards`), in spec order."""
    if not 0 <= index < count:
        raise ValueError(f"shard index {index} is not in 0..{count - 1}")
    mine = {c.case_id for row in plan_shards(campaign, count)[index] for c in row["members"]}
    return [c for c in campaign.cases if c.case_id in mine]


def format_plan(campaign, rows) -> str:
    total_pairs = sum(r["pairs"] for r in rows)
    total_s = sum(r["seconds"] for r in rows)
    lines = [f"campaign {campaign.name}: {len(campaign.cases)} cases in {len(rows)} geometry "
             f"groups; {sum(r['particles'] for r in rows):,} particles, {total_pairs:.3g} pair "
             f"interactions per kernel pass, about {total_s:.0f} s on one core "
             f"(peak memory ~{max(r['memory_bytes'] for r in rows) / 2**20:.0f} MiB per group)",
             "", "| group | cases | kernels | estimators | h/λ | σ/Δx | seed | n | particles "
             "| pairs | MiB | s |",
             "|---:|---:|---|---|---|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for i, r in enumerate(rows):
        lines.append(f"| {i} | {r['cases']} | {','.join(r['kernels'])} | "
                     f"{','.join(r['estimators'])} | {_values(r['h_over_lambda'])} | "
                     f"{_values(r['sigma_over_dx'])} | {_values(r['seeds'])} | {r['n']} | "
                     f"{r['particles']:,} | {r['pairs']:.3g} | "
                     f"{r['memory_bytes'] / 2**20:.0f} | {r['seconds']:.1f} |")  # fmt: skip
    return "\n".join(lines)


def _values(values) -> str:
    """A group's values of an axis for the plan table: ``0.05``, ``0.1,0.2`` or ``—``."""
    return ",".join(f"{v:g}" for v in values) if values else "—"


def measured_group_seconds(campaign, path) -> list:
    """Each geometry group's own measured seconds (in :func:`_group_cases` order) from a
    result file of the campaign: its passes' timed parts (one per pass: a fused group's
    cases share theirs) and the disorder statistics, × the ranks the group ran on.

    Raises
    ------
    ValueError
        A group with no case in the file (the file is partial, or of another grid).
    """
    from sphstudy.campaign.store import read_cases

    records = read_cases(path)
    out = []
    for _, _, cases in _group_cases(list(campaign.cases), box_limit(campaign.settings)):
        mine = [records[c.case_id] for c in cases if c.case_id in records]
        if not mine:
            raise ValueError(f"{path} holds no case of the geometry group of {cases[0].name}; "
                             "simulate from a complete result of this campaign")  # fmt: skip
        passes = {json.dumps({k: float(v) for k, v in r["timings"].items()
                              if k in TIMING_PARTS}, sort_keys=True): r for r in mine}
        seconds = sum(sum(json.loads(key).values()) for key in passes)
        seconds += float(mine[0]["timings"].get("disorder", 0.0))
        out.append(seconds * int(mine[0]["geometry"].get("ranks", 1)))
    return out


def simulate_campaign(campaign, ranks, ranks_per_case="auto", times_from=None,
                      cores=None) -> dict:  # fmt: skip
    """Predicted wall time and efficiency of the campaign on each world size in ``ranks``,
    under the static (lockstep rounds) and the dynamic policy
    (:func:`sphstudy.parallel.schedule.simulate`).

    A group's seconds are the cost model's (one core), or measured (``times_from``),
    plus :data:`UNTIMED_SECONDS_PER_CASE` for each of its cases; rank 0 rewrites the
    HDF5 file as the run does (every :data:`HDF5_REWRITE_INTERVAL_S`,
    :data:`HDF5_SECONDS_PER_CASE` for each new case); on r ranks per case a group takes its
    seconds / r (the boxes scale as the issue-7 strong-scaling bench measures, ~1.8× on 2
    ranks; taken as perfect here).  ``cores``: the cores the ranks share (default: one
    each); with more ranks than cores every rank runs at cores / ranks of a core (MPICH's
    waiting ranks poll, so all of them stay runnable).
    """
    groups = _group_cases(list(campaign.cases), box_limit(campaign.settings))
    if times_from is None:
        seconds = [_group_cost(*g, campaign.settings)["seconds"] for g in groups]
        source = "the cost model (`sphstudy plan`)"
    else:
        seconds = measured_group_seconds(campaign, times_from)
        source = f"measured in {times_from}"
    seconds = [s + UNTIMED_SECONDS_PER_CASE * len(g[2]) for s, g in zip(seconds, groups,
                                                                         strict=True)]
    rows = []
    for size in ranks:
        phases = _phases(size, ranks_per_case, groups, None)
        walls = {"static": 0.0, "dynamic": 0.0}
        slowdown = oversubscription(size, cores)
        for per_case, members in phases:  # phase after phase, as the run does
            costs = [seconds[i] / per_case for i in members]
            cases = [len(groups[i][2]) for i in members]
            for policy in walls:
                walls[policy] += slowdown * simulate(
                    costs, size // per_case, policy, cases=cases,
                    write_seconds=HDF5_SECONDS_PER_CASE)["seconds"]  # fmt: skip
        total = sum(seconds)
        rows.append({"ranks": size,
                     "ranks_per_case": ",".join(str(p) for p, _ in phases),
                     "rank_groups": ",".join(str(size // p) for p, _ in phases),
                     "static_seconds": walls["static"],
                     "static_efficiency": total / (size * walls["static"]),
                     "dynamic_seconds": walls["dynamic"],
                     "dynamic_efficiency": total / (size * walls["dynamic"])})  # fmt: skip
    return {"groups": len(groups), "seconds": sum(seconds), "source": source, "rows": rows,
            "cores": cores}


def format_simulation(campaign, result) -> str:
    lines = [f"campaign {campaign.name}: {len(campaign.cases)} cases in {result['groups']} "
             f"geometry groups, {result['seconds']:.1f} core-seconds ({result['source']})",
             "", "| ranks | per case | rank groups | static s | static eff. | dynamic s | "
             "dynamic eff. |", "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in result["rows"]:
        lines.append(f"| {r['ranks']} | {r['ranks_per_case']} | {r['rank_groups']} | "
                     f"{r['static_seconds']:.2f} | {r['static_efficiency']:.0%} | "
                     f"{r['dynamic_seconds']:.2f} | {r['dynamic_efficiency']:.0%} |")
    lines += ["", "efficiency: core-seconds / (ranks × wall); static: lockstep rounds of one "
              "group per rank group; dynamic: sphstudy's scheduler (sphstudy/parallel/schedule.py: "
              "rank 0 computes and keeps the books, and rewrites the HDF5 file every "
              f"{HDF5_REWRITE_INTERVAL_S:.0f} s at {HDF5_SECONDS_PER_CASE * 1e3:.0f} ms a new "
              f"case); each case carries {UNTIMED_SECONDS_PER_CASE * 1e3:.1f} ms no timing "
              "holds; "
              + (f"the ranks share {result['cores']} cores" if result.get("cores")
                 else "a core per rank")]  # fmt: skip
    return "\n".join(lines)
