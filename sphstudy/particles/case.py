"""One particle set on one rank: lattice → ghosts → cell list → fused estimators → norms.

This is the serial pipeline the runner and the MPI domain build on; every step
is a call into the module that owns it, and each is timed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sphstudy.core import metrics
from sphstudy.core.estimators import GRADIENTS
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import Kernel
from sphstudy.core.lattice import (
    MAX_DISPLACEMENT,
    BoxGeometry,
    interior_mask,
    lattice_positions,
    neighbourhood_sites,
    site_positions,
)
from sphstudy.core.neighbours import build_cell_list, support_counts
from sphstudy.core.operators import (
    FALLBACK_BITS,
    FIXED_H_GRADIENTS,
    condition_limit,
    evaluate,
    number_density,
)
from sphstudy.core.theory import LATTICE_EQUIVALENT, predict
from sphstudy.parallel.domain import periodic_ghosts

__all__ = ["ParticleSet", "build_periodic_set", "build_open_set", "build_sampled_set",
           "evaluate_set", "evaluate_sampled", "Partial", "VOLUMES", "SAMPLE_BATCH_SITES",
           "sample_reach", "sample_batch", "particle_volumes"]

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
    whole_box : bool
        Every particle of a periodic box is a target (on some rank), so each pair is
        seen from both sides and the conservation residual is defined.
    h : float or (n,) array
        Smoothing length: one for all, or one per entry (ghosts carry their owner's).
        None takes the geometry's h.
    nominal_volume : float or (n,) array
        V_b of the ``nominal`` volume rule: Δx^d on a lattice, m/ρ (or the file's
        volumes) for particles read from a snapshot.  None takes Δx^d of the geometry.
    regions : dict or callable
        Named subsets of the targets (boolean masks over them), each measured on its
        own beside all targets, e.g. a free surface's ``interior`` and ``surface``; or a
        function of a kernel's support κ (units of h) that gives them, where a region
        depends on the kernel (a surface layer κh deep).
    profile : tuple or None
        ``(coordinate per target, bin edges)``: the L2 error is also given per bin,
        e.g. against the distance from a free surface in units of h.
    cache : dict
        The last cell list and volumes :func:`measure_set` built, so a later walk over
        the same set (the disorder statistics) does not build them again.
    masses : (n,) array or None
        Particle masses, for an adaptive h (ρ_a = Σ_b m_b W_ab): a snapshot's own; None
        takes equal masses Δx̄^d (Δx̄ the geometry's mean spacing: unit mean density),
        so that on a graded set the density carries the grading, as in a code with
        equal-mass particles.
    grad_h : (n_targets, d) array or None
        ∇h at each target where h comes from the density (:mod:`sphstudy.core.smoothing`);
        None elsewhere.
    provenance : dict
        Scalars that say how the set was made, added to every record's metrics: the
        statistics of an adaptive solve of ``h`` (:mod:`sphstudy.core.smoothing`), a glass's
        relaxation (:mod:`sphstudy.dynamics.relaxation`); empty for a scene built from its
        parameters.
    """

    positions: np.ndarray
    n_targets: int
    n_owned: int
    gids: np.ndarray
    fill: Callable
    geom: BoxGeometry
    domain: object = None
    timings: dict = field(default_factory=dict)
    whole_box: bool = False
    h: object = None
    nominal_volume: object = None
    regions: dict = field(default_factory=dict)
    profile: tuple | None = None
    cache: dict = field(default_factory=dict)
    masses: np.ndarray | None = None
    grad_h: np.ndarray | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.h is None:
            self.h = self.geom.h
        if self.nominal_volume is None:
            self.nominal_volume = self.geom.dx**self.geom.dim

    @property
    def h_max(self) -> float:
        """The largest smoothing length of the set (0 for an empty one)."""
        h = np.asarray(self.h)
        return float(h.max()) if h.size else 0.0


def build_periodic_set(geom: BoxGeometry, sigma_over_dx=0.0, seed=0, dtype=np.float64,
                       domain=None, halo_width=None):  # fmt: skip
    """The particles of a periodic box, with periodic ghosts.

    With ``domain`` (a :class:`sphstudy.parallel.domain.Domain`) each rank builds its own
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
        {"lattice": t1 - t0 - migrate, "migration": migrate, "exchange": t2 - t1}, True,
    )  # fmt: skip


def sample_reach(geom: BoxGeometry, sigma_over_dx: float, volume: str) -> int:
    """Lattice sites per axis around a target that can hold a particle its estimate uses.

    A neighbour is within κh of the target, and each sits at most
    ``MAX_DISPLACEMENT`` σ from its site; summation volumes need the neighbours'
    own neighbours too, so twice that.
    """
    one = geom.support_radius + 2.0 * MAX_DISPLACEMENT * sigma_over_dx * geom.dx
    rings = 2 if volume == "summation" else 1
    return int(math.ceil(rings * one / geom.dx))


def build_sampled_set(geom: BoxGeometry, target_gids, sigma_over_dx=0.0, seed=0,
                      dtype=np.float64, volume="nominal"):  # fmt: skip
    """The given targets and every particle their estimates can use, nothing else.

    Positions are a function of (seed, gid), so the neighbourhood of a sample of a
    huge box is built without the box; periodic images are placed where they act.
    """
    t0 = time.perf_counter()
    sites = neighbourhood_sites(geom, target_gids, sample_reach(geom, sigma_over_dx, volume))
    pos, gids = site_positions(geom, sites, sigma_over_dx, seed)
    n = len(pos)
    return ParticleSet(pos.astype(dtype, copy=False), len(target_gids), n, gids, np.asarray,
                       geom, None, {"lattice": time.perf_counter() - t0, "migration": 0.0,
                                    "exchange": 0.0})  # fmt: skip


# Sites built per sampled batch (at most; one target's neighbourhood is never split):
# bounds a batch's memory at ~4e6 particles, about 1 GB with every estimator.
SAMPLE_BATCH_SITES = 4_000_000


def sample_batch(geom, sigma_over_dx, volume) -> int:
    """Targets per batch: as many neighbourhoods as fit in ``SAMPLE_BATCH_SITES`` sites."""
    sites = (2 * sample_reach(geom, sigma_over_dx, volume) + 1) ** geom.dim
    return max(1, SAMPLE_BATCH_SITES // sites)


def evaluate_sampled(geom, target_gids, kernels, test_field, gradients=FIXED_H_GRADIENTS,
                     laplacians=(), volume="nominal", dtype=np.float64, sigma_over_dx=0.0,
                     seed=0, domain=None, perfect_lattice=False):  # fmt: skip
    """:func:`evaluate_set` on sampled targets, in batches; norms carry ``l2_stderr``.

    ``target_gids`` are this rank's share of the sample; ``domain`` (any object with
    the :class:`sphstudy.parallel.domain.Domain` reductions) adds the shares of all ranks.
    """
    part, timings, est = Partial(), {}, None
    size = sample_batch(geom, sigma_over_dx, volume)
    # a rank without a share measures an empty batch, so it joins the reductions
    # with the same keys as the others and values that change nothing
    for start in range(0, max(len(target_gids), 1), size):
        batch = target_gids[start:start + size]
        pset = build_sampled_set(geom, batch, sigma_over_dx, seed, dtype, volume)
        batch_part, est, batch_timings = measure_set(pset, kernels, test_field, gradients,
                                                     laplacians, volume, dtype,
                                                     perfect_lattice)  # fmt: skip
        part.merge(batch_part)
        for key, value in batch_timings.items():
            timings[key] = timings.get(key, 0.0) + value
    t0 = time.perf_counter()
    out = finish_set(part.reduced(domain), kernels, test_field, sampled=True)
    timings["metrics"] = timings.get("metrics", 0.0) + time.perf_counter() - t0
    return out | {"timings": timings, "estimates": est}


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


@dataclass
class Partial:
    """Additive measurements of particle sets, before the reduction over ranks (and batches).

    Keys are ``"<kernel>/<part>/<name>/<quantity>"``; ``sums`` add, ``maxima`` take the
    largest (NaN wins), ``counts`` are integer arrays (histograms) that add.  All ranks
    hold the same keys, so one reduction per kind serves every norm of a pass.
    """

    sums: dict = field(default_factory=dict)
    maxima: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)

    def merge(self, other: Partial) -> None:
        for k, v in other.sums.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        for k, v in other.maxima.items():
            self.maxima[k] = _nan_max(self.maxima.get(k, -np.inf), v)
        for k, v in other.counts.items():
            self.counts[k] = self.counts.get(k, 0) + v

    def reduced(self, domain) -> Partial:
        if domain is None:
            return self
        sums = domain.reduce_sums(self.sums, tuple(sorted(self.sums)), ())
        maxima = domain.reduce_sums(self.maxima, (), tuple(sorted(self.maxima)))
        keys = sorted(self.counts)
        counts = {}
        if keys:  # one reduction for every histogram
            sizes = [self.counts[k].size for k in keys]
            flat = domain.reduce_counts(np.concatenate([self.counts[k] for k in keys]))
            counts = dict(zip(keys, np.split(flat, np.cumsum(sizes)[:-1]), strict=True))
        return Partial(sums, maxima, counts)

    def group(self, prefix: str) -> dict:
        """``{quantity: value}`` of the sums and maxima under ``prefix/``."""
        n = len(prefix) + 1
        out = {k[n:]: v for k, v in self.sums.items() if k.startswith(prefix + "/")}
        out.update({k[n:]: v for k, v in self.maxima.items() if k.startswith(prefix + "/")})
        return out

    def names(self, prefix: str) -> list:
        """The names directly under ``prefix/`` (estimators, matrices), in first-seen order."""
        n = len(prefix) + 1
        keys = [*self.sums, *self.maxima, *self.counts]
        return list(dict.fromkeys(k[n:].split("/")[0] for k in keys if k.startswith(prefix + "/")))


def _nan_max(a, b):
    return math.nan if math.isnan(a) or math.isnan(b) else max(a, b)


def evaluate_set(
    pset: ParticleSet,
    kernels: list[Kernel],
    test_field,
    gradients=FIXED_H_GRADIENTS,
    laplacians=(),
    volume="nominal",
    dtype=np.float64,
    perfect_lattice=False,
    h_form="gather",
    disorder=False,
) -> dict:
    """Evaluate every requested estimator of ``test_field`` for every kernel; return norms.

    With ``perfect_lattice`` (σ/Δx = 0 and a plane wave) each gradient with a
    closed lattice form also gets ``lattice_residual``: the L2 norm (units of A₀|k|)
    of the estimate minus its exact perfect-lattice value from
    :func:`sphstudy.core.theory.predict`, particle by particle.  What remains is
    round-off alone, so it measures each form's floor.  ``h_form`` is the kernel of a
    pair where h varies (:func:`sphstudy.core.operators.evaluate`).  With ``disorder`` the
    pass also adds the disorder statistics' sums where it can, and leaves them in
    ``pset.cache`` for :func:`sphstudy.particles.disorder.measure_disorder`.

    Returns
    -------
    dict
        ``{"kernels": {label: {"gradient": {est: norms}, "laplacian": {...},
        "fallbacks": {est: count}, "conditioning": {...}}}, "timings": {...},
        "neighbours": {...}, "estimates": Estimates}``.
    """
    part, est, timings = measure_set(pset, kernels, test_field, gradients, laplacians, volume,
                                     dtype, perfect_lattice, h_form, disorder)  # fmt: skip
    t0 = time.perf_counter()
    out = finish_set(part.reduced(pset.domain), kernels, test_field)
    timings["metrics"] += time.perf_counter() - t0  # norms and their reductions
    return out | {"timings": timings, "estimates": est}


def measure_set(pset, kernels, test_field, gradients=FIXED_H_GRADIENTS, laplacians=(),
                volume="nominal", dtype=np.float64, perfect_lattice=False,
                h_form="gather", disorder=False):  # fmt: skip
    """Run the estimators on one particle set; return (:class:`Partial`, estimates, timings).

    With ``disorder``, the disorder statistics' sums the pass added (``Estimates.disorder``)
    are kept in ``pset.cache["disorder_sums"]``, keyed by volume rule, kernels and dtype.
    """
    if volume not in VOLUMES:
        raise ValueError(f"volume must be one of {VOLUMES}, got {volume!r}")
    geom = pset.geom
    timings = dict(pset.timings)
    t0 = time.perf_counter()
    radius = max(k.kappa for k in kernels) * max(pset.h_max, geom.h)
    cells = build_cell_list(pset.positions, radius)
    timings["neighbours"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    volumes = particle_volumes(pset, kernels, volume, cells, dtype)
    timings["volumes"] = time.perf_counter() - t0
    pset.cache.update(cells=cells, volumes=((volume, tuple(k.label for k in kernels)), volumes))
    targets = pset.positions[: pset.n_targets].astype(float)
    values = pset.fill(test_field.value(pset.positions[: pset.n_owned].astype(float)))
    t0 = time.perf_counter()
    est = evaluate(pset.positions, pset.n_targets, volumes, values, kernels, pset.h,
                   gradients, laplacians, cells, dtype, h_form, pset.grad_h, disorder)  # fmt: skip
    timings["estimators"] = time.perf_counter() - t0
    if est.disorder is not None:  # the cache holds them alone, till measure_disorder
        key = (volume, tuple(k.label for k in kernels), np.dtype(dtype).name)
        pset.cache["disorder_sums"] = (key, *est.disorder)
        est.disorder = None
        timings["disorder_sums"] = "in this pass"  # its estimators seconds include them
    t0 = time.perf_counter()
    exact_grad = test_field.gradient(targets)
    exact_lap = test_field.laplacian(targets) if laplacians else None
    part = Partial()
    _add_counts(part, "neighbours", est.neighbour_count)
    widest = max(k.kappa for k in kernels)
    for kernel in kernels:  # each kernel's own pairs, where a wider one set the search
        if kernel.kappa < widest:
            h_t = np.asarray(pset.h, dtype=float)
            h_t = h_t[: pset.n_targets] if h_t.ndim else h_t
            _add_counts(part, f"{kernel.label}/neighbours",
                        support_counts(pset.positions, pset.n_targets, kernel.kappa * h_t, cells))
    limit = condition_limit(dtype)
    for i, kernel in enumerate(kernels):
        label = kernel.label
        vol_t = volumes[i, : pset.n_targets]
        regions = pset.regions(kernel.kappa) if callable(pset.regions) else pset.regions
        smoothing = None
        if isinstance(test_field, PlaneWave):  # Ŵ(|k|h), per target where h varies
            k_norm = float(np.linalg.norm(test_field.wave_vector))
            h = np.asarray(pset.h)
            smoothing = (float(kernel.fourier(np.array([k_norm * geom.h]), geom.dim)[0])
                         if h.ndim == 0 else
                         kernel.fourier(k_norm * h[: pset.n_targets], geom.dim)[:, None])
        lattice = (_lattice_values(kernel, geom, test_field, exact_grad, volume,
                                   est.gradients[label])
                   if perfect_lattice and isinstance(test_field, PlaneWave) else {})  # fmt: skip
        for name, g in est.gradients[label].items():
            _add_norms(part, f"{label}/gradient/{name}", g, exact_grad, vol_t, smoothing)
            if name in lattice:
                _add_norms(part, f"{label}/residual/{name}", g, lattice[name], vol_t, None)
            for region, mask in regions.items():
                part_smoothing = smoothing if np.ndim(smoothing) == 0 else smoothing[mask]
                _add_norms(part, f"{label}/region/{region}/{name}", g[mask], exact_grad[mask],
                           vol_t[mask], part_smoothing)  # fmt: skip
            if pset.profile is not None:
                _add_profile(part, f"{label}/profile/{name}", g, exact_grad, vol_t,
                             *pset.profile)  # fmt: skip
            if pset.whole_box:
                sums = metrics.conservation_sums(g, vol_t)
                part.sums |= {f"{label}/conservation/{name}/{k}": v for k, v in sums.items()}
        for name, lap in est.laplacians[label].items():
            _add_norms(part, f"{label}/laplacian/{name}", lap, exact_lap, vol_t, None)
        flags = est.fallback_flags[label]
        for name, bit in FALLBACK_BITS.items():
            part.sums[f"{label}/fallbacks/{name}"] = float(np.count_nonzero(flags & bit))
        for name, cond in est.condition[label].items():
            part.counts[f"{label}/condition/{name}"] = metrics.condition_counts(cond, limit)
            finite = cond[np.isfinite(cond)]
            part.maxima[f"{label}/condition/{name}/max"] = (float(finite.max()) if finite.size
                                                           else 0.0)  # fmt: skip
        # keys follow the request, never the data: every rank must hold the same keys
        if any("shepard" in GRADIENTS[e].needs for e in gradients):  # Σ V W was summed
            shepard = est.shepard_sum[label]
            empty = shepard.size == 0
            part.maxima[f"{label}/shepard/max"] = -np.inf if empty else float(shepard.max())
            part.maxima[f"{label}/shepard/neg_min"] = (-np.inf if empty
                                                       else -float(shepard.min()))  # fmt: skip
    timings["metrics"] = time.perf_counter() - t0
    return part, est, timings


def particle_volumes(pset, kernels, volume, cells, dtype=np.float64) -> np.ndarray:
    """V_b of every entry (ghosts included) for each kernel, (n_kernels, n).

    ``nominal``: the set's own (Δx^d, or a snapshot's m/ρ), the same for every kernel;
    ``summation``: 1/Σ_c W_bc on the owned particles (each at its own h), then sent to
    the ghosts.  ``cells`` is a cell list of the set for the widest support.
    """
    if volume not in VOLUMES:
        raise ValueError(f"volume must be one of {VOLUMES}, got {volume!r}")
    n_all = pset.positions.shape[0]
    if volume == "nominal":
        nominal = np.broadcast_to(np.asarray(pset.nominal_volume, dtype=float), (n_all,))
        return np.broadcast_to(nominal, (len(kernels), n_all))
    volumes = np.empty((len(kernels), n_all))
    for i, kernel in enumerate(kernels):
        dens = number_density(pset.positions, pset.n_owned, kernel, pset.h, cells, dtype)
        volumes[i] = pset.fill(1.0 / dens)
    return volumes


def _add_norms(part, prefix, estimate, exact, volumes, smoothing):
    sums = metrics.partial_sums(estimate, exact, volumes, smoothing)
    finite = np.isfinite(np.asarray(estimate))
    per_target = finite.all(axis=tuple(range(1, finite.ndim)))  # safe on an empty rank
    sums["nonfinite"] = float(np.count_nonzero(~per_target))
    for key, value in sums.items():
        target = part.maxima if key in metrics.MAX_KEYS else part.sums
        target[f"{prefix}/{key}"] = value


def _add_profile(part, prefix, estimate, exact, volumes, coordinate, edges):
    """Σ V|e|² and Σ V per bin of ``coordinate`` (every bin, so all ranks hold the same keys)."""
    err = np.asarray(estimate, dtype=float) - exact
    sq = volumes * np.sum(err * err, axis=1)
    n_bins = len(edges) - 1
    # bins are [e_i, e_i+1); the last edge itself (a mid-plane) belongs to the last bin
    bins = np.searchsorted(edges, coordinate, side="right") - 1
    bins[np.asarray(coordinate) == edges[-1]] = n_bins - 1
    inside = (bins >= 0) & (bins < n_bins)
    sq_bins = np.bincount(bins[inside], weights=sq[inside], minlength=n_bins)
    vol_bins = np.bincount(bins[inside], weights=volumes[inside], minlength=n_bins)
    for b in range(n_bins):
        part.sums[f"{prefix}/{b}/sq_error"] = float(sq_bins[b])
        part.sums[f"{prefix}/{b}/volume"] = float(vol_bins[b])


def _finish_profile(part, prefix, scale) -> list:
    """L2 (units of A₀|k|) per profile bin; NaN for a bin that holds no target."""
    out = []
    b = 0
    while f"{prefix}/{b}/volume" in part.sums:
        vol = part.sums[f"{prefix}/{b}/volume"]
        sq = part.sums[f"{prefix}/{b}/sq_error"]
        out.append(math.sqrt(sq / vol) / scale if vol > 0 else math.nan)
        b += 1
    return out


def _add_counts(part: Partial, key: str, counts) -> None:
    part.sums |= {f"{key}/n": float(counts.size), f"{key}/total": float(counts.sum())}
    part.maxima |= {f"{key}/max": float(counts.max()) if counts.size else 0.0,
                    f"{key}/neg_min": -float(counts.min()) if counts.size else -np.inf}


def _finish_counts(part: Partial, key: str) -> dict:
    """Mean, min, max neighbours (self included) and pairs (self excluded) of reduced counts."""
    nb = part.group(key)
    n, total = int(nb["n"]), nb["total"]
    return {"mean": total / n if n else 0.0, "min": int(-nb["neg_min"]) if n else 0,
            "max": int(nb["max"]), "pairs": int(total) - n}  # fmt: skip


def finish_set(part: Partial, kernels, test_field, sampled=False) -> dict:
    """Norms, fallbacks, condition statistics and neighbour counts from reduced partials.

    ``sampled``: the targets are a random sample of the box, so each gradient norm
    also gets ``l2_stderr``, the standard error of its L2 (delta method on the
    sample mean of |e|², :func:`sphstudy.core.metrics.sampled_l2_stderr`).
    """
    scale = test_field.gradient_scale
    lap_scale = scale * float(np.linalg.norm(getattr(test_field, "wave_vector", [1.0])))
    out = {"kernels": {}, "neighbours": _finish_counts(part, "neighbours")}
    for kernel in kernels:
        label = kernel.label
        res = {"gradient": {}, "laplacian": {}, "fallbacks": {}, "conditioning": {},
               "regions": {}, "profile": {},
               "neighbours": (_finish_counts(part, f"{label}/neighbours")
                              if part.group(f"{label}/neighbours") else out["neighbours"])}
        for region in part.names(f"{label}/region"):
            res["regions"][region] = {
                name: _finish_norms(part.group(f"{label}/region/{region}/{name}"), scale)
                for name in part.names(f"{label}/region/{region}")}
        for name in part.names(f"{label}/profile"):
            res["profile"][name] = _finish_profile(part, f"{label}/profile/{name}", scale)
        for name in part.names(f"{label}/gradient"):
            norms = _finish_norms(part.group(f"{label}/gradient/{name}"), scale)
            residual = part.group(f"{label}/residual/{name}")
            norms["lattice_residual"] = (_finish_norms(residual, scale)["l2"] if residual
                                         else math.nan)  # fmt: skip
            conservation = part.group(f"{label}/conservation/{name}")
            norms["conservation"] = (metrics.conservation(conservation) if conservation
                                     else math.nan)  # fmt: skip
            if sampled:
                norms["l2_stderr"] = metrics.sampled_l2_stderr(
                    part.group(f"{label}/gradient/{name}"), scale)
            res["gradient"][name] = norms
        for name in part.names(f"{label}/laplacian"):
            res["laplacian"][name] = _finish_norms(part.group(f"{label}/laplacian/{name}"),
                                                   lap_scale)  # fmt: skip
        res["fallbacks"] = {name: int(part.sums[f"{label}/fallbacks/{name}"])
                            for name in FALLBACK_BITS}  # fmt: skip
        for name in part.names(f"{label}/condition"):
            res["conditioning"][name] = metrics.condition_stats(
                part.counts[f"{label}/condition/{name}"],
                part.maxima[f"{label}/condition/{name}/max"])
        shepard = part.group(f"{label}/shepard")
        if shepard:
            res["conditioning"]["shepard"] = {"shepard_min": -shepard["neg_min"],
                                              "shepard_max": shepard["max"]}
        out["kernels"][label] = res
    return out


def _lattice_values(kernel, geom, wave, exact_grad, volume, names) -> dict:
    """Exact perfect-lattice value of each of the estimators ``names`` with a closed form,
    per target (an (n, d) array each: only those asked for, at 48 MB for 128³)."""
    forms = {n: f for n, f in LATTICE_EQUIVALENT[volume].items() if n in names}
    if not forms:
        return {}
    prediction = predict(kernel, geom)
    k = np.asarray(wave.wave_vector, dtype=float)
    amplitude_cos = exact_grad @ k / float(k @ k)  # A₀ cos(k·x_a + φ)
    return {name: amplitude_cos[:, None] * (np.array(prediction[f"gh_{form}"]) / geom.h)
            for name, form in forms.items()}  # fmt: skip


def _finish_norms(sums, scale) -> dict:
    return metrics.finish(sums, scale) | {"nonfinite_values": int(sums["nonfinite"])}
