r"""Periodic (and open) lattice particles: positions, seeded disorder, volumes.

The box a case gets (its sizing, units and wave vector) is :mod:`sphstudy.core.boxes`';
:class:`~sphstudy.core.boxes.BoxGeometry` and :func:`~sphstudy.core.boxes.size_box` are
available here too.

Disorder: every coordinate of particle ``gid`` is displaced by
:math:`\sigma\,\xi`, :math:`\xi \sim N(0,1)` drawn from the counter-based
Philox4x32-10 generator (Salmon et al., SC'11) with counter (gid, axis block)
and key (seed), so a particle's position never depends on how the box is split.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sphstudy.core.boxes import DEFAULT_MAX_PARTICLES, BoxGeometry, check_argument, size_box

__all__ = [
    "BoxGeometry",
    "size_box",
    "lattice_positions",
    "gaussian_displacements",
    "philox4x32",
    "nominal_volumes",
    "interior_mask",
    "DEFAULT_MAX_PARTICLES",
    "MAX_DISPLACEMENT",
    "sample_targets",
    "neighbourhood_sites",
    "site_positions",
]

# ---------------------------------------------------------------- Philox4x32-10
_M0 = np.uint64(0xD2511F53)
_M1 = np.uint64(0xCD9E8D57)
_W0 = np.uint32(0x9E3779B9)
_W1 = np.uint32(0xBB67AE85)
_MASK32 = np.uint64(0xFFFFFFFF)
_SHIFT32 = np.uint64(32)


@nb.njit(cache=True)
def philox4x32(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 block: four uint32 counter words and two key words in, four out.

    Salmon, Moraes, Dror & Shaw, "Parallel random numbers: as easy as 1, 2, 3", SC'11.
    """
    c0 = np.uint32(c0)
    c1 = np.uint32(c1)
    c2 = np.uint32(c2)
    c3 = np.uint32(c3)
    k0 = np.uint32(k0)
    k1 = np.uint32(k1)
    for rnd in range(10):
        if rnd > 0:
            k0 = np.uint32(k0 + _W0)
            k1 = np.uint32(k1 + _W1)
        p0 = _M0 * np.uint64(c0)
        p1 = _M1 * np.uint64(c2)
        hi0 = np.uint32(p0 >> _SHIFT32)
        lo0 = np.uint32(p0 & _MASK32)
        hi1 = np.uint32(p1 >> _SHIFT32)
        lo1 = np.uint32(p1 & _MASK32)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


@nb.njit(cache=True)
def _uniform53(a, b):
    """Uniform double in (0, 1) from two uint32 words (53 random bits, never 0 or 1)."""
    hi = np.uint64(a) >> np.uint64(5)
    lo = np.uint64(b) >> np.uint64(6)
    return (float(hi) * 67108864.0 + float(lo) + 0.5) / 9007199254740992.0


@nb.njit(cache=True)
def _displacements(gids, dim, seed):
    out = np.empty((gids.shape[0], dim))
    k0 = np.uint32(seed & 0xFFFFFFFF)
    k1 = np.uint32((seed >> 32) & 0xFFFFFFFF)
    for i in range(gids.shape[0]):
        g = gids[i]
        g0 = np.uint32(g & 0xFFFFFFFF)
        g1 = np.uint32((g >> 32) & 0xFFFFFFFF)
        for block in range((dim + 1) // 2):
            r0, r1, r2, r3 = philox4x32(g0, g1, block, 0, k0, k1)
            u1 = _uniform53(r0, r1)
            u2 = _uniform53(r2, r3)
            radius = math.sqrt(-2.0 * math.log(u1))
            angle = 2.0 * math.pi * u2
            out[i, 2 * block] = radius * math.cos(angle)
            if 2 * block + 1 < dim:
                out[i, 2 * block + 1] = radius * math.sin(angle)
    return out


def gaussian_displacements(gids: np.ndarray, dim: int, seed: int) -> np.ndarray:
    """Standard-normal displacement of each coordinate of each particle, keyed by (seed, gid).

    Box–Muller on Philox4x32-10 output: counter = (gid low, gid high, axis // 2, 0),
    key = (seed low, seed high).
    """
    check_argument(
        isinstance(seed, int | np.integer) and 0 <= seed < 2**63,
        f"seed must be an integer in [0, 2**63), got {seed!r}",
    )
    return _displacements(np.ascontiguousarray(gids, dtype=np.int64), dim, int(seed))


def lattice_positions(
    geom: BoxGeometry,
    gids: np.ndarray,
    sigma_over_dx: float = 0.0,
    seed: int = 0,
    periodic: bool = True,
) -> np.ndarray:
    """Positions of the particles with global ids ``gids``.

    Lattice point of ``gid`` = (i + ½)Δx per axis with i the base-n digits of gid
    (axis 0 fastest), then displaced by σ/Δx · Δx · ξ and, for a periodic box,
    wrapped into [0, L).
    """
    check_argument(
        isinstance(sigma_over_dx, int | float) and 0 <= sigma_over_dx <= 2,
        f"sigma_over_dx must be a number in [0, 2], got {sigma_over_dx!r}",
    )
    gids = np.asarray(gids, dtype=np.int64)
    index = np.empty((gids.size, geom.dim), dtype=np.int64)
    rest = gids.copy()
    for axis in range(geom.dim):
        index[:, axis] = rest % geom.n
        rest //= geom.n
    positions = (index + 0.5) * geom.dx
    if sigma_over_dx > 0:
        positions += sigma_over_dx * geom.dx * gaussian_displacements(gids, geom.dim, seed)
    if periodic and sigma_over_dx > 0:  # the sites themselves lie inside [0, L) already
        positions = np.mod(positions, geom.box_length)
        # np.mod can return L itself for tiny negative inputs
        positions[positions >= geom.box_length] = 0.0
    return positions


# Box–Muller on _uniform53 (u₁ ≥ 2^-54) bounds every displacement coordinate:
# |ξ| ≤ √(−2 ln 2^-54) ≈ 8.65, so a particle is never farther than this many σ from
# its lattice site.  Sampled evaluation relies on it to know which sites can matter.
MAX_DISPLACEMENT = math.sqrt(-2.0 * math.log(2.0**-54))


def sample_targets(geom: BoxGeometry, count: int, sample_seed: int) -> np.ndarray:
    """``count`` distinct global ids drawn uniformly from the box, sorted.

    Drawn in O(count) memory (rejection of repeats), so a 10⁹-particle box needs no
    array of its size.
    """
    total = geom.n_particles
    check_argument(isinstance(count, int) and 1 <= count <= total,
             f"targets must be an integer in [1, {total:,}] (the box's particles), "
             f"got {count!r}")  # fmt: skip
    rng = np.random.default_rng([int(sample_seed), 0x5A3D])
    chosen = np.unique(rng.integers(0, total, size=count))
    while chosen.size < count:
        more = rng.integers(0, total, size=count - chosen.size)
        chosen = np.unique(np.concatenate([chosen, more]))
    return chosen


def _digits(geom, gids):
    index = np.empty((gids.size, geom.dim), dtype=np.int64)
    rest = np.asarray(gids, dtype=np.int64).copy()
    for axis in range(geom.dim):
        index[:, axis] = rest % geom.n
        rest //= geom.n
    return index


@nb.njit(cache=True)
def _neighbourhood_keys(targets, offsets, reach, weights):
    """Key Σ_i (t_i + o_i + reach) base^i of every target t and offset o."""
    n_t, dim = targets.shape
    n_o = offsets.shape[0]
    keys = np.empty(n_t * n_o, dtype=np.int64)
    for t in range(n_t):
        for o in range(n_o):
            key = 0
            for i in range(dim):
                key += (targets[t, i] + offsets[o, i] + reach) * weights[i]
            keys[t * n_o + o] = key
    return keys


def neighbourhood_sites(geom: BoxGeometry, target_gids, reach: int) -> np.ndarray:
    """Lattice sites (unwrapped integer indices) within ``reach`` per axis of the targets.

    The targets' own sites come first, in the order given; every other site once.
    Indices are not wrapped into the box: a site beyond the boundary is a periodic
    image, placed where it acts on the target.
    """
    targets = _digits(geom, np.asarray(target_gids, dtype=np.int64))
    span = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(*([span] * geom.dim), indexing="ij"), -1).reshape(-1, geom.dim)
    # one int64 key per unwrapped site, so the union is a fast 1-D unique
    base = geom.n + 2 * reach
    weights = base ** np.arange(geom.dim, dtype=np.int64)
    target_keys = (targets + reach) @ weights
    keys = _neighbourhood_keys(targets, offsets, reach, weights)
    # sort-based union (numpy's hashing unique is several times slower on 4e6 keys)
    keys.sort()
    keep = np.empty(keys.size, dtype=bool)
    keep[:1] = True
    np.not_equal(keys[1:], keys[:-1], out=keep[1:])
    keys = keys[keep]
    keep = np.ones(keys.size, dtype=bool)
    keep[np.searchsorted(keys, target_keys)] = False  # every target's site is among them
    ordered = np.concatenate([target_keys, keys[keep]])
    sites = np.empty((ordered.size, geom.dim), dtype=np.int64)
    rest = ordered.copy()
    for axis in range(geom.dim):
        sites[:, axis] = rest % base - reach
        rest //= base
    return sites


def site_positions(geom: BoxGeometry, sites, sigma_over_dx: float = 0.0, seed: int = 0):
    """Positions and global ids of unwrapped lattice sites (see :func:`neighbourhood_sites`).

    The same particle as :func:`lattice_positions` gives for gid = the wrapped site,
    shifted by the site's periodic image.
    """
    sites = np.asarray(sites, dtype=np.int64)
    gids = np.zeros(sites.shape[0], dtype=np.int64)
    for axis in range(geom.dim - 1, -1, -1):
        gids = gids * geom.n + np.mod(sites[:, axis], geom.n)
    positions = (sites + 0.5) * geom.dx
    if sigma_over_dx > 0:
        positions += sigma_over_dx * geom.dx * gaussian_displacements(gids, geom.dim, seed)
    return positions, gids


def nominal_volumes(geom: BoxGeometry, count: int) -> np.ndarray:
    """V_b = Δx^d for every particle (the seed's choice)."""
    return np.full(count, geom.dx**geom.dim)


def interior_mask(positions: np.ndarray, lower, upper, radius: float) -> np.ndarray:
    """Particles whose whole support ball lies inside the box [lower, upper]^d.

    For open (non-periodic) boxes: only these are evaluated, so no estimate sees
    the edge of the particle distribution.
    """
    return np.all((positions - radius >= lower) & (positions + radius <= upper), axis=1)
