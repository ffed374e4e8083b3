r"""Dynamic scheduling of geometry groups over rank groups, and its simulator.

A campaign is a list of geometry groups (cases sharing one particle set) of very
unequal cost, run on rank groups of ``ranks_per_case`` ranks each.  The rank group of
world rank 0 both computes and keeps the books (the journal, the HDF5 file, progress),
so no rank is lost to scheduling on a small machine; the others are workers.

**Protocol** (point-to-point on the world communicator, tags ``GRANT`` and ``REPORT``):

* groups are queued largest estimated cost first (the cost model, :mod:`sphstudy.runner`);
* each worker's leader is granted up to ``PREFETCH`` groups ahead, so it never waits for
  rank 0, which answers only between its own groups; after each group it sends the
  group's records (a non-blocking send, so it goes straight on with its next group) and
  rank 0 tops it up from the front of the queue;
* rank 0 itself takes groups from the *back* of the queue, the smallest, so it is back at
  its mailbox soon (and, with no workers, simply runs them all);
* when the queue is empty a worker whose grants are all reported gets ``stop`` (with the
  run's error, if a write failed or the output stream was lost), ends with a ``DONE``
  report, and rank 0 returns once every worker has said ``DONE``.

No global barrier per group: a worker waits only when it has nothing granted.  MPI's
passive-target one-sided operations (a fetch-and-add counter) were measured first:
MPICH completes them only when the target enters MPI, i.e. after rank 0's current group
(2.0 s of a 2.0 s busy target, /tmp/rma.py in the issue-21 notes), and its asynchronous
progress thread, which would fix that, halves the throughput of 2 ranks on 2 cores.

:func:`simulate` replays the same policy, and the static lockstep rounds it replaces,
on per-group costs (the cost model's or measured ones), for any number of rank groups.
"""

from __future__ import annotations

import heapq
from collections import deque

__all__ = ["run_groups", "simulate", "PREFETCH", "SERVE_SECONDS"]

GRANT, REPORT = 71, 72
PREFETCH = 2
DONE = "done"
# rank 0's time to take one worker's report into the journal (a JSON line each, one fsync
# per report): measured on this machine's disk, ~2 ms per report of a few cases
SERVE_SECONDS = 2e-3


def run_groups(n_groups, run, on_records, comm, group_comm, color, ranks_per_case, order):
    """Run geometry groups ``order`` (indices, largest first) dynamically; see module notes.

    Parameters
    ----------
    run : callable
        ``run(index) -> records``, collective over ``group_comm``; its leader's records
        count (the other members return their own, ignored).
    on_records : callable
        ``on_records(index, records) -> error or None`` on world rank 0: journal them;
        an error (a failed write, a lost stream) stops the run.
    n_groups : int
        Rank groups (``color`` is this rank's, 0 holds world rank 0).

    Returns
    -------
    str or None
        The error that stopped the run, on every rank; None when every group ran.
    """
    if color == 0:
        return _book_keeper(n_groups, run, on_records, comm, group_comm, ranks_per_case, order)
    return _worker(run, comm, group_comm)


def _book_keeper(n_groups, run, on_records, comm, group_comm, ranks_per_case, order):
    from mpi4py import MPI

    queue = deque(order)
    error = None
    if comm.Get_rank() == 0:
        workers = [c * ranks_per_case for c in range(1, n_groups)]
        granted = {w: 0 for w in workers}  # granted, not yet reported
        stopped, done = set(), set()

        def top_up(w):
            give = []
            while error is None and queue and granted[w] + len(give) < PREFETCH:
                give.append(queue.popleft())
            if give:
                comm.send(give, dest=w, tag=GRANT)
                granted[w] += len(give)
            elif w not in stopped and (granted[w] == 0 or error is not None):
                comm.send(("stop", error), dest=w, tag=GRANT)
                stopped.add(w)

        def serve(block):
            nonlocal error
            status = MPI.Status()
            while (block and len(done) < len(workers)) or comm.Iprobe(
                    source=MPI.ANY_SOURCE, tag=REPORT, status=status):  # fmt: skip
                message = comm.recv(source=MPI.ANY_SOURCE, tag=REPORT, status=status)
                w = status.Get_source()
                block = False
                if message == DONE:
                    done.add(w)
                    continue
                index, records = message
                granted[w] -= 1
                if error is None:
                    error = on_records(index, records)
                top_up(w)

        for w in workers:
            top_up(w)
        while True:
            serve(block=False)
            if error is not None or not queue:
                break
            index = queue.pop()  # the smallest: back at the mailbox soon
            group_comm.bcast((index, None), root=0)
            records = run(index)
            error = error or on_records(index, records)
        for w in workers:  # nothing left to grant (or an error): each is stopped once idle
            top_up(w)
        while len(done) < len(workers):
            serve(block=True)
            for w in workers:
                top_up(w)
        group_comm.bcast((None, error), root=0)
        return error
    while True:  # a member of rank 0's group: follow its leader
        index, error = group_comm.bcast(None, root=0)
        if index is None:
            return error
        run(index)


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
            pending = comm.isend((index, records), dest=0, tag=REPORT)
    if leader:
        if pending is not None:
            pending.wait()
        comm.send(DONE, dest=0, tag=REPORT)
    return error


# ------------------------------------------------------------------ simulation
def simulate(costs, n_groups, policy="dynamic", serve_seconds=SERVE_SECONDS) -> dict:
    """Predicted wall time and efficiency of running groups of ``costs`` (seconds each,
    largest first) on ``n_groups`` rank groups.

    ``"static"``: lockstep rounds, group i on rank group i mod N, every round as long as
    its slowest member plus rank 0's bookkeeping of the round.  ``"dynamic"``: the
    protocol of this module — workers take from the front with ``PREFETCH`` grants,
    rank 0 from the back and serves each report (``serve_seconds``) between its groups.

    Returns
    -------
    dict
        ``seconds`` (the makespan), ``efficiency`` (Σ costs / (N × seconds)).
    """
    costs = [float(c) for c in costs]
    total = sum(costs)
    if not costs:
        return {"seconds": 0.0, "efficiency": 1.0}
    if policy == "static":
        seconds = 0.0
        for start in range(0, len(costs), n_groups):
            batch = costs[start : start + n_groups]
            seconds += max(batch) + serve_seconds * len(batch)
    elif policy == "dynamic":
        seconds = _simulate_dynamic(costs, n_groups, serve_seconds)
    else:
        raise ValueError(f"policy must be static or dynamic, got {policy!r}")
    return {"seconds": seconds, "efficiency": total / (n_groups * seconds) if seconds else 1.0}


def _simulate_dynamic(costs, n_groups, serve_seconds) -> float:
    """Event-driven replay of :func:`run_groups` (rank 0's mailbox is read between its
    groups, or at once when it has nothing left to run)."""
    queue = deque(range(len(costs)))
    workers = range(1, n_groups)
    granted = {w: deque() for w in workers}
    running = {}  # worker -> end time of its current group
    events = []  # (time a report reaches rank 0, worker)
    clock0 = 0.0  # rank 0's own time line
    finish = 0.0

    def top_up(w, now):
        while queue and len(granted[w]) + (w in running) < PREFETCH:
            granted[w].append(queue.popleft())
        start_next(w, now)

    def start_next(w, now):
        if w not in running and granted[w]:
            end = now + costs[granted[w].popleft()]
            running[w] = end
            heapq.heappush(events, (end, w))

    for w in workers:
        top_up(w, 0.0)
    while queue or events:
        # serve every report that has arrived by rank 0's present moment
        while events and (events[0][0] <= clock0 or not queue):
            when, w = heapq.heappop(events)
            del running[w]
            finish = max(finish, when)
            clock0 = max(clock0, when) + serve_seconds
            start_next(w, when)  # its prefetched group starts at once, without rank 0
            top_up(w, clock0)
        if queue:
            clock0 += costs[queue.pop()]
            finish = max(finish, clock0)
    return max(finish, clock0)
