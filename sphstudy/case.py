"""One particle set on one rank: lattice → ghosts → cell list → fused estimators → norms.

This is the serial pipeline the runner and the MPI domain build on; every step
is a call into the module that owns it, and each is timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import metrics
from .domain import periodic_ghosts
from .fields import PlaneWave
from .kernels import Kernel
from .lattice import BoxGeometry, interior_mask, lattice_positions, nominal_volumes
from .neighbours import build_cell_list
from .operators import (
    FALLBACK_BITS,
    GRADIENT_ESTIMATORS,
    condition_limit,
    evaluate,
    number_density,
)

__all__ = ["ParticleSet", "build_periodic_set", "build_open_set", "evaluate_set", "VOLUMES"]

VOLUMES = ("nominal", "summation")


@dataclass
class ParticleSet:
    """Targets first, then the other owned particles, then ghosts.

    Attributes
    ----------
    positions : (n, d)
    n_targets : int
        Particles whose estimates are computed and measured.
    n_owned : int
        Particles this rank owns (≥ n_targets); the rest are ghosts.
    gids : (n,) int64
        Global particle id of every entry (ghosts carry their owner's id).
    fill : callable
        Owned values (n_owned,) → values at all n entries (the field exchange).
    geom : BoxGeometry
    domain : Domain or None
        Set when the box is decomposed over MPI ranks; None on one process.
    timings : dict
    """

    positions: np.ndarray
    n_targets: int
    n_owned: int
    gids: np.ndarray
    fill: Callable
    geom: BoxGeometry
    domain: object = None
    timings: dict = field(default_factory=dict)


def build_periodic_set(geom: BoxGeometry, sigma_over_dx=0.0, seed=0, dtype=np.float64,
                       domain=None, halo_width=None):  # fmt: skip
    """The particles of a periodic box, with periodic ghosts.

    With ``domain`` (a :class:`sphstudy.domain.Domain`) each rank builds its own
    slab, migrates displaced particles and exchanges halos; without, one process
    holds all n^d particles.  ``halo_width`` defaults to the box's support radius.
    """
    width = geom.support_radius if halo_width is None else halo_width
    t0 = time.perf_counter()
    migrate = 0.0
    if domain is None:
        gids = np.arange(geom.n_particles, dtype=np.int64)
        owned = lattice_positions(geom, gids, sigma_over_dx, seed, periodic=True)
        t1 = time.perf_counter()
        halo = periodic_ghosts(owned, geom.box_length, width)
        all_gids = gids[halo.source]
    else:
        gids = domain.owned_gids()
        owned = lattice_positions(geom, gids, sigma_over_dx, seed, periodic=True)
        tm = time.perf_counter()
        owned, gids = domain.migrate(owned, gids)
        t1 = time.perf_counter()
        migrate = t1 - tm
        halo = domain.exchange_halo(owned, gids, width)
        all_gids = halo.gids
    t2 = time.perf_counter()
    return ParticleSet(
        halo.positions.astype(dtype, copy=False), halo.n_owned, halo.n_owned, all_gids,
        halo.fill, geom, domain,
        {"lattice": t1 - t0 - migrate, "migration": migrate, "exchange": t2 - t1},
    )  # fmt: skip


def build_open_set(geom: BoxGeometry, sigma_over_dx=0.0, seed=0, dtype=np.float64):
    """A non-periodic box; only particles whose whole support lies inside are targets."""
    t0 = time.perf_counter()
    gids = np.arange(geom.n_particles, dtype=np.int64)
    pos = lattice_positions(geom, gids, sigma_over_dx, seed, periodic=False)
    inside = interior_mask(pos, 0.0, geom.box_length, geom.support_radius)
    order = np.concatenate([np.flatnonzero(inside), np.flatnonzero(~inside)])
    return ParticleSet(
        pos[order].astype(dtype, copy=False), int(inside.sum()), len(order), gids[order],
        np.asarray, geom, None,
        {"lattice": time.perf_counter() - t0, "migration": 0.0, "exchange": 0.0},
    )  # fmt: skip


def evaluate_set(
    pset: ParticleSet,
    kernels: list[Kernel],
    test_field,
    gradients=GRADIENT_ESTIMATORS,
    laplacians=(),
    volume="nominal",
    dtype=np.float64,
    perfect_lattice=False,
) -> dict:
    """Evaluate every requested estimator of ``test_field`` for every kernel; return norms.

    With ``perfect_lattice`` (σ/Δx = 0 and a plane wave) each gradient with a
    closed lattice form also gets ``lattice_residual``: the L2 norm (units of A₀|k|)
    of the estimate minus its exact perfect-lattice value from
    :func:`sphstudy.theory.predict`, particle by particle.  What remains is
    round-off alone, so it measures each form's floor.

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
        # V = 1/Σ_c W_ac on owned particles, then sent to the ghosts
        volumes = np.empty((len(kernels), n_all))
        for i, kernel in enumerate(kernels):
            dens = number_density(pset.positions, pset.n_owned, kernel, geom.h, cells, dtype)
            volumes[i] = pset.fill(1.0 / dens)
    timings["volumes"] = time.perf_counter() - t0
    targets = pset.positions[: pset.n_targets].astype(float)
    values = pset.fill(test_field.value(pset.positions[: pset.n_owned].astype(float)))
    t0 = time.perf_counter()
    est = evaluate(pset.positions, pset.n_targets, volumes, values, kernels, geom.h,
                   gradients, laplacians, cells, dtype)  # fmt: skip
    timings["estimators"] = time.perf_counter() - t0
    exact_grad = test_field.gradient(targets)
    exact_lap = test_field.laplacian(targets)
    scale = test_field.gradient_scale
    t_reduce = time.perf_counter()
    out = {"kernels": {}, "timings": timings, "estimates": est}
    counts = est.neighbour_count
    out["neighbours"] = _neighbour_stats(counts, pset.domain)
    for i, kernel in enumerate(kernels):
        label = kernel.label
        vol_t = volumes[i, : pset.n_targets]
        smoothing = None
        if isinstance(test_field, PlaneWave):
            smoothing = float(kernel.fourier(np.array([scale * geom.h]), geom.dim)[0])
        res = {"gradient": {}, "laplacian": {}, "fallbacks": {}}
        periodic = pset.n_targets == pset.n_owned  # every particle a target: pairs both ways
        lattice = (_lattice_values(kernel, geom, test_field, exact_grad, volume)
                   if perfect_lattice and isinstance(test_field, PlaneWave) else {})  # fmt: skip
        for name, g in est.gradients[label].items():
            res["gradient"][name] = _norms(g, exact_grad, vol_t, scale, smoothing, pset.domain)
            res["gradient"][name]["lattice_residual"] = (
                _norms(g, lattice[name], vol_t, scale, None, pset.domain)["l2"]
                if name in lattice else float("nan"))  # fmt: skip
            res["gradient"][name]["conservation"] = (
                _conservation(g, vol_t, pset.domain) if periodic else float("nan"))
        lap_scale = scale * float(np.linalg.norm(getattr(test_field, "wave_vector", [1.0])))
        for name, lap in est.laplacians[label].items():
            res["laplacian"][name] = _norms(lap, exact_lap, vol_t, lap_scale, None, pset.domain)
        flags = est.fallback_flags[label]
        res["fallbacks"] = {
            name: _total(int(np.count_nonzero(flags & bit)), pset.domain)
            for name, bit in FALLBACK_BITS.items()
        }
        res["conditioning"] = {
            name: _condition(cond, condition_limit(dtype), pset.domain)
            for name, cond in est.condition[label].items()
        }
        if np.any(est.shepard_sum[label]):
            res["conditioning"]["shepard"] = _extremes(est.shepard_sum[label], pset.domain)
        out["kernels"][label] = res
    timings["metrics"] = time.perf_counter() - t_reduce  # norms and their reductions
    return out


def _lattice_values(kernel, geom, wave, exact_grad, volume) -> dict:
    """Exact perfect-lattice value of each estimator with a closed form, per target."""
    from .theory import LATTICE_EQUIVALENT, predict

    prediction = predict(kernel, geom)
    k = np.asarray(wave.wave_vector, dtype=float)
    amplitude_cos = exact_grad @ k / float(k @ k)  # A₀ cos(k·x_a + φ)
    return {name: amplitude_cos[:, None] * (np.array(prediction[f"gh_{form}"]) / geom.h)
            for name, form in LATTICE_EQUIVALENT[volume].items()}  # fmt: skip


def _norms(estimate, exact, volumes, scale, smoothing, domain):
    sums = metrics.partial_sums(estimate, exact, volumes, smoothing)
    bad = np.asarray(estimate).reshape(len(estimate), -1)
    sums["nonfinite"] = float(np.count_nonzero(~np.all(np.isfinite(bad), axis=1)))
    if domain is not None:
        sums = domain.reduce_sums(sums, (*metrics.SUM_KEYS, "nonfinite"), metrics.MAX_KEYS)
    return metrics.finish(sums, scale) | {"nonfinite_values": int(sums["nonfinite"])}


def _conservation(estimate, volumes, domain) -> float:
    sums = metrics.conservation_sums(estimate, volumes)
    if domain is not None:
        sums = domain.reduce_sums(sums, tuple(sums), ())
    return metrics.conservation(sums)


def _condition(cond, limit, domain) -> dict:
    """Median, p99, max and ill-conditioned count of κ₁ over every rank's targets."""
    counts = metrics.condition_counts(cond, limit)
    finite = cond[np.isfinite(cond)]
    maximum = float(finite.max()) if finite.size else 0.0
    if domain is not None:
        counts = domain.reduce_counts(counts)
        maximum = domain.reduce_sums({"max": maximum}, (), ("max",))["max"]
    return metrics.condition_stats(counts, maximum)


def _extremes(shepard_sum, domain) -> dict:
    """Smallest and largest Shepard normalisation Σ_b V_b W_ab (1 on a perfect lattice)."""
    n = shepard_sum.size
    local = {"max": float(shepard_sum.max()) if n else -np.inf,
             "neg_min": -float(shepard_sum.min()) if n else -np.inf}  # fmt: skip
    if domain is not None:
        local = domain.reduce_sums(local, (), ("max", "neg_min"))
    return {"shepard_min": -local["neg_min"], "shepard_max": local["max"]}


def _total(count: int, domain) -> int:
    if domain is None:
        return count
    return int(domain.reduce_sums({"n": count}, ("n",), ())["n"])


def _neighbour_stats(counts, domain) -> dict:
    """Neighbours per target (self included): mean, min, max, and pairs (self excluded)."""
    n = counts.size
    local = {"n": n, "total": float(counts.sum()), "max": float(counts.max()) if n else 0.0,
             "neg_min": -float(counts.min()) if n else -np.inf}  # fmt: skip
    if domain is not None:
        local = domain.reduce_sums(local, ("n", "total"), ("max", "neg_min"))
    n, total = int(local["n"]), local["total"]
    return {"mean": total / n if n else 0.0, "min": int(-local["neg_min"]) if n else 0,
            "max": int(local["max"]), "pairs": int(total) - n}  # fmt: skip
