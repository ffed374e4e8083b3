"""The scheduler's message protocol (:func:`sphstudy.parallel.schedule.run_groups`) in one process.

Each world rank is a thread with an in-memory communicator that keeps MPI's rules that the
protocol relies on: point-to-point messages between a pair are received in the order sent
and matched by source and tag (``ANY_SOURCE`` matches any, ``PROC_NULL`` receives nothing
at once), a payload arrives as a copy, and a broadcast is collective: every member of the
group must enter it, and its root must be a member.  A rank that would wait for ever
waits a few seconds and fails instead, so a broken protocol fails fast rather than hangs.
"""

import pickle
import threading

import pytest
from mpi4py import MPI

from sphstudy.parallel.schedule import run_groups

WAIT_S = 5.0  # longest any rank may wait for a message or a collective


class _Post:
    """The messages in flight between the ranks of one fake world."""

    def __init__(self):
        self.messages = []  # (source, dest, tag, payload), in the order sent
        self.cond = threading.Condition()


class FakeComm:
    """The point-to-point half of a world communicator, as rank ``rank`` sees it."""

    def __init__(self, post, rank, size):
        self.post, self.rank, self.size = post, rank, size

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size

    def _check(self, rank, what):
        if not 0 <= rank < self.size:
            raise ValueError(f"{what} {rank} is not a rank of a world of {self.size}")

    def send(self, obj, dest, tag=0):
        self._check(dest, "destination")
        with self.post.cond:
            self.post.messages.append((self.rank, dest, tag, pickle.dumps(obj)))
            self.post.cond.notify_all()

    def isend(self, obj, dest, tag=0):
        self.send(obj, dest, tag)
        return _Complete()

    def _first(self, source, tag):
        for i, (src, dest, t, _) in enumerate(self.post.messages):
            if dest == self.rank and t == tag and source in (src, MPI.ANY_SOURCE):
                return i
        return None

    def Iprobe(self, source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=None):
        if source != MPI.ANY_SOURCE:
            self._check(source, "source")
        with self.post.cond:
            i = self._first(source, tag)
            if i is not None and status is not None:
                status.Set_source(self.post.messages[i][0])
            return i is not None

    def recv(self, buf=None, source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=None):
        if source == MPI.PROC_NULL:
            return None
        if source != MPI.ANY_SOURCE:
            self._check(source, "source")
        with self.post.cond:
            if not self.post.cond.wait_for(lambda: self._first(source, tag) is not None,
                                           WAIT_S):  # fmt: skip
                raise TimeoutError(f"rank {self.rank} waited for ever for tag {tag}")
            src, _, _, payload = self.post.messages.pop(self._first(source, tag))
        if status is not None:
            status.Set_source(src)
        return pickle.loads(payload)


class _Complete:
    def wait(self):
        return None


class FakeGroup:
    """A rank group's communicator: only the collective broadcast the protocol uses."""

    def __init__(self, shared, rank, size):
        self.shared, self.rank, self.size = shared, rank, size

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size

    def bcast(self, obj, root=0):
        if not 0 <= root < self.size:
            raise ValueError(f"root {root} is not a rank of a group of {self.size}")
        barrier, slot = self.shared
        if self.rank == root:
            slot["value"] = pickle.dumps(obj)
        barrier.wait()  # every member is in, the root's value is posted
        value = pickle.loads(slot["value"])
        barrier.wait()  # every member has it before the next broadcast may post
        return value


def _run_world(costs, size, ranks_per_case, fail_at=None):
    """Run ``run_groups`` on ``size`` threads; returns what each rank ran and returned,
    the books rank 0 kept, and each rank's exception (if any)."""
    n_groups = size // ranks_per_case
    colors = [min(r // ranks_per_case, n_groups - 1) for r in range(size)]
    post = _Post()
    shared = {c: (threading.Barrier(colors.count(c), timeout=WAIT_S), {})
              for c in set(colors)}  # fmt: skip
    ran, books, returned, errors = [], [], {}, {}
    lock = threading.Lock()

    def rank_main(r):
        members = [q for q in range(size) if colors[q] == colors[r]]
        group = FakeGroup(shared[colors[r]], members.index(r), len(members))

        def run(index):
            with lock:
                ran.append((index, r))
            return [{"group": index, "rank": r}]

        def on_records(index, records):
            books.append((index, records))
            return "the output stream was lost" if len(books) == fail_at else None

        try:
            returned[r] = run_groups(costs, n_groups, run, on_records, FakeComm(post, r, size),
                                     group, colors[r], ranks_per_case)  # fmt: skip
        except Exception as exc:  # noqa: BLE001 - reported by the test
            errors[r] = exc

    threads = [threading.Thread(target=rank_main, args=(r,), daemon=True) for r in range(size)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(4 * WAIT_S)
    assert not any(t.is_alive() for t in threads), "a rank never returned"
    return ran, books, returned, errors, colors


COSTS = [3.0, 0.5, 2.0, 0.2, 1.0, 0.7, 1.5, 0.1, 0.9]


@pytest.mark.parametrize("size, ranks_per_case", [(1, 1), (3, 1), (4, 2), (5, 2), (6, 3)])
def test_every_group_runs_once_on_every_rank_of_one_rank_group(size, ranks_per_case):
    # given groups of unequal cost on `size` ranks in groups of `ranks_per_case` (the last
    # group larger when they do not divide: 5 ranks in groups of 2 are {0, 1} and {2, 3, 4})
    ran, books, returned, errors, colors = _run_world(COSTS, size, ranks_per_case)
    # then every rank returns without an error …
    assert errors == {} and returned == dict.fromkeys(range(size))
    # … every group ran exactly once per member of one rank group, never split across two
    for index in range(len(COSTS)):
        ranks = sorted(r for i, r in ran if i == index)
        assert ranks == [q for q in range(size) if colors[q] == colors[ranks[0]]], (index, ran)
    # … and rank 0 booked each group once, with its leader's records (group rank 0)
    assert sorted(i for i, _ in books) == list(range(len(COSTS)))
    for index, records in books:
        leader = min(r for i, r in ran if i == index)
        assert records == [{"group": index, "rank": leader}]


@pytest.mark.parametrize("size, ranks_per_case", [(3, 1), (4, 2)])
def test_an_error_in_the_books_stops_every_rank_with_it(size, ranks_per_case):
    # given a run whose first booking fails (a lost output stream)
    ran, books, returned, errors, _ = _run_world(COSTS, size, ranks_per_case, fail_at=1)
    # then every rank returns that error, nothing is booked after it, and the groups still
    # queued never run
    assert errors == {}
    assert returned == dict.fromkeys(range(size), "the output stream was lost")
    assert len(books) == 1
    assert len({i for i, _ in ran}) < len(COSTS)
