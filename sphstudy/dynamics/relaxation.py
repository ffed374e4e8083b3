r"""Relaxed glasses: a random periodic set integrated with damping until its disorder settles.

A glass is what a "+" form SPH code at positive pressure leaves behind (Price 2012,
§3.2.2: the pressure force of every pair repels, so particles tend towards regular
distributions); it is the particle set many codes start from (e.g. SWIFT's and
Gadget's glass files).  Here one is made by :mod:`sphstudy.dynamics.motion`:

* **start**: ``random`` — uniform positions in the box, keyed by (seed, gid)
  (the standard normal of :func:`sphstudy.core.lattice.gaussian_displacements` through its
  CDF); or ``jittered`` — the lattice with Gaussian jitter ``start_sigma_over_dx``;
* **forces**: the chosen form with :math:`P = c^2\rho` (:math:`P_0 = c^2\rho_0`), the
  relaxing kernel at the case's h, unit mass, Δx = c = 1, damping time τ (units h/c);
* **stopping rule**: every ``check_every`` steps the disorder statistics of
  :mod:`sphstudy.particles.disorder` (zeroth-moment residual and correction-matrix deviation,
  medians, nominal volumes; nearest-neighbour distance, median and 1st percentile) are
  measured (quantiles read at 1/100 decade, i.e. in steps of 2.3%); the glass has
  **settled** when, over the last ``settle_checks`` checks, the range of each of the
  first three lies within ``settle_tolerance`` of its mean (the 1st percentile, a few
  particles in a small box, is recorded but not used).  A relaxation that reaches
  ``max_steps`` first stops there, recorded as not settled.  Steps, time, the
  statistics at every check and the settled flag are kept.

**Cache.** A glass is stored once per key (kernel, d, n, Δx/h, seed and every rule
setting) in ``glass-<digest>.h5`` under the cache directory (``[scene.glass] cache``,
else ``$SPHSTUDY_GLASS_CACHE``, else ``$XDG_CACHE_HOME/sphstudy/glass`` or
``~/.cache/sphstudy/glass``), in units of Δx, rows by gid, with the SHA-256 of its
positions.  A file whose key or hash does not match, or that cannot be read, is
reported and rebuilt.  While it relaxes, the state (positions, velocities, time,
steps, the statistics so far) is checkpointed every ``checkpoint_every`` checks to
``glass-<digest>.checkpoint.h5``; a relaxation that was killed resumes from its last
checkpoint and ends bit for bit where an uninterrupted one would (on the same number
of ranks).  Files are written to a temporary name and renamed, so a reader never sees
half a file.  A glass is made on the ranks of the case that first needs it; built on
another number of ranks it would differ at round-off, amplified by the dynamics, so
the cached one is the glass of the key, with the ranks that made it recorded.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sphstudy.core.boxes import BoxGeometry

# The spec layer imports this module (the glass scene's keys are RULE_DEFAULTS), so h5py,
# scipy, the MPI layer (parallel.domain) and the numba-compiled modules (core.lattice,
# dynamics.motion, particles.case and .disorder) are imported inside the functions that
# read, start and relax a glass.

__all__ = ["GlassRule", "RULE_DEFAULTS", "glass_path", "cache_dir", "load_or_relax", "relax",
           "read_history", "STATISTICS", "FORMAT_VERSION"]  # fmt: skip

FORMAT_VERSION = 1
# the statistics of the stopping rule (keys of sphstudy.particles.disorder.finish_disorder)
STATISTICS = ("zeroth_moment_median", "matrix_deviation_median", "nn_distance_median",
              "nn_distance_p01")  # fmt: skip
# the 1st percentile is recorded but too noisy at small n to stop on (a few particles)
SETTLE_STATISTICS = STATISTICS[:3]


@dataclass(frozen=True)
class GlassRule:
    """How a glass is made (every field is part of its cache key; see the module notes)."""

    start: str = "random"
    start_sigma_over_dx: float = 0.3
    form: str = "symmetric"
    damping_time: float = 2.0  # units of h/c
    stress_epsilon: float = 0.0
    cfl: float = 0.25
    max_steps: int = 4000
    check_every: int = 25
    settle_tolerance: float = 0.05
    settle_checks: int = 4
    checkpoint_every: int = 4  # checks


RULE_DEFAULTS = asdict(GlassRule())


def cache_dir(setting: str = "") -> Path:
    """The glass cache directory (see the module notes for the order of precedence)."""
    if setting:
        return Path(setting).expanduser()
    if os.environ.get("SPHSTUDY_GLASS_CACHE"):
        return Path(os.environ["SPHSTUDY_GLASS_CACHE"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "sphstudy" / "glass"


def glass_key(kernel_label, dim, n, dx_over_h, seed, rule: GlassRule) -> dict:
    return {"format": FORMAT_VERSION, "kernel": kernel_label, "dim": int(dim), "n": int(n),
            "dx_over_h": float(dx_over_h), "seed": int(seed), "rule": asdict(rule)}


def glass_path(directory: Path, key: dict) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    return Path(directory) / f"glass-{digest}.h5"


def _checkpoint_path(path: Path) -> Path:
    return path.with_suffix(".checkpoint.h5")


HASHED_ATTRS = ("key", "info", "history_columns")  # every attribute a load reads back


def _positions_digest(positions: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(positions, dtype="<f8").tobytes()).hexdigest()


def _digest(positions_sha256: str, history: np.ndarray, attrs: dict) -> str:
    """SHA-256 of everything an entry gives back: the positions (by their own digest, so
    they are hashed once), history and the attributes (an edited ``info`` — ``settled``,
    ``steps`` — would otherwise be recorded as true)."""
    out = hashlib.sha256(positions_sha256.encode())
    out.update(np.ascontiguousarray(history, dtype="<f8").tobytes())
    for name in HASHED_ATTRS:
        out.update(b"\0" + name.encode() + b"\0" + str(attrs[name]).encode())
    return out.hexdigest()


def _on_root(comm, fn):
    """``fn()`` on rank 0, its result on every rank; an exception there is raised on every
    rank (so no rank waits in a collective for one that failed)."""
    outcome = None
    if comm.Get_rank() == 0:
        try:
            outcome = (True, fn())
        except Exception as exc:  # noqa: BLE001 - re-raised on every rank below
            outcome = (False, exc)
    ok, value = comm.bcast(outcome, root=0)
    if not ok:
        raise value
    return value


def _root_rows(comm, read):
    """This rank's block of rows of every array, and the metadata, of one ``read()`` on rank 0.

    ``read()`` returns ``(arrays, meta)`` (arrays of N rows in gid order) or None; it runs
    once, on rank 0, so every rank's rows come from one version of the file.  A failure
    there is raised on every rank.  Returns ``(rows, meta)``, or None where ``read`` did.
    """
    size = comm.Get_size()
    payload = None
    if comm.Get_rank() == 0:
        try:
            got = read()
            if got is None:
                payload = [(True, None)] * size
            else:
                arrays, meta = got
                cuts = [r * arrays[0].shape[0] // size for r in range(size + 1)]
                payload = [(True, (tuple(a[cuts[r]:cuts[r + 1]] for a in arrays), meta))
                           for r in range(size)]  # fmt: skip
        except Exception as exc:  # noqa: BLE001 - re-raised on every rank below
            payload = [(False, exc)] * size
    ok, value = comm.scatter(payload, root=0)
    if not ok:
        raise value
    return value


def _say(comm, text: str) -> None:
    if comm.Get_rank() == 0:
        print(f"sphstudy: {text}", file=sys.stderr, flush=True)


def _valid(path: Path, key: dict) -> str:
    """'' when ``path`` holds the glass of ``key`` with its hash intact; else why not."""
    import h5py

    if path.is_dir() or (path.exists() and not path.is_file()):
        raise ValueError(f"glass cache entry {path} is not a regular file (a directory?); "
                         "move it away and run again")
    if not path.exists():
        return "absent"
    try:
        with h5py.File(path, "r") as f:
            if json.loads(f.attrs["key"]) != key:
                return "its key differs"
            positions_sha256 = _positions_digest(f["positions"][...])
            if positions_sha256 != f.attrs["sha256"]:
                return "its positions do not match their stored SHA-256"
            if "entry_sha256" not in f.attrs:
                return "it was stored before its metadata was hashed"
            attrs = {name: f.attrs[name] for name in HASHED_ATTRS}
            if _digest(positions_sha256, f["history"][...], attrs) != f.attrs["entry_sha256"]:
                return "its info, key or history do not match their stored SHA-256"
    except (OSError, KeyError, ValueError) as exc:
        return f"it cannot be read ({exc})"
    return ""


def load_or_relax(comm, dim, kernel, n, dx_over_h, seed, rule: GlassRule, directory: Path):
    """A share of the rows of the glass of the key, in units of Δx: (positions, gids, info).

    Each rank of ``comm`` gets a contiguous block of gids (not yet migrated to the
    ranks that own their positions).

    Loads the cached glass when it is intact, else relaxes one (resuming from a
    checkpoint where there is one) and stores it.  ``info`` holds the relaxation's
    record: steps, time (h/c), settled, whether it was cached, the step it resumed
    from, the ranks that made it, and the statistics of its last check.
    """
    import h5py

    key = glass_key(kernel.label, dim, n, dx_over_h, seed, rule)
    path = glass_path(directory, key)
    why = _on_root(comm, lambda: _valid(path, key))
    if why and why != "absent":
        _say(comm, f"glass cache entry {path} is not usable ({why}); rebuilding it")
        _on_root(comm, lambda: path.unlink(missing_ok=True))
    if why:
        from sphstudy.parallel.domain import Domain

        domain = Domain(comm, dim, n, float(n))  # the relaxation's own units: Δx = 1
        try:
            relax(domain, kernel, n, dx_over_h, seed, rule, path, key)
        finally:
            domain.free()
    def read():
        with h5py.File(path, "r") as f:
            return (f["positions"][...],), json.loads(f.attrs["info"])

    (positions,), info = _root_rows(comm, read)
    total = n**dim
    lo = comm.Get_rank() * total // comm.Get_size()
    hi = (comm.Get_rank() + 1) * total // comm.Get_size()
    info["cached"] = not why
    return positions, np.arange(lo, hi, dtype=np.int64), info


def _start(gids, dim, n, seed, rule):
    from scipy.special import ndtr

    from sphstudy.core.lattice import gaussian_displacements

    noise = gaussian_displacements(gids, dim, seed)
    if rule.start == "random":
        return n * ndtr(noise)
    index = np.empty((gids.size, dim), dtype=np.int64)
    rest = gids.copy()
    for axis in range(dim):
        index[:, axis] = rest % n
        rest //= n
    return index + 0.5 + rule.start_sigma_over_dx * noise


def _gather_by_gid(comm, state):
    parts = comm.gather((state.gids, state.positions, state.velocities), root=0)
    if comm.Get_rank() != 0:
        return None, None
    gids = np.concatenate([p[0] for p in parts])
    order = np.argsort(gids)
    return (np.concatenate([p[1] for p in parts])[order],
            np.concatenate([p[2] for p in parts])[order])  # fmt: skip


def _write(path: Path, datasets: dict, attrs: dict) -> None:
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with h5py.File(tmp, "w") as f:
        for name, value in datasets.items():
            f.create_dataset(name, data=value, fletcher32=np.ndim(value) > 0)
        for name, value in attrs.items():
            f.attrs[name] = value
    os.replace(tmp, path)


def _settled(history, rule) -> bool:
    """Each rule statistic's range over the last ``settle_checks`` checks within
    ``settle_tolerance`` of its mean there."""
    if len(history) < rule.settle_checks + 1:  # the start is never one of the window
        return False
    window = history[-rule.settle_checks:]
    for name in SETTLE_STATISTICS:
        values = [check[name] for check in window]
        if not max(values) - min(values) <= rule.settle_tolerance * abs(sum(values) / len(values)):
            return False
    return True


def relax(domain, kernel, n, dx_over_h, seed, rule: GlassRule, path: Path, key: dict) -> dict:
    """Relax the glass of ``key`` on ``domain``'s ranks and store it at ``path``; its info."""
    import h5py

    from sphstudy.dynamics.motion import (
        Forces,
        State,
        accelerations,
        lattice_density,
        start_state,
        step,
        time_step,
    )
    from sphstudy.particles.case import ParticleSet
    from sphstudy.particles.disorder import finish_disorder, measure_disorder

    comm, dim = domain.comm, domain.dim
    t0 = time.perf_counter()
    h = 1.0 / dx_over_h
    rho0 = lattice_density(kernel, dim, 1.0, h)
    forces = Forces(kernel, h, 1.0, rho0, rho0, 1.0, rule.form, rule.stress_epsilon, 4.0, 1.0,
                    rule.damping_time * h)  # fmt: skip
    geom = BoxGeometry(dim, n, float(n), 1.0, h, dx_over_h, math.nan, math.nan, 1,
                       (1,) + (0,) * (dim - 1), kernel.kappa)  # fmt: skip
    checkpoint = _checkpoint_path(path)
    def read_checkpoint():  # one open: its rows and its step belong together
        if not checkpoint.exists():
            return None
        try:
            with h5py.File(checkpoint, "r") as f:
                if json.loads(f.attrs["key"]) != key or f["positions"].shape[0] != n**dim:
                    return None
                return ((f["positions"][...], f["velocities"][...]),
                        {"time": float(f.attrs["time"]), "steps": int(f.attrs["steps"]),
                         "ranks": int(f.attrs.get("ranks", 0)),
                         "history": json.loads(f.attrs["history"])})  # fmt: skip
        except (OSError, KeyError, ValueError) as exc:
            print(f"sphstudy: glass checkpoint {checkpoint} cannot be read ({exc}); starting "
                  "afresh", file=sys.stderr, flush=True)  # fmt: skip
            return None

    resume = _root_rows(comm, read_checkpoint)
    total = n**dim
    lo = comm.Get_rank() * total // comm.Get_size()
    hi = (comm.Get_rank() + 1) * total // comm.Get_size()
    gids = np.arange(lo, hi, dtype=np.int64)
    resumed_ranks = 0
    if resume is None:
        state = start_state(domain, _start(gids, dim, n, seed, rule), gids)
        history = []
        resumed_from = 0
    else:
        (positions, velocities), meta = resume
        state = start_state(domain, positions, gids, velocities)
        state.time, state.steps = meta["time"], meta["steps"]
        history = meta["history"]
        resumed_from, resumed_ranks = state.steps, meta["ranks"]
        _say(comm, f"glass {path.name}: resuming its relaxation from step {state.steps}"
                   + (f" (checkpointed on {resumed_ranks} ranks, now {comm.Get_size()}: the "
                      "glass is then not bit for bit an unbroken run's)"
                      if resumed_ranks != comm.Get_size() else ""))  # fmt: skip

    def check(s: State) -> None:
        halo = s.last["halo"]
        pset = ParticleSet(halo.positions, halo.n_owned, halo.n_owned, halo.gids, halo.fill,
                           geom, domain, whole_box=True, h=h)  # fmt: skip
        part, _ = measure_disorder(pset, [kernel], "nominal")
        stats = finish_disorder(part.reduced(domain), [kernel])[kernel.label]
        history.append({"step": s.steps, "time_hc": s.time / h} |
                       {name: float(stats[name]) for name in STATISTICS})  # fmt: skip

    accelerations(state, forces)
    if not history:
        check(state)
    settled = _settled(history, rule)
    while not settled and state.steps < rule.max_steps:
        step(state, forces, time_step(state, forces, rule.cfl))
        if state.steps % rule.check_every:
            continue
        check(state)
        settled = _settled(history, rule)
        if not settled and (state.steps // rule.check_every) % rule.checkpoint_every == 0:
            positions, velocities = _gather_by_gid(comm, state)
            _on_root(comm, lambda p=positions, v=velocities: _write(
                checkpoint, {"positions": p, "velocities": v},
                {"key": json.dumps(key, sort_keys=True), "time": state.time,
                 "steps": state.steps, "ranks": comm.Get_size(),
                 "history": json.dumps(history)}))  # fmt: skip
    if history[-1]["step"] != state.steps:  # max_steps off the check grid: the final state
        check(state)
    positions, _ = _gather_by_gid(comm, state)
    info = {"steps": state.steps, "time_hc": state.time / h, "settled": bool(settled),
            "resumed_from_step": resumed_from, "resumed_ranks": resumed_ranks,
            "ranks": comm.Get_size(), "seconds": time.perf_counter() - t0} | {
        f"final_{name}": history[-1][name] for name in STATISTICS}  # fmt: skip

    def store():
        wrapped = np.mod(positions, n)
        table = np.array([[c[k] for k in ("step", "time_hc", *STATISTICS)] for c in history])
        attrs = {"key": json.dumps(key, sort_keys=True), "info": json.dumps(info),
                 "history_columns": json.dumps(["step", "time_hc", *STATISTICS])}
        attrs["sha256"] = _positions_digest(wrapped)  # apart, to say which part is damaged
        attrs["entry_sha256"] = _digest(attrs["sha256"], table, attrs)
        _write(path, {"positions": wrapped, "history": table}, attrs)
        checkpoint.unlink(missing_ok=True)

    _on_root(comm, store)
    _say(comm, f"glass {path.name}: {'settled' if settled else 'NOT settled'} after "
               f"{state.steps} steps (t = {state.time / h:.1f} h/c, {info['seconds']:.1f} s)")
    return info


def read_history(path: Path) -> dict:
    """``{column: array}`` of a stored glass's checks: step, time (h/c) and every statistic."""
    import h5py

    with h5py.File(path, "r") as f:
        columns = json.loads(f.attrs["history_columns"])
        data = f["history"][...]
    return {name: data[:, i] for i, name in enumerate(columns)}
