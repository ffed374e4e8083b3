r"""SPH derivative estimates of a user's own particle set, and their errors, in one call.

:func:`estimate` takes what a user of an SPH code has — positions in a box (periodic
along any axes, or open), smoothing lengths (one, or one per particle), volumes
(optional) and the field's values at the particles — and returns every requested
gradient and Laplacian estimate, by the names campaigns use (:mod:`sphstudy.core.estimators`),
and, given the exact derivatives, their error norms.  It is the machinery of a
campaign's ``file`` scene on arrays instead of a file: the particles go through the
same :class:`~sphstudy.parallel.domain.Domain` (its periodic images for the ghosts, each
particle's own support κh_b where h varies), the same passes
(:func:`sphstudy.core.operators.evaluate`) and the same norms (:mod:`sphstudy.core.metrics`).

One process: the arrays are this process's and so are the results, in the order given.
To spread a large set over MPI ranks, write it as a snapshot
(:func:`sphstudy.particles.snapshots.write_sphstudy_snapshot`) and run a campaign with
``scene = "file"``.

Norms, for a field whose exact gradient g is given:

* ``l2`` = :math:`\sqrt{\sum_a V_a|\hat g_a - g_a|^2 / \sum_a V_a}`, in the units of the
  gradient (a campaign divides it by A₀|k|; a user's field has no such scale);
* ``l2_relative`` = the same sum over :math:`\sum_a V_a |g_a|^2`, dimensionless;
* ``linf`` = :math:`\max_a |\hat g_a - g_a|`;

and the same for each Laplacian with the exact Laplacian.  V_a are the volumes used
by the estimates (nominal or summation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from sphstudy.core import metrics
from sphstudy.core.estimators import (
    FALLBACK_BITS,
    FIXED_H_GRADIENTS,
    H_FORMS,
    LAPLACIAN_ESTIMATORS,
)
from sphstudy.core.kernels import get_kernel
from sphstudy.core.metrics import SPLIT_NORMS
from sphstudy.core.neighbours import build_cell_list
from sphstudy.core.operators import evaluate, number_density, validate_names
from sphstudy.parallel.domain import Domain

__all__ = ["estimate", "ParticleEstimates"]


@dataclass
class ParticleEstimates:
    """What :func:`estimate` returns; every per-particle array is in the input's order.

    Attributes
    ----------
    gradients : dict
        Estimator name → (n, d) gradient estimates.
    laplacians : dict
        Estimator name → (n,) Laplacian estimates.
    volumes : (n,) array
        The volumes V_a the estimates used.
    neighbours : (n,) int array
        Neighbours of each particle within its support κh_a (itself excluded).
    fallbacks : dict
        Estimator name → particles where its matrix was too ill-conditioned to invert and
        the estimate fell back to the uncorrected form (``corrected``, ``rk1``,
        ``laplacian_corrected``); 0 for the others.
    norms : dict
        Estimator name → ``{"l2", "l2_relative", "linf"}`` (see the module notes; and any
        norm registered in ``sphstudy.core.metrics.NORMS``), for
        the gradients where ``exact_gradient`` was given and the Laplacians where
        ``exact_laplacian`` was (Laplacian names prefixed ``laplacian_``).
    """

    gradients: dict = field(default_factory=dict)
    laplacians: dict = field(default_factory=dict)
    volumes: np.ndarray | None = None
    neighbours: np.ndarray | None = None
    fallbacks: dict = field(default_factory=dict)
    norms: dict = field(default_factory=dict)


def estimate(positions, h, values, *, box=None, periodic=True, volumes=None, volume="nominal",
             kernel="cubic", gradients=("standard", "corrected"), laplacians=(),
             exact_gradient=None, exact_laplacian=None, h_form="gather",
             precision="float64") -> ParticleEstimates:  # fmt: skip
    """SPH gradient (and Laplacian) estimates of ``values`` on a particle set.

    Parameters
    ----------
    positions : (n, d) array
        Particle positions, d = 1, 2 or 3.  Along a periodic axis they must lie in
        [0, L); along an open axis anywhere (particles near its ends have truncated
        supports, as at a free surface).
    h : float or (n,) array
        Smoothing length in sphstudy's convention (support κh; the cubic spline's κ = 2).
    values : (n,) array
        The field A_b at each particle.
    box : float or sequence of d floats, optional
        Box sides L_i (a float: a cube).  None: no box — every axis open.
    periodic : bool or sequence of d bools
        Which axes of ``box`` wrap around (default all); ignored without a box.
    volumes : (n,) array, optional
        Nominal volumes V_b (e.g. m_b/ρ_b of the user's code).  None: the box's volume
        over n (without a box, the bounding box's).
    volume : {"nominal", "summation"}
        ``summation`` replaces the volumes by 1/Σ_c W_bc of the kernel.
    kernel : str
        A kernel name of :mod:`sphstudy.core.kernels` (``cubic``, ``quintic``, ``wendland_c2``…).
    gradients, laplacians : sequence of str
        Estimator names, as in a campaign's ``estimator`` axis and ``laplacians`` key.
    exact_gradient : (n, d) array, optional
    exact_laplacian : (n,) array, optional
        The exact derivatives at the particles, for the error norms.
    h_form : str
        Pair kernel where h varies: ``gather``, ``scatter``, ``mean_h`` or ``mean_kernel``.
    precision : {"float64", "float32"}

    Returns
    -------
    ParticleEstimates

    Raises
    ------
    ValueError
        An array of the wrong shape or with non-finite entries, a particle outside a
        periodic box, a support of half the box or more, an unknown name; each message
        names the argument.
    """
    positions = _array("positions", positions, ndim=2)
    n, dim = positions.shape
    if dim not in (1, 2, 3):
        raise ValueError(f"positions must be (n, d) with d = 1, 2 or 3, got {positions.shape}")
    if n == 0:
        raise ValueError("positions: no particles (shape (0, d)); give at least one")
    h_per = _array("h", h, shape=(n,), positive=True)
    values = _array("values", values, shape=(n,))
    kernel = get_kernel(kernel)
    validate_names(_names("gradients", gradients), FIXED_H_GRADIENTS, "gradients")
    validate_names(_names("laplacians", laplacians), LAPLACIAN_ESTIMATORS, "laplacians")
    validate_names([h_form], H_FORMS, "h_form")
    validate_names([volume], ("nominal", "summation"), "volume")
    validate_names([precision], ("float64", "float32"), "precision")
    dtype = np.dtype(precision)
    lengths, wraps, origin = _box(positions, box, periodic, kernel.kappa * float(h_per.max()))
    if volumes is None:  # the box as given: an open side is stretched a hair for the domain
        sides = lengths if box is None else _per_axis("box", box, dim, float)
        volumes = np.full(n, float(np.prod(sides)) / n)
    volumes = _array("volumes", volumes, shape=(n,), positive=True)

    domain = Domain(MPI.COMM_SELF, dim, 1, lengths, None, tuple(wraps))
    try:  # the halo's fill exchanges through the domain: it lives until the last field
        owned, gids, h_owned, v_owned, a_owned = domain.migrate(
            positions - origin, np.arange(n, dtype=np.int64), h_per, volumes, values)
        varied = np.ptp(h_owned) > 0
        support = kernel.kappa * float(h_owned.max())
        halo = domain.exchange_halo(owned, gids, support,
                                    supports=kernel.kappa * h_owned if varied else None)
        pos = halo.positions.astype(dtype, copy=False)
        h_all = halo.fill(h_owned) if varied else float(h_owned[0])
        cells = build_cell_list(pos, support)
        if volume == "summation":
            v_owned = 1.0 / number_density(pos, n, kernel, h_all, cells, dtype)
        est = evaluate(pos, n, halo.fill(v_owned), halo.fill(a_owned), [kernel], h_all,
                       tuple(gradients), tuple(laplacians), cells, dtype, h_form)  # fmt: skip
    finally:
        domain.free()
    if not np.any(est.neighbour_count > 1):
        spacing = (float(np.prod(lengths)) / n) ** (1.0 / dim)
        raise ValueError(f"h: no particle has a neighbour within its support κh "
                         f"(κh_max = {support:.3g}, the mean spacing is {spacing:.3g}); "
                         f"SPH sums need h of the order of the spacing or more")  # fmt: skip
    # migrate sorts by gid and gids are the input rows, so owned rows are the input's order
    out = ParticleEstimates(volumes=np.asarray(v_owned, dtype=float))
    label = kernel.label
    out.gradients = {k: np.asarray(v, dtype=float) for k, v in est.gradients[label].items()}
    out.laplacians = {k: np.asarray(v, dtype=float) for k, v in est.laplacians[label].items()}
    out.neighbours = est.neighbour_count - 1
    out.fallbacks = _fallbacks(est.fallback_flags[label], gradients, laplacians)
    _norms(out, exact_gradient, exact_laplacian, n, dim)
    return out


def _array(name, value, ndim=None, shape=None, positive=False) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if shape is not None and arr.ndim == 0:
        arr = np.full(shape, float(arr))
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d array, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (one per particle), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries (first at "
                         f"{np.argwhere(~np.isfinite(arr))[0].tolist()})")  # fmt: skip
    if positive and not np.all(arr > 0):
        raise ValueError(f"{name} must be positive (first bad at "
                         f"{np.argwhere(~(arr > 0))[0].tolist()})")  # fmt: skip
    return np.ascontiguousarray(arr)


def _box(positions, box, periodic, reach):
    """Sides, which wrap, and the origin the positions are measured from."""
    n, dim = positions.shape
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    if box is None:  # open on every axis: the bounding box, a hair wider so none is at L
        return (hi - lo) * (1 + 1e-9) + 1e-300, np.zeros(dim, bool), lo
    lengths = _per_axis("box", box, dim, float)
    if not np.all(np.isfinite(lengths) & (lengths > 0)):
        raise ValueError(f"box must hold finite positive sides, got {lengths.tolist()}")
    wraps = _per_axis("periodic", periodic, dim, bool)
    origin = np.where(wraps, 0.0, np.minimum(lo, 0.0))
    for axis in range(dim):
        if wraps[axis] and not (lo[axis] >= 0 and hi[axis] < lengths[axis]):
            bad = int(np.argmax((positions[:, axis] < 0) | (positions[:, axis] >= lengths[axis])))
            raise ValueError(f"positions: particle {bad} has coordinate "
                             f"{positions[bad, axis]!r} on periodic axis {axis}, outside "
                             f"[0, {lengths[axis]:g})")  # fmt: skip
        if wraps[axis] and not reach < lengths[axis] / 2:
            raise ValueError(f"box: the support κ h_max = {reach:.4g} must be below half the "
                             f"periodic side {axis}, {lengths[axis] / 2:.4g}")  # fmt: skip
        if not wraps[axis]:
            lengths[axis] = max(lengths[axis], hi[axis] - origin[axis]) * (1 + 1e-9)
    return lengths, wraps, origin


def _per_axis(name, value, dim, kind) -> np.ndarray:
    """``value`` as one writable entry per axis: a scalar for every axis, or d of them.

    ``periodic`` takes Python or numpy booleans only: ``periodic="yes"`` or ``1`` would
    otherwise be read as True.
    """
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value] * dim
    if len(items) != dim:
        raise ValueError(f"{name} must be one value or {dim} (one per axis of the {dim}-d "
                         f"positions), got {len(items)}: {list(items)!r}")  # fmt: skip
    if kind is bool:
        bad = [v for v in items if not isinstance(v, (bool, np.bool_))]
        if bad:
            raise ValueError(f"{name} must be True/False per axis, got {bad[0]!r}")
        return np.array(items, dtype=bool)
    try:
        return np.array(items, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None


def _names(what, names) -> tuple:
    """A sequence of estimator names; a bare string is refused rather than read as letters."""
    if isinstance(names, str):
        raise ValueError(f"{what} must be a sequence of names, got the string {names!r}; "
                         f"write [{names!r}]")  # fmt: skip
    return tuple(names)


def _fallbacks(flags, gradients, laplacians) -> dict:
    names = list(gradients) + [f"laplacian_{name}" for name in laplacians]
    return {name: int(np.count_nonzero(flags & FALLBACK_BITS[name])) if name in FALLBACK_BITS
            else 0 for name in names}  # fmt: skip


def _norms(out, exact_gradient, exact_laplacian, n, dim) -> None:
    if exact_gradient is not None:
        exact = _array("exact_gradient", exact_gradient, shape=(n, dim))
        for name, g in out.gradients.items():
            out.norms[name] = _unsplit(metrics.error_norms(g, exact, out.volumes, 1.0))
    if exact_laplacian is not None:
        exact = _array("exact_laplacian", exact_laplacian, shape=(n,))
        for name, lap in out.laplacians.items():
            norms = metrics.error_norms(lap[:, None], exact[:, None], out.volumes, 1.0)
            out.norms[f"laplacian_{name}"] = _unsplit(norms)


def _unsplit(norms) -> dict:
    """Every norm of ``core.metrics.NORMS`` but the smoothing/discretisation split, which
    needs a sinusoid's Ŵ(kh) that a user's field does not have."""
    return {k: v for k, v in norms.items() if k not in SPLIT_NORMS}
