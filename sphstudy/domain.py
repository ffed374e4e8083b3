"""Decomposition of a periodic box over ranks: halo (ghost) particles and reductions.

Issue 2 provides the single-rank case as pure functions: periodic images of the
owned particles that lie within the halo width of the box become ghosts, so
the neighbour search and the estimators never wrap.  The MPI ``Domain`` object
(Cartesian communicator, migration, halo exchange across ranks) builds on the
same functions.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["Halo", "periodic_ghosts"]


@dataclass(frozen=True)
class Halo:
    """Owned particles followed by their ghosts.

    Attributes
    ----------
    positions : (n_owned + n_ghost, d) float
    source : (n_owned + n_ghost,) int64
        For each entry, the index of the owned particle it is (an image of).
    n_owned : int
    """

    positions: np.ndarray
    source: np.ndarray
    n_owned: int

    @property
    def n_ghost(self) -> int:
        return self.positions.shape[0] - self.n_owned

    def gather(self, values: np.ndarray) -> np.ndarray:
        """Owned values extended to ghosts (values of the particle each ghost images)."""
        return values[self.source]


def periodic_ghosts(positions: np.ndarray, box_length: float, width: float) -> Halo:
    """Periodic images of ``positions`` (all in [0, L)^d) that lie within ``width`` of the box.

    Every image x + L s, s ∈ {−1, 0, 1}^d \\ {0}, with all coordinates in
    [−width, L + width) is a ghost.  Requires width < L, which the box sizing
    guarantees (κh < L/2).
    """
    if not 0 < width < box_length:
        raise ValueError(f"halo width must be in (0, L={box_length}), got {width}")
    n, dim = positions.shape
    ghost_pos = [positions]
    ghost_src = [np.arange(n, dtype=np.int64)]
    for shift in itertools.product((-1, 0, 1), repeat=dim):
        if not any(shift):
            continue
        moved = positions + box_length * np.array(shift, dtype=positions.dtype)
        keep = np.all((moved >= -width) & (moved < box_length + width), axis=1)
        ghost_pos.append(moved[keep])
        ghost_src.append(np.flatnonzero(keep))
    return Halo(np.concatenate(ghost_pos), np.concatenate(ghost_src), n)
