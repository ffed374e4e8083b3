"""The decomposed box's particle traffic (sphstudy.parallel.domain) on several ranks in one process.

Each rank is a thread with an in-memory communicator that does what MPI's collectives do
for the calls the Domain makes (a Cartesian communicator without reordering, Alltoall,
Alltoallv, allgather, allreduce, Allreduce): every rank must enter each collective, and a
rank that waits for ever fails after a few seconds.  Each exchange is then checked against
its definition by brute force over all the particles of all ranks: a rank's ghosts are
exactly the images x − sL (s = 0 from other ranks) that lie within the halo width of its
slab, nothing else and nothing twice; migration leaves every particle on the rank whose slab
holds it, with its fields.
"""

import itertools
import threading

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.parallel.domain import Domain, periodic_ghosts

WAIT_S = 10.0


class FakeWorld:
    """What the ranks of one in-process world share: one slot each and a barrier."""

    def __init__(self, size):
        self.size = size
        self.slots = [None] * size
        self.barrier = threading.Barrier(size, timeout=WAIT_S)


class FakeComm:
    """One rank's view of a FakeWorld, with the collectives :class:`Domain` calls."""

    def __init__(self, world, rank):
        self.world, self.rank = world, rank

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.world.size

    def Create_cart(self, dims, periods=None, reorder=False):
        assert not reorder and int(np.prod(dims)) == self.world.size
        return FakeComm(self.world, self.rank)

    def Free(self):
        pass

    def _everyones(self, value):
        """Each rank's ``value``, in rank order (the collective's one round)."""
        self.world.slots[self.rank] = value
        self.world.barrier.wait()
        out = list(self.world.slots)
        self.world.barrier.wait()
        return out

    def Alltoall(self, send, recv):
        sent = self._everyones(np.array(send, copy=True))
        recv[:] = [sent[i][self.rank] for i in range(self.world.size)]

    def Alltoallv(self, send, recv):
        (sbuf, (sc, sd), _), (rbuf, (rc, rd), _) = send, recv
        sent = self._everyones((np.array(sbuf, copy=True), np.asarray(sc), np.asarray(sd)))
        for i, (buf, counts, displs) in enumerate(sent):
            piece = buf[displs[self.rank]: displs[self.rank] + counts[self.rank]]
            assert piece.size == rc[i], "receive counts do not match what was sent"
            rbuf[rd[i]: rd[i] + rc[i]] = piece

    def allgather(self, obj):
        return self._everyones(obj)

    def allreduce(self, obj, op=MPI.SUM):
        values = self._everyones(obj)
        return max(values) if op == MPI.MAX else sum(values)

    def Allreduce(self, local, total, op=MPI.SUM):
        values = np.array(self._everyones(np.array(local, copy=True)))
        total[:] = values.max(axis=0) if op == MPI.MAX else values.sum(axis=0)


def _on_ranks(size, body):
    """``body(comm)`` on ``size`` threads; each rank's result, or the first error raised."""
    world = FakeWorld(size)
    results, errors = {}, []

    def main(rank):
        try:
            results[rank] = body(FakeComm(world, rank))
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)
            world.barrier.abort()

    threads = [threading.Thread(target=main, args=(r,), daemon=True) for r in range(size)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(3 * WAIT_S)
    assert not any(t.is_alive() for t in threads), "a rank never returned"
    if errors:
        raise errors[0]
    return [results[r] for r in range(size)]


def _particles(dim, lengths, n, seed):
    rng = np.random.default_rng(seed)
    return rng.random((n, dim)) * lengths, np.arange(n, dtype=np.int64) * 7 + 3


def _expected_ghosts(positions, gids, lengths, periodic, lower, upper, reach, own):
    """Every image x − sL within ``reach`` of the slab [lower, upper), own originals out."""
    ranges = [(-1, 0, 1) if p else (0,) for p in periodic]
    found = []
    for shift in itertools.product(*ranges):
        moved = positions - np.array(shift) * lengths
        lo = np.where(~periodic & (lower == 0), -np.inf, lower - reach)
        hi = np.where(~periodic & (upper >= lengths), np.inf, upper + reach)
        keep = np.all((moved >= lo) & (moved < hi), axis=1)
        if not any(shift):
            keep &= ~own
        found += [(int(g), *np.round(x, 9)) for g, x in zip(gids[keep], moved[keep], strict=True)]
    return sorted(found)


CASES = [  # dim, ranks, grid, periodic, box lengths, halo width
    (2, 1, None, (True, True), (1.0, 1.0), 0.3),
    (2, 4, (2, 2), (True, True), (1.0, 1.0), 0.2),
    (2, 3, (3, 1), (True, True), (1.5, 1.0), 0.45),
    (2, 4, (4, 1), (True, True), (2.0, 2.0), 0.7),  # wider than a slab (0.5): two slabs over
    (2, 2, (2, 1), (True, False), (1.0, 2.0), 0.3),  # an open axis: no images along it
    (2, 2, (1, 2), (True, False), (1.0, 2.0), 0.3),  # the open axis split
    (3, 4, (2, 2, 1), (True, True, True), (8.0, 8.0, 8.0), 2.5),  # lengths in other units
]


@pytest.mark.parametrize("supports", [False, True], ids=["one-width", "per-particle"])
@pytest.mark.parametrize("dim, size, grid, periodic, lengths, width", CASES)
def test_a_halo_holds_every_image_within_its_width_and_no_other(dim, size, grid, periodic,
                                                                lengths, width, supports):
    # given particles scattered over a box (beyond the faces of an open axis too), moved to
    # their ranks, with one halo width or a support per particle (up to that width)
    lengths, periodic = np.array(lengths), np.array(periodic)
    everything, all_gids = _particles(dim, lengths, 120, seed=dim + size)
    everything[:, ~periodic] = everything[:, ~periodic] * 2.0 - 0.5 * lengths[~periodic]
    radius = width * np.linspace(0.5, 1.0, len(all_gids))

    def body(comm):
        domain = Domain(comm, dim, 4, lengths, grid, periodic)
        mine = slice(domain.rank, None, domain.comm.Get_size())  # each rank starts with some
        pos, gids, own_radius = domain.migrate(everything[mine], all_gids[mine], radius[mine])
        halo = domain.exchange_halo(pos, gids, width, own_radius if supports else None)
        values = halo.fill(gids * 0.5)
        return domain, pos, gids, halo, values

    for domain, pos, gids, halo, values in _on_ranks(size, body):
        n = halo.n_owned
        # then the owned come first, unchanged
        assert n == len(gids) and np.array_equal(halo.positions[:n], pos)
        # and the ghosts are the images within the width of the slab (per particle: within
        # the larger of the rank's widest support and the particle's own)
        own = np.isin(all_gids, gids)
        if supports:
            mine_widest = radius[own].max()
            reach = np.maximum(mine_widest, radius)[:, None]
        else:
            reach = width
        want = _expected_ghosts(everything, all_gids, lengths, periodic, domain.lower,
                                domain.upper, reach, own)  # fmt: skip
        got = sorted((int(g), *np.round(x, 9)) for g, x in zip(halo.gids[n:], halo.positions[n:],
                                                               strict=True))  # fmt: skip
        assert want and got == want
        # and a field sent to the ghosts is each ghost's owner's value
        np.testing.assert_array_equal(values, halo.gids * 0.5)


@pytest.mark.parametrize("size, grid", [(1, None), (3, (3, 1)), (4, (2, 2))])
def test_migration_leaves_every_particle_on_the_rank_whose_slab_holds_it(size, grid):
    # given particles scattered over a periodic box, each rank starting with some of them,
    # and a field per particle (its h) and a field that is absent (None)
    lengths = np.array([2.0, 1.0])
    everything, all_gids = _particles(2, lengths, 90, seed=11)
    h = 0.01 * all_gids

    def body(comm):
        domain = Domain(comm, 2, 6, lengths, grid)
        mine = slice(domain.rank, None, comm.Get_size())
        pos, gids, hs, none = domain.migrate(everything[mine], all_gids[mine], h[mine], None)
        return domain, pos, gids, hs, none

    seen = []
    for domain, pos, gids, hs, none in _on_ranks(size, body):
        # then each particle is in its rank's slab, sorted by gid, its field with it
        assert np.all((pos >= domain.lower) & (pos < domain.upper))
        assert np.all(np.diff(gids) > 0)
        np.testing.assert_array_equal(hs, 0.01 * gids)
        np.testing.assert_array_equal(pos, everything[np.searchsorted(all_gids, gids)])
        assert none is None
        seen += gids.tolist()
    # and none is lost or doubled
    assert sorted(seen) == all_gids.tolist()


def test_a_halo_width_must_lie_strictly_between_zero_and_half_the_periodic_box():
    # given a periodic box of side 7 (L/2 = 3.5, not an integer)
    domain = Domain(MPI.COMM_SELF, 2, 4, 7.0)
    pos, gids = _particles(2, np.array([7.0, 7.0]), 20, seed=1)
    # then a width just below L/2 is taken, and L/2 itself and 0 are refused
    halo = domain.exchange_halo(pos, gids, 3.49)
    assert halo.positions.shape[0] > 20
    for width in (3.5, 0.0):
        with pytest.raises(ValueError, match=r"halo width must be in \(0, L/2 = 3.5\)"):
            domain.exchange_halo(pos, gids, width)


def test_periodic_ghosts_are_every_image_within_the_width_of_the_box():
    # given particles in a 2D box of side 3 and a width of 0.8
    lengths, periodic = np.array([3.0, 3.0]), np.array([True, True])
    pos, gids = _particles(2, lengths, 60, seed=5)
    halo = periodic_ghosts(pos, 3.0, 0.8)
    # then the first entries are the particles, and the ghosts are the images x + sL, s ≠ 0,
    # with every coordinate in [−w, L + w), each once, with its source
    assert halo.n_owned == 60 and np.array_equal(halo.positions[:60], pos)
    got = sorted((int(gids[s]), *np.round(x, 9)) for s, x in zip(halo.source[60:],
                                                                 halo.positions[60:],
                                                                 strict=True))  # fmt: skip
    want = _expected_ghosts(pos, gids, lengths, periodic, np.zeros(2), lengths, 0.8,
                            np.ones(60, dtype=bool))  # fmt: skip
    assert got == want
    np.testing.assert_array_equal(halo.fill(gids), gids[halo.source])


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_periodic_ghosts_are_the_images_of_shifting_every_particle_in_the_same_order(dim, dtype):
    # given particles in [0, L)^d, some on the lower faces and some a rounding below L,
    # and halo widths from a sliver to nearly the box
    import itertools

    rng = np.random.default_rng(dim)
    pos = (3.0 * rng.random((400, dim))).astype(dtype)
    pos[:20], pos[20:40] = 0.0, np.nextafter(dtype(3.0), dtype(0.0))
    for width in (0.05, 0.8, 2.9):
        # when the ghosts are made from each image's face candidates
        halo = periodic_ghosts(pos, 3.0, width)
        # then they are, bit for bit and in order, what shifting every particle by every
        # s ≠ 0 and keeping the images within [−w, L + w) gives (the order is the
        # passes' summation order within a cell, so it keeps their results' bits)
        images, sources = [pos], [np.arange(len(pos))]
        for shift in itertools.product((-1, 0, 1), repeat=dim):
            if any(shift):
                moved = pos + 3.0 * np.array(shift, dtype=dtype)
                keep = np.all((moved >= -width) & (moved < 3.0 + width), axis=1)
                images.append(moved[keep])
                sources.append(np.flatnonzero(keep))
        assert np.array_equal(halo.positions, np.concatenate(images)), width
        assert np.array_equal(halo.source, np.concatenate(sources)), width


@pytest.mark.parametrize("width", [0.0, 3.0, 3.5])
def test_periodic_ghosts_refuse_a_width_outside_zero_to_the_box(width):
    pos, _ = _particles(2, np.array([3.0, 3.0]), 5, seed=2)
    with pytest.raises(ValueError, match=r"halo width must be in \(0, L=3.0\)"):
        periodic_ghosts(pos, 3.0, width)
