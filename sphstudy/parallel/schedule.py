r"""Dynamic scheduling of geometry groups over rank groups, and its simulator.

A campaign is a list of geometry groups (cases sharing one particle set) of very
unequal cost, run on rank groups of ``ranks_per_case`` ranks each.  The rank group of
world rank 0 both computes and keeps the books (the journal, the HDF5 file, progress),
so no rank is lost to scheduling on a small machine; the others are workers.

**Protocol** (point-to-point on the world communicator, tags ``GRANT`` and ``REPORT``):

* rank 0 decides between its own groups (:class:`Planner`): it takes the largest group
  left (by the cost model) and grants each worker's leader the next ones until that
  worker is estimated to be busy past rank 0's next look at its mailbox;
* a worker runs its granted groups back to back and sends each group's records (a
  non-blocking send, stamped with the time it finished), so it never waits for rank 0
  while it holds work;
* when nothing is left, a worker whose grants are all reported gets ``stop`` (with the
  run's error, if a write failed or the output stream was lost), ends with a ``DONE``
  report, and rank 0 returns once every worker has said ``DONE``.

No global barrier per group: a worker waits only when it has nothing granted.  MPI's
passive-target one-sided operations (a fetch-and-add counter) were measured first:
MPICH completes them only when the target enters MPI, i.e. after rank 0's current group
(2.0 s of a 2.0 s busy target, ``tools/mpi_progress.py``), and its asynchronous
progress thread, which would fix that, halves the throughput of 2 ranks on 2 cores.

:func:`simulate` replays the same policy, and the static lockstep rounds it replaces,
on per-group costs (the cost model's or measured ones), for any number of rank groups.
"""

from __future__ import annotations

import heapq
import time
from collections import deque

# mpi4py is imported inside the book-keeper, which runs in an MPI job: `sphstudy plan` and
# simulate() import this module without starting MPI (see sphstudy.parallel.domain)

__all__ = ["run_groups", "simulate", "oversubscription", "Planner", "SERVE_SECONDS"]

GRANT, REPORT = 71, 72
DONE = "done"
# rank 0's time to take one worker's report into the books (journal lines, one fsync, the
# progress line): 0.6–0.8 ms per report (``tools/measure_bookkeeping.py``) over the 200 groups of
# `sphstudy bench --campaign-scaling` on this machine (HDF5 rewrites, every 10 s, apart)
SERVE_SECONDS = 6e-4
# rank 0 rewrites the HDF5 file after a group's books when this long has passed since the
# last rewrite (sphstudy.campaign.runner)
REWRITE_INTERVAL_S = 10.0


class Planner:
    """The scheduling policy, shared by the run (:func:`run_groups`) and :func:`simulate`.

    World rank 0 is free at ``now`` (between its own groups): it takes the front group
    of the queue (largest first) itself, and each worker is granted the next ones while
    it would otherwise idle through most of the next one before ``now + SLACK × cost`` of
    rank 0's group — the moment rank 0 will next read its mailbox — so no worker waits
    long for rank 0 while rank 0 computes, and none is handed work that another could
    start sooner.
    Estimates are the cost model's; each report corrects a worker's estimate with the
    time it really finished (list scheduling on the cost model, LPT order).
    """

    SLACK = 1.25  # rank 0's own group may run longer than its estimate

    def __init__(self, costs, workers):
        self.costs = [float(c) for c in costs]
        self.queue = deque(sorted(range(len(self.costs)), key=lambda i: (-self.costs[i], i)))
        self.held = {w: deque() for w in workers}  # granted, not yet reported, in order
        self.dry = {w: 0.0 for w in workers}  # when each is estimated to run out of work

    def report(self, worker, when: float) -> None:
        """``worker`` finished its oldest granted group at ``when``."""
        self.held[worker].popleft()
        self.dry[worker] = when + sum(self.costs[i] for i in self.held[worker])

    def decide(self, now: float):
        """``(grants {worker: [group, …]}, rank 0's next group or None)``."""
        grants = {}
        own = self.queue.popleft() if self.queue else None
        if own is not None:
            horizon = now + self.SLACK * self.costs[own]
            # each next group to the worker that runs dry first (list scheduling), while it
            # would run dry before rank 0 is back — with a group in hand beyond that while
            # the queue is long (a report and its answer take rank 0 a moment), and in the
            # end game only where it would otherwise idle through most of the group
            while self.queue and self.dry:
                worker = min(self.dry, key=lambda w: (max(self.dry[w], now), w))
                group = self.queue[0]
                start = max(self.dry[worker], now)
                long = len(self.queue) >= 2 * (len(self.dry) + 1)
                if start + (0.0 if long else 0.5 * self.costs[group]) >= horizon:
                    break
                self.queue.popleft()
                self.held[worker].append(group)
                self.dry[worker] = start + self.costs[group]
                grants.setdefault(worker, []).append(group)
        return grants, own

    def busy(self) -> bool:
        return any(self.held.values())


def run_groups(costs, n_groups, run, on_records, comm, group_comm, color, ranks_per_case):
    """Run every geometry group (estimated ``costs`` in seconds) by :class:`Planner`.

    Parameters
    ----------
    run : callable
        ``run(index) -> records``, collective over ``group_comm``; its leader's records
        count (the other members' are ignored).
    on_records : callable
        ``on_records(index, records) -> error or None`` on world rank 0: journal them;
        an error (a failed write, a lost stream) stops the run.
    n_groups : int
        Rank groups of ``ranks_per_case`` ranks (``color`` is this rank's; 0 holds world
        rank 0, whose leader is the book-keeper).

    Returns
    -------
    str or None
        The error that stopped the run, on every rank; None when every group ran.
    """
    if color != 0:
        return _worker(run, comm, group_comm)
    if comm.Get_rank() != 0:  # a member of rank 0's group: follow its leader
        while True:
            index, error = group_comm.bcast(None, root=0)
            if index is None:
                return error
            run(index)
    return _book_keeper(costs, n_groups, run, on_records, comm, group_comm, ranks_per_case)


def _book_keeper(costs, n_groups, run, on_records, comm, group_comm, ranks_per_case):
    from mpi4py import MPI

    workers = [c * ranks_per_case for c in range(1, n_groups)]
    planner = Planner(costs, workers)
    start = time.time()  # workers stamp reports with time.time(): one clock on every node
    state = {"error": None, "done": set(), "stopped": set()}

    def serve(block):
        status = MPI.Status()
        while block or comm.Iprobe(source=MPI.ANY_SOURCE, tag=REPORT, status=status):
            message = comm.recv(source=MPI.ANY_SOURCE, tag=REPORT, status=status)
            worker, block = status.Get_source(), False
            if message == DONE:
                state["done"].add(worker)
                continue
            index, records, when = message
            planner.report(worker, when - start)
            if state["error"] is None:
                state["error"] = on_records(index, records)

    def stop_idle():
        for worker in workers:
            if worker not in state["stopped"] and (
                    state["error"] is not None or not (planner.queue or planner.held[worker])):
                comm.send(("stop", state["error"]), dest=worker, tag=GRANT)
                state["stopped"].add(worker)

    while state["error"] is None:
        serve(block=False)
        if state["error"] is not None:
            break
        grants, own = planner.decide(time.time() - start)
        for worker, groups in grants.items():
            comm.send(groups, dest=worker, tag=GRANT)
        if own is None:
            stop_idle()
            if not planner.busy():
                break
            serve(block=True)  # nothing left for rank 0: wait for a report
            continue
        group_comm.bcast((own, None), root=0)
        records = run(own)
        state["error"] = state["error"] or on_records(own, records)
    stop_idle()
    while len(state["done"]) < len(workers):
        serve(block=True)
        stop_idle()
    group_comm.bcast((None, state["error"]), root=0)
    return state["error"]


def _worker(run, comm, group_comm):
    leader = group_comm.Get_rank() == 0
    queue, pending, error, stop = deque(), None, None, False
    while True:
        if leader:
            # take what rank 0 has sent; wait for it only with nothing granted
            while not stop and (not queue or comm.Iprobe(source=0, tag=GRANT)):
                message = comm.recv(source=0, tag=GRANT)
                if isinstance(message, tuple):  # ("stop", error)
                    stop, error = True, message[1]
                else:
                    queue.extend(message)
            index = queue.popleft() if queue and not stop else None
            group_comm.bcast((index, error), root=0)
        else:
            index, error = group_comm.bcast(None, root=0)
        if index is None:
            break
        records = run(index)
        if leader:
            if pending is not None:
                pending.wait()
            pending = comm.isend((index, records, time.time()), dest=0, tag=REPORT)
    if leader:
        if pending is not None:
            pending.wait()
        comm.send(DONE, dest=0, tag=REPORT)
    return error


# ------------------------------------------------------------------ simulation
def simulate(costs, n_groups, policy="dynamic", serve_seconds=SERVE_SECONDS,
             estimates=None, cases=None, write_seconds=0.0,
             interval=REWRITE_INTERVAL_S) -> dict:  # fmt: skip
    """Predicted wall time and efficiency of running groups of ``costs`` (seconds each) on
    ``n_groups`` rank groups.

    ``"static"``: lockstep rounds (the scheduler this one replaced), largest first, group
    i on rank group i mod N, every round as long as its slowest member plus rank 0's
    bookkeeping of the round.  ``"dynamic"``: :class:`Planner` deciding on ``estimates``
    (the cost model's; default: ``costs`` themselves) while groups take ``costs``; rank 0
    reads its mailbox only between its own groups and spends ``serve_seconds`` on the
    books of each group, its own and each worker's report.  With ``cases`` (each group's
    case count), rank 0 also rewrites the HDF5 file as the run does: after a group's
    books when ``interval`` seconds have passed since the last rewrite (and after the
    first group's), ``write_seconds`` for each case new since then.

    Returns
    -------
    dict
        ``seconds`` (the makespan), ``efficiency`` (Σ costs / (N × seconds)).
    """
    costs = [float(c) for c in costs]
    if not costs:
        return {"seconds": 0.0, "efficiency": 1.0}
    books = _Books(cases or [0] * len(costs), serve_seconds, write_seconds, interval)
    if policy == "static":
        order = sorted(range(len(costs)), key=lambda i: (-costs[i], i))
        clock = 0.0
        for start in range(0, len(order), n_groups):
            members = order[start : start + n_groups]
            clock += max(costs[i] for i in members)
            for i in members:
                clock = books.serve(i, clock)
        seconds = clock
    elif policy == "dynamic":
        seconds = _simulate_dynamic(costs, n_groups, books,
                                    costs if estimates is None else estimates)  # fmt: skip
    else:
        raise ValueError(f"policy must be static or dynamic, got {policy!r}")
    return {"seconds": seconds, "efficiency": sum(costs) / (n_groups * seconds)}


def oversubscription(ranks: int, cores: int | None) -> float:
    """How much longer everything takes when ``ranks`` share ``cores`` (None: a core
    each): each runs at cores / ranks of a core, since MPICH's waiting ranks poll and so
    stay runnable."""
    return max(1.0, ranks / cores) if cores else 1.0


class _Books:
    """Rank 0's time on a group's records: the journal, and the periodic HDF5 rewrite."""

    def __init__(self, cases, serve_seconds, write_seconds, interval):
        self.cases, self.serve_seconds = cases, serve_seconds
        self.write_seconds, self.interval = write_seconds, interval
        self.last, self.pending = -float("inf"), 0

    def serve(self, group: int, clock: float) -> float:
        """Rank 0's clock after the books of ``group``, begun at ``clock``."""
        clock += self.serve_seconds
        self.pending += self.cases[group]
        if clock - self.last >= self.interval:
            clock += self.write_seconds * self.pending
            self.last, self.pending = clock, 0
        return clock


def _simulate_dynamic(costs, n_groups, books, estimates) -> float:
    """Event-driven replay of :func:`_book_keeper` and :func:`_worker` on one clock."""
    workers = list(range(1, n_groups))
    planner = Planner(estimates, workers)
    local = {w: deque() for w in workers}  # granted, not started
    running = {}  # worker: the group it runs
    events = []  # (end of a worker's group, worker)
    clock = finish = 0.0  # rank 0's time line; the last group's end

    def begin(worker, when):
        if worker not in running and local[worker]:
            running[worker] = local[worker].popleft()
            heapq.heappush(events, (when + costs[running[worker]], worker))

    while True:
        while events and events[0][0] <= clock:  # reports waiting in rank 0's mailbox
            when, worker = heapq.heappop(events)
            group = running.pop(worker)
            finish = max(finish, when)
            begin(worker, when)  # its next granted group starts without rank 0
            planner.report(worker, when)
            clock = books.serve(group, clock)
        grants, own = planner.decide(clock)
        for worker, groups in grants.items():
            local[worker].extend(groups)
            begin(worker, clock)
        if own is None:
            if not events:
                return max(finish, clock)
            clock = max(clock, events[0][0])  # wait for the next report
            continue
        clock = books.serve(own, clock + costs[own])  # its own group, then its own books
        finish = max(finish, clock)
