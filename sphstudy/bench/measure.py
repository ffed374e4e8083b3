"""Throughput benchmark: pair interactions per second per core, per estimator.

A pair interaction is one (target, neighbour) pair with 0 < r < κh.  Each
figure is the best of ``repeat`` runs in this one process (one core), measured
after a warm-up that compiles every kernel, so ratios between rows come from
the same run on the same machine.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time

import numba as nb
import numpy as np

from sphstudy.campaign.runner import warm_up
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import nominal_volumes, size_box
from sphstudy.core.neighbours import build_cell_list
from sphstudy.core.operators import FIXED_H_GRADIENTS, evaluate, sorted_columns
from sphstudy.particles.case import build_periodic_set

__all__ = ["run_bench", "format_table", "run_scaling", "format_scaling", "run_varied_h",
           "format_varied_h",
           "run_campaign_scaling", "format_campaign_scaling", "machine_parallel_capacity",
           "run_dynamics", "format_dynamics", "run_vs_c", "format_vs_c", "run_whole",
           "format_whole", "run_memory", "format_memory"]

TIMING_KEYS = ("lattice", "migration", "exchange", "neighbours", "volumes", "estimators",
               "metrics", "total")  # fmt: skip


def _best(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run_bench(n=64, dx_over_h=0.5, kernel="cubic", sigma_over_dx=0.0, repeat=2, dtype="float64"):
    """Time the neighbour search and each gradient estimator on an n³ periodic box."""
    dtype = np.dtype(dtype)
    kern = get_kernel(kernel)
    # choose h/λ so that the box has exactly n particles per side (one wavelength)
    geom = size_box(3, dx_over_h, 1.0 / (n * dx_over_h), kern.kappa)
    family = [get_kernel(k) for k in ("cubic", "wendland_c2", "wendland_c4", "wendland_c6")]
    five = ("standard", "difference", "symmetric", "shepard", "corrected")
    passes = [([kern], (e,), ["nominal"]) for e in FIXED_H_GRADIENTS]
    warmup = warm_up({"dim": 3, "precision": dtype.name, "operators": ["gradient"],
                      "laplacians": []}, passes + [([kern], FIXED_H_GRADIENTS, ["nominal"]),
                                                   (family, five, ["nominal"])])  # fmt: skip

    pset = build_periodic_set(geom, sigma_over_dx, dtype=dtype)
    wave = PlaneWave(geom.wave_vector)
    values = pset.fill(wave.value(pset.positions[: pset.n_owned].astype(float)))
    volumes = nominal_volumes(geom, pset.positions.shape[0])
    radius = kern.kappa * geom.h
    t_cells, cells = _best(lambda: build_cell_list(pset.positions, radius), repeat)
    rows = []
    pairs = None
    for label, names in [(e, (e,)) for e in FIXED_H_GRADIENTS] + [("all (fused)",
                                                                    FIXED_H_GRADIENTS)]:
        seconds, est = _best(
            lambda names=names: evaluate(pset.positions, pset.n_targets, volumes, values,
                                         [kern], geom.h, gradients=names, cells=cells,
                                         dtype=dtype),
            repeat,
        )  # fmt: skip
        if pairs is None:
            pairs = int(est.neighbour_count.sum()) - pset.n_targets  # self is not a pair
        rows.append({"estimator": label, "seconds": seconds, "pairs_per_second": pairs / seconds})
    standard = rows[0]["seconds"]
    for row in rows:
        row["relative_to_standard"] = row["seconds"] / standard
    # 4 kernels of one support × 5 estimators in one fused pass, against standard alone
    t_campaign, _ = _best(lambda: evaluate(pset.positions, pset.n_targets, volumes, values,
                                           family, geom.h, gradients=five, cells=cells,
                                           dtype=dtype), repeat)  # fmt: skip
    fused = rows[-1]["seconds"]
    targets = [
        _target("standard gradient, pairs/s/core with the neighbour search",
                pairs / (standard + t_cells), ">=", 1.5e8),
        _target("all six gradient estimators fused / standard", fused / standard, "<=", 3.0),
        _target("(neighbour search + ghosts) / fused evaluation",
                (t_cells + pset.timings["exchange"]) / fused, "<=", 0.15),
        _target("4 kernels × 5 estimators fused / one kernel-estimator case",
                (t_campaign + t_cells) / (standard + t_cells), "<=", 2.5),
        _target("compile time of a second launch (numba cache), s", _startup_seconds(), "<", 1.0),
        _target("peak traced memory per particle, all estimators, bytes",
                _bytes_per_particle(geom, sigma_over_dx, kern, dtype), "<=", 250),
        _target("this machine: 2 compute-bound processes / 1 (the ceiling of any 1→2 "
                "rank speed-up)", machine_parallel_capacity(2), ">=", 1.8),
    ]  # fmt: skip
    return {
        "command": f"sphstudy bench --n {n} --dx-over-h {dx_over_h} --kernel {kernel} "
        f"--sigma-over-dx {sigma_over_dx} --repeat {repeat} --dtype {dtype.name}",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "python": platform.python_version()},  # fmt: skip
        "box": {"dim": 3, "n": geom.n, "particles": geom.n_particles, "ghosts":
                pset.positions.shape[0] - pset.n_targets, "dx_over_h": dx_over_h,
                "kernel": kern.label, "sigma_over_dx": sigma_over_dx, "dtype": dtype.name},
        "pairs": pairs,
        "neighbours_per_particle": pairs / pset.n_targets,
        "warmup_seconds": warmup,
        "ghost_seconds": pset.timings["exchange"],
        "cell_list_seconds": t_cells,
        "estimators": rows,
        "campaign_4x5_seconds": t_campaign,
        "targets": targets,
        "cores": 1,
    }  # fmt: skip


def _target(what, measured, relation, target) -> dict:
    met = {">=": measured >= target, "<=": measured <= target, "<": measured < target}[relation]
    return {"figure": what, "measured": float(measured), "target": f"{relation} {target:g}",
            "met": bool(met)}


@nb.njit(cache=True)
def _spin(n):
    """A compute-bound dependency chain: no memory traffic, nothing to share but the core."""
    s = 0.0
    x = 1.0
    for _ in range(n):
        x = x * 1.0000001 + 1e-9
        s += math.sqrt(x)
    return s


def spin_seconds(iterations: int) -> float:
    _spin(10)
    t0 = time.perf_counter()
    _spin(iterations)
    return time.perf_counter() - t0


def machine_parallel_capacity(processes=2, iterations=200_000_000) -> float:
    """Throughput of ``processes`` copies of a compute-bound loop run at once, relative to one.

    On ``processes`` independent cores this is ≈ ``processes``; hyperthreads of one core
    or an oversubscribed host give less, and no program can scale beyond it.
    """
    import subprocess
    import sys

    def launch(count):
        code = f"from sphstudy.bench.measure import spin_seconds; print(spin_seconds({iterations}))"
        procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                  text=True) for _ in range(count)]  # fmt: skip
        return [float(p.communicate()[0].strip()) for p in procs]

    launch(1)  # compile and cache the loop
    alone = launch(1)[0]
    together = launch(processes)
    return processes * alone / max(together)


def _startup_seconds() -> float:
    """Seconds a fresh process spends loading compiled kernels, on its second launch."""
    import subprocess
    import sys

    code = ("import time; t = time.perf_counter(); from sphstudy.campaign.runner import warm_up; "
            "from sphstudy.core.kernels import get_kernel; "
            "from sphstudy.core.operators import FIXED_H_GRADIENTS as G; "
            "warm_up({'dim': 3, 'precision': 'float64', 'operators': ['gradient', "
            "'laplacian'], 'laplacians': ['brookshaw', 'corrected']}, "
            "[([get_kernel('cubic')], G, ['nominal', 'summation'])]); "
            "print(time.perf_counter() - t)")  # fmt: skip
    out = 0.0
    for _ in range(2):  # the first launch may compile and fill the cache
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              check=True)  # fmt: skip
        out = float(proc.stdout.strip().splitlines()[-1])
    return out


def _bytes_per_particle(geom, sigma_over_dx, kern, dtype) -> float:
    """Peak numpy memory (tracemalloc) of build + all estimators, per owned particle."""
    import tracemalloc

    tracemalloc.start()
    try:
        pset = build_periodic_set(geom, sigma_over_dx, dtype=dtype)
        volumes = nominal_volumes(geom, pset.positions.shape[0])
        values = np.zeros(pset.positions.shape[0])
        evaluate(pset.positions, pset.n_targets, volumes, values, [kern], geom.h, dtype=dtype)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak / geom.n_particles


def format_table(result) -> str:
    """Readable table of a :func:`run_bench` result."""
    box = result["box"]
    lines = [
        f"# {result['command']}",
        f"3D box {box['n']}³ = {box['particles']:,} particles (+{box['ghosts']:,} ghosts), "
        f"{box['kernel']}, Δx/h = {box['dx_over_h']}, σ/Δx = {box['sigma_over_dx']}, "
        f"{box['dtype']}, one core",
        f"pair interactions: {result['pairs']:,} "
        f"({result['neighbours_per_particle']:.1f} neighbours per particle)",
        f"ghosts {result['ghost_seconds']:.3f} s, cell list {result['cell_list_seconds']:.3f} s, "
        f"first-call compile/warm-up {result['warmup_seconds']:.1f} s",
        "",
        "| estimator | seconds | pairs/s/core | × standard |",
        "|---|---:|---:|---:|",
    ]
    for row in result["estimators"]:
        lines.append(
            f"| {row['estimator']} | {row['seconds']:.3f} | "
            f"{row['pairs_per_second']:.3e} | {row['relative_to_standard']:.2f} |"
        )
    lines += ["", "| figure (issue 7) | measured | target | met |", "|---|---:|---:|---|"]
    for t in result.get("targets", []):
        lines.append(f"| {t['figure']} | {t['measured']:.3g} | {t['target']} | "
                     f"{'yes' if t['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)


def run_varied_h(n=64, dx_over_h=0.5, kernel="cubic", sigma_over_dx=0.1, spread=0.1, repeat=2):
    """What an h per particle costs: the same box with one h, and with h_a ∈ h·[1 − s, 1].

    h_a is drawn uniformly (seeded) below the box's h, so the ghosts made for the
    constant-h box hold every support.  Rows: the standard gradient (the pair-symmetric
    passes: one h, and each side of a pair at its own h) and all six gradients fused
    (the general pass), each constant and varying, best of ``repeat`` in this process.
    """
    kern = get_kernel(kernel)
    geom = size_box(3, dx_over_h, 1.0 / (n * dx_over_h), kern.kappa)
    pset = build_periodic_set(geom, sigma_over_dx)
    n_all = pset.positions.shape[0]
    varied = geom.h * np.random.default_rng(20261215).uniform(1 - spread, 1.0, n_all)
    values = pset.fill(PlaneWave(geom.wave_vector).value(pset.positions[: pset.n_owned]))
    volumes = nominal_volumes(geom, n_all)
    cells = build_cell_list(pset.positions, kern.kappa * geom.h)
    cases = [("standard", ("standard",)), ("all six fused", FIXED_H_GRADIENTS)]
    for h in (geom.h, varied):  # compile (or load) both variants of both passes, untimed
        evaluate(pset.positions, 8, volumes, values, [kern], h, FIXED_H_GRADIENTS, cells=cells)
        evaluate(pset.positions, 8, volumes, values, [kern], h, ("standard",), cells=cells)
    rows = []
    for label, names in cases:
        times, rates = {}, {}
        for which, h in (("constant h", geom.h), ("h varying", varied)):
            times[which], est = _best(lambda h=h, names=names: evaluate(
                pset.positions, pset.n_targets, volumes, values, [kern], h, names, cells=cells),
                repeat)  # fmt: skip
            # smaller supports hold fewer pairs: compare pairs per second, not seconds
            pairs = float(est.neighbour_count.sum() - est.neighbour_count.size)
            rates[which] = pairs / times[which]
        rows.append({"estimators": label, "constant_seconds": times["constant h"],
                     "varying_seconds": times["h varying"],
                     "constant_pairs_per_second": rates["constant h"],
                     "varying_pairs_per_second": rates["h varying"],
                     "throughput_ratio": rates["h varying"] / rates["constant h"]})
    command = (f"sphstudy bench --h-spread {spread} --n {n} --dx-over-h {dx_over_h} "
               f"--kernel {kernel} --sigma-over-dx {sigma_over_dx} --repeat {repeat}")
    return {"command": command, "particles": pset.n_targets, "spread": spread, "rows": rows,
            "machine": platform.processor() or platform.machine()}


def format_varied_h(result) -> str:
    """Readable table of a :func:`run_varied_h` result."""
    lines = [f"# {result['command']}",
             f"{result['particles']:,} particles, h_a uniform in h·[{1 - result['spread']:g}, 1], "
             "one core", "", "| estimators | constant h: s | pairs/s | h varying: s | pairs/s "
             "| throughput varying / constant |", "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in result["rows"]:
        lines.append(f"| {r['estimators']} | {r['constant_seconds']:.3f} | "
                     f"{r['constant_pairs_per_second']:.3e} | {r['varying_seconds']:.3f} | "
                     f"{r['varying_pairs_per_second']:.3e} | {r['throughput_ratio']:.2f} |")
    return "\n".join(lines)


def run_graded(n=48, dx_over_h=0.8, kernel="cubic", sigma_over_dx=0.1, grading=0.5, repeat=2):
    """What a graded h costs per pair, beside one h, in one process (ratios of one run).

    The same n³ lattice (jittered by σ/Δx) twice: as the lattice scene (one h, the
    specialised passes) and as the graded scene along x with amplitude ``grading``
    (an h per particle, η times the local spacing).  Rows: the standard gradient (the
    pair-symmetric passes) and the corrected one (the general pass), each h form on
    the graded box beside one h; then, with h adaptive on the graded box, the solve
    itself and ``standard_gradh`` beside ``standard`` (the grad-h terms' cost: their
    extra sum in the same pass, and Ω and ∇h from the solve's last walk).  Throughput is
    pairs per second per core (smaller supports hold fewer pairs, so seconds alone
    would flatter a smaller h).  Best of ``repeat``.
    """
    from mpi4py import MPI

    from sphstudy.core.estimators import H_FORMS
    from sphstudy.core.smoothing import solve_adaptive
    from sphstudy.parallel.domain import Domain
    from sphstudy.scenes import get_scene

    kern = get_kernel(kernel)
    base = {"dim": 3, "dx_over_h": dx_over_h, "h_over_lambda": 1.0 / (n * dx_over_h),
            "sigma_over_dx": sigma_over_dx, "seed": 0, "direction": [1, 0, 0]}  # fmt: skip
    scenes = {"lattice": get_scene("lattice")(base),
              "graded": get_scene("graded")(base | {"grading": grading, "graded_axes": [0]})}
    sets, domains = {}, []
    for name, scene in scenes.items():
        geom = scene.geometry(kern.kappa, 10**9)
        domains.append(Domain.for_box(MPI.COMM_SELF.Dup(), geom))
        sets[name] = scene.build(geom, domains[-1], np.float64)
    solve_adaptive(sets["graded"], kern)  # load the compiled solve, untimed
    t0 = time.perf_counter()
    sets["adaptive"] = solve_adaptive(sets["graded"], kern)
    solve_seconds = time.perf_counter() - t0

    def timed(pset, names, form="gather", repeat=repeat):
        geom = pset.geom
        n_all = pset.positions.shape[0]
        values = pset.fill(PlaneWave(geom.wave_vector).value(pset.positions[: pset.n_owned]))
        volumes = np.broadcast_to(np.asarray(pset.nominal_volume, dtype=float), (n_all,))
        h_all = np.asarray(pset.h)  # cells as a campaign builds them (sphstudy.particles.case)
        cells = build_cell_list(pset.positions, kern.kappa * float(np.max(h_all)))
        seconds, est = _best(lambda: evaluate(
            pset.positions, pset.n_targets, volumes, values, [kern], pset.h, names, cells=cells,
            h_form=form, grad_h=pset.grad_h), repeat)  # fmt: skip
        pairs = float(est.neighbour_count.sum() - est.neighbour_count.size)
        return seconds, pairs / seconds

    for pset in sets.values():  # compile (or load) every pass variant, untimed
        for names in (("standard",), ("corrected",)):
            timed(pset, names, repeat=1)
    rows = []
    for label, names in (("standard (pair-symmetric pass)", ("standard",)),
                         ("corrected (general pass)", ("corrected",))):
        one_s, one_rate = timed(sets["lattice"], names)
        for form in H_FORMS:
            seconds, rate = timed(sets["graded"], names, form)
            rows.append({"estimator": label, "h": f"graded, {form}", "seconds": seconds,
                         "constant_seconds": one_s, "pairs_per_second": rate,
                         "cost_per_pair": one_rate / rate})  # fmt: skip
    std_s, std_rate = timed(sets["adaptive"], ("standard",))
    gradh_s, _ = timed(sets["adaptive"], ("standard_gradh",))
    command = (f"sphstudy bench --scene graded --grading {grading} --n {n} "
               f"--dx-over-h {dx_over_h} --kernel {kernel} --sigma-over-dx {sigma_over_dx} "
               f"--repeat {repeat}")  # fmt: skip
    for d in domains:
        d.free()
    worst = max(r["cost_per_pair"] for r in rows)
    return {
        "command": command, "particles": sets["graded"].n_targets, "grading": grading,
        "rows": rows, "adaptive": {
            "solve_seconds": solve_seconds, "standard_seconds": std_s, "gradh_seconds": gradh_s,
            "gradh_extra_over_standard": gradh_s / std_s - 1.0,
            "gradh_extra_with_solve": (gradh_s - std_s) / (std_s + solve_seconds),
            "iterations_mean": sets["adaptive"].provenance["adaptive_iterations_mean"],
            "pairs_per_second": std_rate},
        "targets": [{"figure": "variable-h cost per pair / constant h (worst form and pass)",
                     "measured": worst, "target": "<= 1.3", "met": worst <= 1.3}],
        "machine": platform.processor() or platform.machine(),
    }  # fmt: skip


def format_graded(result) -> str:
    """Readable tables of a :func:`run_graded` result."""
    a = result["adaptive"]
    lines = [f"# {result['command']}",
             f"{result['particles']:,} particles, spacing Δx₀(1 + a sin 2πx/L), a = "
             f"{result['grading']:g}, h = η × local spacing; one core", "",
             "| estimator | h | seconds | one h: seconds | pairs/s/core | cost per pair / one h |",
             "|---|---|---:|---:|---:|---:|"]  # fmt: skip
    for r in result["rows"]:
        lines.append(f"| {r['estimator']} | {r['h']} | {r['seconds']:.3f} | "
                     f"{r['constant_seconds']:.3f} | {r['pairs_per_second']:.3e} | "
                     f"{r['cost_per_pair']:.2f} |")  # fmt: skip
    lines += ["", "Adaptive h on the graded box (gather form):",
              f"- solve: {a['solve_seconds']:.3f} s ({a['iterations_mean']:.1f} Newton steps "
              "per particle on average, Ω and ∇h included)",
              f"- standard: {a['standard_seconds']:.3f} s; standard_gradh: "
              f"{a['gradh_seconds']:.3f} s (both the pair-symmetric pass; one more sum)",
              f"- grad-h terms: +{100 * a['gradh_extra_over_standard']:.0f}% of the standard "
              f"pass, +{100 * a['gradh_extra_with_solve']:.0f}% of pass and solve together",
              "", "| figure | measured | target | met |", "|---|---:|---:|---|"]
    for t in result["targets"]:
        lines.append(f"| {t['figure']} | {t['measured']:.3g} | {t['target']} | "
                     f"{'yes' if t['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)


def run_dynamics(n=64, dx_over_h=0.5, kernel="cubic", sigma_over_dx=0.1, steps=5, repeat=3):
    """One relaxation step (:mod:`sphstudy.dynamics.motion`) against one standard-gradient pass.

    Runs on the ranks it was started on (``mpiexec -n 2 sphstudy bench --dynamics``): an
    n³ jittered lattice (Δx = 1) decomposed over them, a "+" form step at P = c²ρ with
    damping, and on the same particles and halo the standard gradient of a plane wave by
    :func:`sphstudy.core.operators.evaluate` with its own cell list (the fused pass the
    campaign runs).  Each figure is the slowest rank's wall time between barriers (what
    a parallel step costs), best of ``steps`` steps and of ``repeat`` passes, after a
    warm-up that compiles both.
    """
    from mpi4py import MPI

    from sphstudy.core.lattice import gaussian_displacements
    from sphstudy.dynamics.motion import (
        Forces,
        accelerations,
        lattice_density,
        start_state,
        step,
        time_step,
    )
    from sphstudy.parallel.domain import Domain, world

    comm = world()
    kern = get_kernel(kernel)
    h = 1.0 / dx_over_h
    domain = Domain(comm, 3, n, float(n))
    gids = domain.owned_gids()
    sites = np.stack([gids % n, (gids // n) % n, gids // (n * n)], axis=1) + 0.5
    positions = sites + sigma_over_dx * gaussian_displacements(gids, 3, 0)
    rho0 = lattice_density(kern, 3, 1.0, h)
    forces = Forces(kern, h, 1.0, rho0, rho0, damping_time=2.0 * h)
    state = start_state(domain, positions, gids)
    accelerations(state, forces)
    step(state, forces, time_step(state, forces, 0.25))  # compile (or load) the passes

    def timed(fn):
        comm.Barrier()
        t0 = time.perf_counter()
        fn()
        return comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)

    halo = state.last["halo"]
    n_owned = state.positions.shape[0]
    values = halo.fill(PlaneWave(np.array([2.0 * math.pi / n, 0.0, 0.0])).value(state.positions))
    volumes = np.ones(halo.positions.shape[0])

    def gradient():
        return evaluate(halo.positions, n_owned, volumes, values, [kern], h, ("standard",))

    est = gradient()
    pairs = comm.allreduce(int(est.neighbour_count.sum()) - n_owned)
    pass_seconds = min(timed(gradient) for _ in range(repeat))
    before = dict(state.seconds)
    step_seconds = min(timed(lambda: step(state, forces, time_step(state, forces, 0.25)))
                       for _ in range(steps))  # fmt: skip
    parts = {k: comm.allreduce((state.seconds[k] - before.get(k, 0.0)) / steps, op=MPI.MAX)
             for k in state.seconds}  # fmt: skip
    domain.free()
    ranks = comm.Get_size()
    ratio = step_seconds / pass_seconds
    return {
        "command": f"mpiexec -n {ranks} sphstudy bench --dynamics --n {n} --dx-over-h "
                   f"{dx_over_h} --kernel {kernel} --sigma-over-dx {sigma_over_dx}",
        "particles": n**3, "ranks": ranks, "pairs": pairs,
        "pass_seconds": pass_seconds, "step_seconds": step_seconds,
        "step_parts_mean_seconds": parts, "step_over_pass": ratio,
        "pass_pairs_per_second_per_core": pairs / pass_seconds / ranks,
        # a step is two pair passes (density, force)
        "step_pairs_per_second_per_core": 2 * pairs / step_seconds / ranks,
        "targets": [_target("relaxation step / standard-gradient pass", ratio, "<=", 3.0)],
        "machine": platform.processor() or platform.machine(),
    }  # fmt: skip


def format_dynamics(result) -> str:
    """A readable table of a :func:`run_dynamics` result."""
    lines = [f"# {result['command']}",
             f"{result['particles']:,} particles on {result['ranks']} ranks, "
             f"{result['pairs']:,} pairs (0 < r < κh); slowest rank's wall time", "",
             "| what | seconds | pairs/s/core |", "|---|---:|---:|",
             f"| standard gradient (fused pass, own cell list) | {result['pass_seconds']:.3f} | "
             f"{result['pass_pairs_per_second_per_core']:.3e} |",
             f"| relaxation step (migrate, halo, cells, ρ, exchange, force) | "
             f"{result['step_seconds']:.3f} | {result['step_pairs_per_second_per_core']:.3e} |",
             "", "Step, mean per part (slowest rank): " + ", ".join(
                 f"{k} {v:.3f} s" for k, v in result["step_parts_mean_seconds"].items()),
             "", "| figure | measured | target | met |", "|---|---:|---:|---|"]  # fmt: skip
    for t in result["targets"]:
        lines.append(f"| {t['figure']} | {t['measured']:.3g} | {t['target']} | "
                     f"{'yes' if t['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)


def write_json(result, path) -> None:
    with open(path, "w") as fh:
        json.dump(result, fh, indent=2)


def run_scaling(n=96, dx_over_h=0.5, kernel="cubic", ranks=(1, 2), estimators=("standard",),
                sigma_over_dx=0.0):  # fmt: skip
    """Strong scaling of one n³ case: the real program under ``mpiexec -n r`` for each r.

    The first launch also warms the compilation cache, so it is run twice and the
    second timing kept.
    """
    import subprocess
    import sys
    from pathlib import Path

    mpiexec = Path(sys.executable).parent / "mpiexec"
    h_over_lambda = 1.0 / (n * dx_over_h)
    rows = []
    for i, r in enumerate(ranks):
        cmd = [str(mpiexec), "-n", str(r), sys.executable, "-m", "sphstudy.cli", "case",
               "--dim", "3", "--kernels", kernel, "--dx-over-h", repr(dx_over_h),
               "--h-over-lambda", repr(h_over_lambda), "--sigma-over-dx", repr(sigma_over_dx),
               "--estimators", ",".join(estimators), "--ranks-per-case", str(r),
               "--format", "json"]  # fmt: skip
        for _ in range(2 if i == 0 else 1):
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        result = json.loads(proc.stdout)[0]
        rows.append({"ranks": r, "rank_grid": result["rank_grid"],
                     "timings": {k: result["timings"].get(k, 0.0) for k in TIMING_KEYS},
                     "l2": {e: result["kernels"][kernel]["gradient"][e]["l2"]
                            for e in estimators}})  # fmt: skip
    base = rows[0]["timings"]["total"]
    for row in rows:
        row["speedup"] = base / row["timings"]["total"]
    capacity = machine_parallel_capacity(max(ranks)) if max(ranks) > 1 else 1.0
    return {
        "machine_parallel_capacity": capacity,
        "command": f"sphstudy bench --scaling --n {n} --dx-over-h {dx_over_h} --kernel {kernel} "
        f"--ranks {','.join(map(str, ranks))} --estimators {','.join(estimators)}",
        "box": {"dim": 3, "n": n, "particles": n**3, "kernel": kernel, "dx_over_h": dx_over_h},
        "rows": rows,
    }


CAMPAIGN_SCALING_SPEC = """
[campaign]
name = "bench_campaign_scaling"
description = "200 small 3D cases for sphstudy bench --campaign-scaling"
[grid]
kernel = ["cubic"]
dx_over_h = [0.5, 0.6, 0.7, 0.8, 0.9]
h_over_lambda = [0.25, 0.2]
sigma_over_dx = [0.0, 0.1]
estimator = ["standard"]
seed = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
"""


def run_campaign_scaling(ranks=(1, 2)) -> dict:
    """Cases per second of a 200-case campaign of small boxes under ``mpiexec -n r``.

    Two figures per rank count, each the best of three launches after one that warms
    the compile cache:
    the wall time of the whole ``sphstudy run`` command, and the campaign's own
    running time (its last progress line: first case to last journalled case).  The
    difference is start-up and wrap-up (imports, MPI, the final file and tables,
    ~2 s), the same on any number of ranks, so the issue-7 figure is the running
    throughput; the machine's own capacity is measured in the same run.
    """
    import re
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    mpiexec = Path(sys.executable).parent / "mpiexec"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "campaign.toml"
        spec.write_text(CAMPAIGN_SCALING_SPEC)
        for r in ranks:
            seconds = running = math.inf
            for attempt in range(4):  # the first warms the compile cache; best of the rest
                out = Path(tmp) / f"r{r}_{attempt}.h5"
                t0 = time.perf_counter()
                proc = subprocess.run([str(mpiexec), "-n", str(r), sys.executable, "-m",
                                       "sphstudy.cli", "run", str(spec), "-o", str(out)],
                                      check=True, capture_output=True, text=True)  # fmt: skip
                if attempt:
                    seconds = min(seconds, time.perf_counter() - t0)
                    this = float(re.findall(r"elapsed ([0-9.]+) s", proc.stderr)[-1])
                    if this < running:
                        running, best = this, out
            rows.append({"ranks": r, "seconds": seconds, "cases_per_second": 200 / seconds,
                         "running_seconds": running,
                         "running_cases_per_second": 200 / running})  # fmt: skip
            if r == min(ranks):  # each group's own measured time, for the simulator
                from sphstudy.campaign.runner import measured_group_seconds
                from sphstudy.campaign.spec import load_spec

                campaign = load_spec(spec)
                measured = measured_group_seconds(campaign, best)  # the run of that row
    from sphstudy.parallel.schedule import SERVE_SECONDS, oversubscription, simulate

    # the simulator on the groups' times measured on the fewest ranks, each with its share
    # of what the timings leave out (records, Python between the timed parts), read off
    # that same run: so the first row matches by construction and the others are predicted
    extra = (rows[0]["running_seconds"] - sum(measured) - SERVE_SECONDS * len(measured)) / len(
        measured)
    costs = sorted((m + extra for m in measured), reverse=True)
    cores = len(os.sched_getaffinity(0))
    for row in rows:
        row["predicted_running_seconds"] = (simulate(costs, row["ranks"])["seconds"]
                                            * oversubscription(row["ranks"], cores))  # fmt: skip
    for row in rows:
        row["speedup"] = row["cases_per_second"] / rows[0]["cases_per_second"]
        row["running_speedup"] = (row["running_cases_per_second"]
                                  / rows[0]["running_cases_per_second"])  # fmt: skip
    return {"command": "sphstudy bench --campaign-scaling --ranks " + ",".join(map(str, ranks)),
            "cases": 200, "rows": rows,
            "machine_parallel_capacity": machine_parallel_capacity(max(ranks))}  # fmt: skip


def format_campaign_scaling(result) -> str:
    lines = [f"# {result['command']}", f"{result['cases']} small 3D cases (n = 4..10 per side)",
             "", "| ranks | wall s | cases/s | speed-up | running s | cases/s | speed-up | "
             "simulated running s |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for row in result["rows"]:
        predicted = row.get("predicted_running_seconds", float("nan"))
        lines.append(f"| {row['ranks']} | {row['seconds']:.2f} | {row['cases_per_second']:.1f} "
                     f"| {row['speedup']:.2f} | {row['running_seconds']:.2f} | "
                     f"{row['running_cases_per_second']:.1f} | {row['running_speedup']:.2f} | "
                     f"{predicted:.2f} ({predicted / row['running_seconds'] - 1:+.0%}) |")
    last = result["rows"][-1]
    capacity = result["machine_parallel_capacity"]
    met = "met" if last["running_speedup"] >= 1.8 else "not met"
    lines += ["", "wall: the whole command; running: first to last case (start-up and the final "
              "file and tables are the same on any number of ranks)",
              f"issue 7: campaign throughput 1 → {last['ranks']} ranks "
              f"{last['running_speedup']:.2f}× (target >= 1.8: {met}); this machine runs "
              "2 compute-bound processes at "
              f"{result['machine_parallel_capacity']:.2f}× the throughput of one (same run)",
              f"issue 21: running throughput {last['running_speedup'] / capacity:.2f}× the "
              f"machine's own {last['ranks']}-process capacity (target >= 0.9: "
              f"{'met' if last['running_speedup'] >= 0.9 * capacity else 'not met'}); "
              "simulated: sphstudy.parallel.schedule.simulate on the groups' times measured on "
              f"{result['rows'][0]['ranks']} rank(s) with that run's untimed share per group "
              "(so its own row matches by construction; target: the others within 15%)"]
    return "\n".join(lines)


def format_scaling(result) -> str:
    """Readable table of a :func:`run_scaling` result (seconds on rank 0 of the case)."""
    head = "| ranks | grid | " + " | ".join(TIMING_KEYS) + " | speed-up |"
    lines = [f"# {result['command']}",
             f"3D box {result['box']['n']}³ = {result['box']['particles']:,} particles, "
             f"{result['box']['kernel']}, Δx/h = {result['box']['dx_over_h']}", "", head,
             "|" + "---:|" * (len(TIMING_KEYS) + 3)]  # fmt: skip
    for row in result["rows"]:
        cells = " | ".join(f"{row['timings'][k]:.3f}" for k in TIMING_KEYS)
        grid = "×".join(map(str, row["rank_grid"]))
        lines.append(f"| {row['ranks']} | {grid} | {cells} | {row['speedup']:.2f} |")
    last = result["rows"][-1]
    met = "met" if last["speedup"] >= 1.8 else "not met"
    lines += ["", f"issue 7: strong scaling 1 → {last['ranks']} ranks {last['speedup']:.2f}× "
              f"(target >= 1.8: {met}); this machine runs {last['ranks']} compute-bound "
              f"processes at {result['machine_parallel_capacity']:.2f}× the throughput of one "
              "(measured in this run): no speed-up can exceed that"]
    return "\n".join(lines)


# ------------------------------------------------------------------ against plain C
def _nominal_mhz() -> float | None:
    """The CPU clock Linux reports (the nominal one on most VMs), for cycle estimates."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1])
    except OSError:
        pass
    return None


def _probe_table(kern, dim, dtype):
    """A stand-in kernel of the same support and norm whose w'(q) is a constant: the pass
    built on it does all but the kernel evaluation, so the time difference is its share."""
    from sphstudy.core.kernels import KIND_PIECEWISE, KernelTable

    t = kern.table(dim, dtype)
    return KernelTable(KIND_PIECEWISE, t.kappa, np.array([0.0, t.kappa], dtype=dtype),
                       np.zeros(1, dtype=dtype), np.ones((1, 1), dtype=dtype),
                       -np.ones((1, 1), dtype=dtype), t.norm)  # fmt: skip


def _pass_anatomy(pset, volumes, values, kern, h, dtype, repeat):
    """Candidates per pair, ns per candidate and per pair, and the kernel's share of the
    specialised standard pass, timed on the cell-sorted arrays (the pass alone)."""
    from sphstudy.core.contract import condition_limit, finishing_offsets
    from sphstudy.core.passes import gradient_source, load_pass

    cells = build_cell_list(pset.positions, kern.kappa * h)
    order = cells.order
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    columns = sorted_columns(pset.positions, order, dtype)
    vol = np.ascontiguousarray(np.broadcast_to(volumes[order], (1, order.size)), dtype=dtype)
    field = np.ascontiguousarray(values[order], dtype=dtype)
    targets = np.sort(rank[: pset.n_targets])
    out = {}
    for label, table in (("pass", kern.table(3, dtype)), ("probe", _probe_table(kern, 3, dtype))):
        fn = load_pass(gradient_source([table], 3, False, dtype))
        n = targets.size
        count = np.zeros(n, dtype=np.int64)
        # the standard form's finishing only (the other rows of the offsets off)
        est_off = finishing_offsets(3, 0)
        est_off[1:] = -1
        finishing = (np.zeros((n, 3), dtype=dtype), est_off, -1, condition_limit(dtype),
                     np.zeros((1, est_off.shape[0], n, 3), dtype=dtype), np.zeros((1, 2, n)),
                     np.zeros((1, n), dtype=np.int64), np.zeros((1, 3, n)),
                     np.zeros((1, n), dtype=dtype))  # fmt: skip

        slots = np.arange(n)

        def once(fn=fn, count=count, finishing=finishing, slots=slots):
            return fn(*columns, vol, field, targets, slots, cells.origin,
                      float(cells.cell_size), cells.shape, cells.start, cells.reach,
                      dtype.type(h), *finishing, count)

        once()
        out[label], candidates = _best(once, repeat)
    pairs = int(count.sum()) - targets.size
    mhz = _nominal_mhz()
    return {"candidates": int(candidates), "pairs": pairs,
            "candidates_per_pair": candidates / pairs,
            "ns_per_candidate": 1e9 * out["pass"] / candidates,
            "ns_per_pair": 1e9 * out["pass"] / pairs,
            "cycles_per_pair_nominal": None if mhz is None else 1e6 * mhz * out["pass"] / pairs,
            "nominal_mhz": mhz, "kernel_share": 1.0 - out["probe"] / out["pass"]}


def run_vs_c(n=96, dx_over_h=0.5, sigma_over_dx=0.0, repeat=3) -> dict:
    """sphstudy's standard gradient (cell list + pass) against a plain C cell-list loop.

    Both run on the same particles (targets and ghosts) on one core, alternated ``repeat``
    times, best of each; the C result is checked against sphstudy's before its time is
    used.  float32 is timed against the float64 C program (the issue's yardstick) and
    its own float32 build is shown beside it.
    """
    from sphstudy.bench import c_reference as bench_c

    if bench_c.compiler() is None:
        return {"skipped": "no C compiler ($CC, gcc or cc) on this machine: --vs-c skipped"}
    kern = get_kernel("cubic")
    geom = size_box(3, dx_over_h, 1.0 / (n * dx_over_h), kern.kappa)
    sets = {}
    for dtype in (np.dtype(np.float64), np.dtype(np.float32)):
        warm_up({"dim": 3, "precision": dtype.name, "operators": ["gradient"],
                 "laplacians": []}, [([kern], ("standard",), ["nominal"])])  # fmt: skip
        pset = build_periodic_set(geom, sigma_over_dx, dtype=dtype)
        wave = PlaneWave(geom.wave_vector)
        values = pset.fill(wave.value(pset.positions[: pset.n_owned].astype(float)))
        volumes = nominal_volumes(geom, pset.positions.shape[0])
        sets[dtype.name] = (pset, values, volumes, bench_c.build(dtype))

    def ours(name):
        pset, values, volumes, _ = sets[name]
        t0 = time.perf_counter()
        cells = build_cell_list(pset.positions, kern.kappa * geom.h)
        est = evaluate(pset.positions, pset.n_targets, volumes, values, [kern], geom.h,
                       gradients=("standard",), cells=cells, dtype=name)  # fmt: skip
        return time.perf_counter() - t0, est.gradients[kern.label]["standard"]

    def theirs(name):
        pset, values, volumes, exe = sets[name]
        out = bench_c.run_reference(pset.positions, pset.n_targets, volumes, values, geom.h,
                                    name, exe)  # fmt: skip
        return out["cells_seconds"] + out["loop_seconds"], out

    best = {}
    checks = {}
    for _ in range(repeat):
        for name in sets:
            for who, fn in (("sphstudy", ours), ("C", theirs)):
                seconds, out = fn(name)
                key = (who, name)
                best[key] = min(best.get(key, np.inf), seconds)
                checks[key] = out
    tolerance = {"float64": 1e-12, "float32": 1e-4}
    for name in sets:
        mine, ref = checks[("sphstudy", name)], checks[("C", name)]["gradient"]
        error = float(np.max(np.abs(mine - ref)) / np.max(np.abs(ref)))
        if not error <= tolerance[name]:
            raise RuntimeError(f"the C reference and sphstudy disagree in {name}: max relative "
                               f"difference {error:.2e} > {tolerance[name]:g}")  # fmt: skip
        checks[name] = error
    pairs = checks[("C", "float64")]["pairs"]
    pset64, values64, volumes64, _ = sets["float64"]
    anatomy = _pass_anatomy(pset64, volumes64, values64, kern, geom.h, np.dtype(np.float64),
                            repeat)  # fmt: skip
    c64 = best[("C", "float64")]
    ratio64 = best[("sphstudy", "float64")] / c64
    ratio32 = best[("sphstudy", "float32")] / c64
    return {
        "command": f"sphstudy bench --vs-c --n {n} --dx-over-h {dx_over_h} "
        f"--sigma-over-dx {sigma_over_dx} --repeat {repeat}",
        "particles": geom.n_particles, "pairs": pairs,
        "c_flags": " ".join(bench_c.FLAGS), "c_compiler": bench_c.compiler(),
        "seconds": {f"{who} {name}": s for (who, name), s in best.items()},
        "pairs_per_second": {f"{who} {name}": pairs / s for (who, name), s in best.items()},
        "max_relative_difference": {name: checks[name] for name in sets},
        "anatomy": anatomy,
        "targets": [
            _target("standard f64, sphstudy time / C time (cell list included)", ratio64, "<=",
                    0.6),
            _target("standard f32, sphstudy time / C float64 time", ratio32, "<=", 0.35),
        ],
    }  # fmt: skip


def format_vs_c(result) -> str:
    if "skipped" in result:
        return result["skipped"]
    a = result["anatomy"]
    cycles = ("" if a["cycles_per_pair_nominal"] is None else
              f", {a['cycles_per_pair_nominal']:.1f} cycles per pair at the nominal "
              f"{a['nominal_mhz']:.0f} MHz")  # fmt: skip
    lines = [f"# {result['command']}",
             f"cubic, {result['particles']:,} particles, {result['pairs']:,} pairs; C: "
             f"{result['c_compiler']} {result['c_flags']}, 27 cells of side 2h, full loop",
             "", "| program | seconds | pairs/s/core |", "|---|---:|---:|"]  # fmt: skip
    for key, seconds in result["seconds"].items():
        lines.append(f"| {key} | {seconds:.3f} | {result['pairs_per_second'][key]:.3e} |")
    lines += ["", f"results agree to {result['max_relative_difference']['float64']:.1e} "
              f"(f64) and {result['max_relative_difference']['float32']:.1e} (f32) of the "
              "largest gradient",
              f"the pass alone (f64): {a['candidates_per_pair']:.2f} candidates per pair, "
              f"{a['ns_per_candidate']:.2f} ns per candidate, {a['ns_per_pair']:.2f} ns per "
              f"pair{cycles}; kernel evaluation {100 * a['kernel_share']:.0f}% of it",
              "", "| figure | measured | target | met |", "|---|---:|---:|---|"]  # fmt: skip
    for t in result["targets"]:
        lines.append(f"| {t['figure']} | {t['measured']:.3g} | {t['target']} | "
                     f"{'yes' if t['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)


# ------------------------------------------------------------------ a whole run
def run_whole(n=128, repeat=2) -> dict:
    """Wall time of a whole ``sphstudy run`` of one n³ standard case on one rank, warm.

    The campaign is one case (cubic, Δx/h = 0.5, a perfect lattice of n³ particles, the
    standard gradient); the process is started ``repeat + 1`` times (the first fills the
    compile cache and is not counted), each into a fresh output, and timed from outside.
    The record's own timings give the split; the figures are wall time over the pass alone,
    and the speed against the same case as one plain C process (:func:`_whole_c_process`).
    """
    import subprocess
    import sys
    import tempfile

    from sphstudy.campaign.store import read_cases

    exe = [sys.executable, "-m", "sphstudy.cli"]  # this interpreter's sphstudy
    spec = (f'[campaign]\nname = "whole-run"\ntiming = "fused"\n[grid]\nkernel = ["cubic"]\n'
            f"dx_over_h = [0.5]\nh_over_lambda = [{1.0 / (n * 0.5)!r}]\n"
            'sigma_over_dx = [0.0]\nestimator = ["standard"]\n')  # fmt: skip
    best = None
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/whole.toml"
        with open(path, "w") as fh:
            fh.write(spec)
        for i in range(repeat + 1):
            out = f"{tmp}/run{i}.h5"
            t0 = time.perf_counter()
            subprocess.run([*exe, "run", path, "-o", out, "--quiet"], check=True,
                           capture_output=True, text=True)  # fmt: skip
            wall = time.perf_counter() - t0
            record = next(iter(read_cases(out).values()))
            if i and (best is None or wall < best[0]):
                best = (wall, {k: float(v) for k, v in record["timings"].items()
                               if isinstance(v, (int, float, np.floating))})  # fmt: skip
    wall, timings = best
    timings.pop("cases_sharing", None)
    # the process's start-up (interpreter to loaded kernels) is not a step of the case
    startup = timings.pop("startup_max", 0.0)
    timings.pop("startup_mean", None)
    accounted = sum(v for k, v in timings.items() if k != "total")
    out = {"command": f"sphstudy bench --whole-run --n {n} --repeat {repeat}",
           "particles": n**3, "wall_seconds": wall, "timings": timings,
           "startup_seconds": startup,
           "outside_the_case_seconds": wall - accounted - startup,
           "targets": [_target("whole warm run / pass alone", wall / timings["estimators"],
                               "<=", 1.3)]}  # fmt: skip
    return out | _whole_c_process(n, repeat, record["metrics"]["l2"], out)


def _whole_c_process(n, repeat, l2, result) -> dict:
    """The same case as one C process (c_reference.WHOLE_SOURCE), best of ``repeat`` runs
    after one untimed; its L2 must be sphstudy's to round-off before its time is used."""
    from sphstudy.bench import c_reference

    if c_reference.compiler() is None:
        return {"c_whole": "no C compiler ($CC, gcc or cc): not measured"}
    exe = c_reference.build_whole()
    runs = [c_reference.run_whole_process(n, 0.5, exe) for _ in range(repeat + 1)][1:]
    c = min(runs, key=lambda r: r["seconds"])
    if not abs(c["l2"] - l2) <= 1e-9 * abs(l2):
        raise RuntimeError(f"the C whole-case process disagrees with sphstudy: L2 {c['l2']!r} "
                           f"against {l2!r}; its time is not comparable")  # fmt: skip
    speed = c["seconds"] / result["wall_seconds"]
    return {"c_whole": c | {"l2_sphstudy": l2},
            "targets": result["targets"] + [_target("whole run speed / a whole C process's",
                                                    speed, ">=", 0.8)]}  # fmt: skip


def format_whole(result) -> str:
    t = result["timings"]
    lines = [f"# {result['command']}",
             f"one {result['particles']:,}-particle standard case, one rank, warm: "
             f"{result['wall_seconds']:.2f} s from outside", "",
             "| step | seconds | share |", "|---|---:|---:|"]  # fmt: skip
    for key in [k for k in TIMING_KEYS if k in t] + sorted(set(t) - set(TIMING_KEYS)):
        if key != "total":  # the disorder statistics are the set's, outside the case's steps
            lines.append(f"| {key} | {t[key]:.3f} | {t[key] / result['wall_seconds']:.0%} |")
    startup, rest = result["startup_seconds"], result["outside_the_case_seconds"]
    lines.append(f"| start-up (interpreter, imports, MPI, loaded kernels) | {startup:.3f} | "
                 f"{startup / result['wall_seconds']:.0%} |")
    lines.append(f"| planning, HDF5, exit | {rest:.3f} | {rest / result['wall_seconds']:.0%} |")
    c = result.get("c_whole")
    if isinstance(c, dict):
        lines += ["", f"the same case as one plain C process (`gcc -O3 -march=native`: lattice, "
                  f"images, cell list, the standard gradient, its L2): {c['seconds']:.2f} s from "
                  f"outside, L2 {c['l2']:.10g} (sphstudy {c['l2_sphstudy']:.10g}), "
                  f"{c['pairs']:,} pairs"]  # fmt: skip
    elif c:
        lines += ["", f"the whole C process: {c}"]
    lines += ["", "| figure | measured | target | met |", "|---|---:|---:|---|"]
    for x in result["targets"]:
        lines.append(f"| {x['figure']} | {x['measured']:.3g} | {x['target']} | "
                     f"{'yes' if x['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)


# ------------------------------------------------------------------ peak memory
_RSS_SCRIPT = """
import resource, sys
from mpi4py import MPI
from sphstudy.cli import main
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
code = main(["run", sys.argv[1], "-o", sys.argv[2], "--quiet", "--force"])
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rows = MPI.COMM_WORLD.gather((base, peak), root=0)
if MPI.COMM_WORLD.Get_rank() == 0:
    print("RSS", *[f"{b},{p}" for b, p in rows])
"""


def run_memory(n=256, ranks=2) -> dict:
    """Peak resident memory of a whole ``sphstudy run`` of one n³ case, all six gradients.

    The case (cubic, Δx/h = 0.5, a jittered lattice at σ/Δx = 0.1, every gradient
    estimator of one h fused in one pass) runs under ``mpiexec -n ranks``; each rank
    reports its peak RSS (``getrusage``, kB) and its RSS after start-up. The figure is
    the ranks' peaks summed over the particles (ghosts, the halo and the interpreter
    included).
    """
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    mpiexec = Path(sys.executable).with_name("mpiexec")
    spec = (f'[campaign]\nname = "memory"\ntiming = "fused"\n[grid]\nkernel = ["cubic"]\n'
            f"dx_over_h = [0.5]\nh_over_lambda = [{1.0 / (n * 0.5)!r}]\n"
            'sigma_over_dx = [0.1]\nestimator = ["standard", "difference", "symmetric", '
            '"shepard", "corrected", "rk1"]\n')  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "memory.toml")
        with open(path, "w") as fh:
            fh.write(spec)
        t0 = time.perf_counter()
        proc = subprocess.run([str(mpiexec if mpiexec.exists() else "mpiexec"), "-n",
                               str(ranks), sys.executable, "-c", _RSS_SCRIPT, path,
                               os.path.join(tmp, "memory.h5")], capture_output=True,
                              text=True, check=True)  # fmt: skip
        wall = time.perf_counter() - t0
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RSS"))
    pairs = [tuple(int(v) * 1024 for v in item.split(",")) for item in line.split()[1:]]
    peak = sum(p for _, p in pairs)
    base = sum(b for b, _ in pairs)
    return {"command": f"sphstudy bench --memory --n {n} --ranks {ranks}", "particles": n**3,
            "ranks": ranks, "wall_seconds": wall, "peak_bytes": peak, "startup_bytes": base,
            "targets": [_target("peak RSS per particle, all gradient estimators, bytes",
                                peak / n**3, "<=", 250)],
            "per_rank": [{"startup_bytes": b, "peak_bytes": p} for b, p in pairs]}  # fmt: skip


def format_memory(result) -> str:
    n = result["particles"]
    lines = [f"# {result['command']}",
             f"one {n:,}-particle case, all six gradient estimators, on {result['ranks']} "
             f"ranks: {result['wall_seconds']:.1f} s",
             f"peak RSS {result['peak_bytes'] / 2**20:.0f} MiB over the ranks "
             f"({result['peak_bytes'] / n:.0f} B per particle), of which "
             f"{result['startup_bytes'] / 2**20:.0f} MiB the interpreters and libraries at "
             f"start-up ({result['startup_bytes'] / n:.0f} B per particle)", "",
             "| figure | measured | target | met |", "|---|---:|---:|---|"]  # fmt: skip
    for x in result["targets"]:
        lines.append(f"| {x['figure']} | {x['measured']:.3g} | {x['target']} | "
                     f"{'yes' if x['met'] else 'no'} |")  # fmt: skip
    return "\n".join(lines)
