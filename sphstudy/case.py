"""One particle set on one rank: lattice → ghosts → cell list → fused estimators → norms.

This is the serial pipeline the runner and the MPI domain build on; every step
is a call into the module that owns it, and each is timed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .domain import periodic_ghosts
from .fields import PlaneWave
from .kernels import Kernel
from .lattice import BoxGeometry, interior_mask, lattice_positions, nominal_volumes
from .neighbours import build_cell_list
from .operators import GRADIENT_ESTIMATORS, evaluate, number_density

__all__ = ["ParticleSet", "build_periodic_set", "build_open_set", "evaluate_set", "VOLUMES"]

VOLUMES = ("nominal", "summation")


@dataclass
class ParticleSet:
    """Targets first, then every other particle (ghosts or non-evaluated ones).

    Attributes
    ----------
    positions : (n, d)
    n_targets : int
    source : (n,) int64
        Index of the target each entry is an image of (periodic), or itself.
    geom : BoxGeometry
    timings : dict
    """

    positions: np.ndarray
    n_targets: int
    source: np.ndarray
    geom: BoxGeometry
    timings: dict = field(default_factory=dict)


def build_periodic_set(geom: BoxGeometry, sigma_over_dx=0.0, seed=0, dtype=np.float64):
    """All n^d particles of a periodic box on one rank, with periodic ghosts."""
    t0 = time.perf_counter()
    gids = np.arange(geom.n_particles, dtype=np.int64)
    owned = lattice_positions(geom, gids, sigma_over_dx, seed, periodic=True)
    t1 = time.perf_counter()
    halo = periodic_ghosts(owned, geom.box_length, geom.support_radius)
    t2 = time.perf_counter()
    return ParticleSet(
        halo.positions.astype(dtype, copy=False), halo.n_owned, halo.source, geom,
        {"lattice": t1 - t0, "exchange": t2 - t1},
    )  # fmt: skip


def build_open_set(geom: BoxGeometry, sigma_over_dx=0.0, seed=0, dtype=np.float64):
    """A non-periodic box; only particles whose whole support lies inside are targets."""
    t0 = time.perf_counter()
    gids = np.arange(geom.n_particles, dtype=np.int64)
    pos = lattice_positions(geom, gids, sigma_over_dx, seed, periodic=False)
    inside = interior_mask(pos, 0.0, geom.box_length, geom.support_radius)
    order = np.concatenate([np.flatnonzero(inside), np.flatnonzero(~inside)])
    pos = pos[order]
    return ParticleSet(
        pos.astype(dtype, copy=False), int(inside.sum()), np.arange(pos.shape[0]), geom,
        {"lattice": time.perf_counter() - t0, "exchange": 0.0},
    )  # fmt: skip


def evaluate_set(
    pset: ParticleSet,
    kernels: list[Kernel],
    test_field,
    gradients=GRADIENT_ESTIMATORS,
    laplacians=(),
    volume="nominal",
    dtype=np.float64,
) -> dict:
    """Evaluate every requested estimator of ``test_field`` for every kernel; return norms.

    Returns
    -------
    dict
        ``{"kernels": {label: {"gradient": {est: norms}, "laplacian": {...},
        "fallbacks": {est: count}}}, "timings": {...}, "neighbours": {...},
        "estimates": Estimates}``.
    """
    if volume not in VOLUMES:
        raise ValueError(f"volume must be one of {VOLUMES}, got {volume!r}")
    geom = pset.geom
    timings = dict(pset.timings)
    t0 = time.perf_counter()
    radius = max(k.kappa for k in kernels) * geom.h
    cells = build_cell_list(pset.positions, radius)
    timings["neighbours"] = time.perf_counter() - t0
    n_all = pset.positions.shape[0]
    t0 = time.perf_counter()
    if volume == "nominal":
        volumes = np.broadcast_to(nominal_volumes(geom, n_all), (len(kernels), n_all))
    else:
        volumes = np.empty((len(kernels), n_all))
        # densities at every distinct particle (the sources of all images), then gathered
        n_sources = int(pset.source.max()) + 1
        for i, kernel in enumerate(kernels):
            dens = number_density(pset.positions, n_sources, kernel, geom.h, cells, dtype)
            volumes[i] = (1.0 / dens)[pset.source]
    timings["volumes"] = time.perf_counter() - t0
    targets = pset.positions[: pset.n_targets].astype(float)
    values = test_field.value(pset.positions[: pset.n_targets].astype(float))[pset.source]
    t0 = time.perf_counter()
    est = evaluate(pset.positions, pset.n_targets, volumes, values, kernels, geom.h,
                   gradients, laplacians, cells, dtype)  # fmt: skip
    timings["estimators"] = time.perf_counter() - t0
    exact_grad = test_field.gradient(targets)
    exact_lap = test_field.laplacian(targets)
    scale = test_field.gradient_scale
    out = {"kernels": {}, "timings": timings, "estimates": est}
    counts = est.neighbour_count
    out["neighbours"] = {
        "mean": float(counts.mean()) if counts.size else 0.0,
        "min": int(counts.min()) if counts.size else 0,
        "max": int(counts.max()) if counts.size else 0,
        "pairs": int(counts.sum()),
    }
    for i, kernel in enumerate(kernels):
        label = kernel.label
        vol_t = volumes[i, : pset.n_targets]
        smoothing = None
        if isinstance(test_field, PlaneWave):
            smoothing = float(kernel.fourier(np.array([scale * geom.h]), geom.dim)[0])
        res = {"gradient": {}, "laplacian": {}, "fallbacks": {}}
        for name, g in est.gradients[label].items():
            res["gradient"][name] = metrics.error_norms(g, exact_grad, vol_t, scale, smoothing)
        lap_scale = scale * float(np.linalg.norm(getattr(test_field, "wave_vector", [1.0])))
        for name, lap in est.laplacians[label].items():
            res["laplacian"][name] = metrics.error_norms(lap, exact_lap, vol_t, lap_scale)
        flags = est.fallback_flags[label]
        res["fallbacks"] = {
            "corrected": int(np.count_nonzero(flags & 1)),
            "rk1": int(np.count_nonzero(flags & 2)),
            "laplacian_corrected": int(np.count_nonzero(flags & 4)),
        }
        out["kernels"][label] = res
    return out
