"""A dynamic scene's cases run one by one on a rank group: failures agreed, records made.

Shared by the scenes that are runs rather than particle sets (:mod:`sphstudy.scenes.tube`,
:mod:`sphstudy.scenes.vortex`): each case gets its own :class:`~sphstudy.parallel.domain.
Domain`; a run that fails — a state its equations cannot continue, a time step collapsing —
is recorded as ``failed`` with its reason and NaN measurements once every rank of the group
agrees (each gathers the others' failure), so the campaign goes on and a resume does not
retry it (``--force`` does).  Its top imports nothing heavy (the spec layer reads
:func:`check_unread_axes`); the decomposition is imported where a run starts.
"""

from __future__ import annotations

import math
import time

__all__ = ["UNREAD_AXES", "check_unread_axes", "run_cases", "run_record", "progress_to",
           "heartbeat"]

# Where a long run's progress lines go (the campaign runner sets it: None when quiet), and
# how often a run says where it is: a cavity case runs for minutes to an hour, and a
# campaign's own progress moves only between geometry groups.
_PROGRESS = {"say": None}
HEARTBEAT_S = 60.0

# the grid axes a run does not read, at the only values it accepts (the schema's defaults)
UNREAD_AXES = {"volume": "nominal", "precision": "float64", "h_rule": "scene", "h_form": "gather"}


def check_unread_axes(scene: str, params: dict, why: str) -> None:
    """Refuse a case whose unread axes are off their defaults: a value other than the default
    would be a case that claims what it is not (``why``: what the run does instead)."""
    for axis, default in UNREAD_AXES.items():
        if params.get(axis, default) != default:
            raise ValueError(f"scene {scene} does not read {axis} ({why}); leave it at "
                             f"{default!r}, got {params[axis]!r}")


class progress_to:
    """``with progress_to(say):`` the runs started inside say where they are through
    ``say(text)`` (one line, the caller's stream); ``say=None`` keeps them quiet."""

    def __init__(self, say):
        self.say, self.before = say, None

    def __enter__(self):
        self.before, _PROGRESS["say"] = _PROGRESS["say"], self.say
        return self

    def __exit__(self, *exc):
        _PROGRESS["say"] = self.before


def heartbeat(what: str, comm, every: float | None = None):
    """A function ``beat(where)`` for a run's step loop: at most once every ``every``
    seconds (``HEARTBEAT_S`` by default; wall time) the first rank of ``comm`` says
    ``"sphstudy: {what}: {where()}, {elapsed} s"``; ``where`` is only called then."""
    say = _PROGRESS["say"] if comm.Get_rank() == 0 else None
    every = HEARTBEAT_S if every is None else every
    t0 = time.perf_counter()
    due = [t0 + every]

    def beat(where) -> None:
        if say is None:
            return
        now = time.perf_counter()
        if now >= due[0]:
            due[0] = now + every
            say(f"sphstudy: {what}: {where()}, {now - t0:.0f} s")

    return beat


def run_cases(geom, cases, comm, grid, run_one, metrics, checked=()) -> list:
    """A record per case of ``run_one(case, domain) -> measurements`` (root rank's, or every
    rank's); ``metrics`` are the scene's required ones (NaN on failure), ``checked`` further
    keys whose non-finite value flags a case."""
    from sphstudy.parallel.domain import Domain

    records = []
    for case in cases:
        domain = Domain.for_box(comm, geom, grid)
        t0 = time.perf_counter()
        try:
            measured, failure = run_one(case, domain), None
        except (ArithmeticError, ValueError) as exc:
            measured, failure = None, f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - t0
        failures = [f for f in comm.allgather(failure) if f]
        measured = ({k: math.nan for k in metrics} if failures
                    else comm.bcast(measured, root=0))  # fmt: skip
        records.append(run_record(case, geom, measured, seconds, comm, domain,
                                  tuple(metrics) + tuple(checked),
                                  failures[0] if failures else None))  # fmt: skip
        domain.free()
    return records


def run_record(case, geom, measured, seconds, comm, domain, checked, failure=None) -> dict:
    """The journal record of one run, in the layout every case's record has."""
    bad = [k for k in checked if k in measured and not math.isfinite(measured[k])]
    status, reason = ("non-finite", f"non-finite {', '.join(bad)}") if bad else ("ok", "")
    if failure:
        status, reason = "failed", failure[:120]
    return {
        "case_id": case.case_id, "name": case.name, "status": status, "reason": reason,
        "params": case.params,
        "geometry": geom.as_dict() | {"ranks": comm.Get_size(), "rank_grid": list(domain.dims),
                                      "exact_lattice": False},
        "metrics": measured,
        "timings": {"mode": "separate", "cases_sharing": 1, "dynamics": seconds},
        "neighbours": {},
    }  # fmt: skip
