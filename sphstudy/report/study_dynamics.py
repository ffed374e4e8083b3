r"""The report's dynamics sections (issue 16): particle order, glasses, tension, pairing.

Four sections, each with rules fixed before its campaign was first run at full size
(pilots on single boxes were seen while the code was written; their figures are named
where a rule's threshold comes from them):

1. **Particle order** (``dynamics_glass_symmetric``, ``dynamics_glass_difference``): the
   same uniform random starts relaxed by the "+" form and by the difference form
   (:mod:`sphstudy.dynamics.relaxation`).  Claim (Price 2012, §3.2.2): the "+" form, whose pair
   forces
   all repel at P > 0, orders the particles; the difference form, exact for a constant
   P, does not.  Rule: for every (kernel, Δx/h, seed) the "+" form's final glass (settled,
   or stopped at ``max_steps``: the table says which) has a zeroth-moment residual
   (median) at least 10× and a correction-matrix deviation (median) at least 2× below the
   difference form's (pilot, cubic at h/Δx = 1.2: 22× and 3.8×); a start relaxed by one
   form only leaves the claim untested.
2. **Glass against jitter** (``dynamics_glass_symmetric``, ``dynamics_jitter``): each
   glass case is matched, statistic by statistic, to the jittered lattice of its kernel,
   box and estimator with the same value (log-log interpolation along σ/Δx over the
   seed means); the discretisation part of the L2 error there (``l2_discretisation``:
   what the positions add to the smoothing error, which h alone sets) is the
   statistic's prediction — the pilot showed the whole L2 smoothing-dominated at
   h/λ = 0.1, where it could not tell the statistics apart.  Claim: some disorder
   statistic predicts the error across scenes.  Rule: the statistic that predicts the
   most glass cases (a glass whose value lies outside a jitter line's range is not
   predicted by it; ties go to the smallest median |log₁₀(predicted/measured)|)
   predicts every case, with that median below log₁₀ 2 (a factor 2) and every case
   within a factor 3.
3. **3D tensile instability** (computed here, Δx = m = c = 1, P₀ = −0.1, n³ boxes of
   n = max(8, 2⌈κh⌉ + 2), so a support never reaches half the box): per kernel and Δx/h,
   Swegle's criterion (W″(Δx) > 0 is unstable in tension), the 3D linear theory
   (:func:`sphstudy.dynamics.stability.dispersion_3d`), a seeded eigenmode and a noise start.
   *Verification*: the seeded mode grows at the theory's rate within 2% (code against
   its own derivation, docs/dynamics.md).  Claims: (a) Swegle's criterion predicts the
   3D instability — the noise start is unstable (growth > 100×) exactly where
   W″(Δx) > 0; (b) Monaghan's artificial stress (ε = 0.2, n = 4) suppresses it — no
   noise start grows past 100× with it where the criterion says unstable; (c) its cost
   in accuracy — where the stress does suppress the growth, the standard-gradient L2 on
   the state after 40 h/c of damped dynamics with it is within a factor 2 of the perfect
   lattice's.  Rule (c) was first applied to every case the criterion calls unstable;
   where the stress had not suppressed the growth that measured the instability, not
   the remedy, so it was restricted before the report was written (the other cases'
   errors are in the table).
4. **Pairing** (``dynamics_pairing``): glasses at h/Δx = 1.2, 1.5, 2 with B-splines and
   Wendlands.  A glass has *paired* when the 1st percentile of its nearest-neighbour
   distance is below 0.5 Δx.  Claims: (a) Dehnen & Aly's criterion (Ŵ < 0 within
   s ≤ 2πh/Δx, :func:`sphstudy.dynamics.stability.pairing`) predicts which glasses pair;
   (b) Wendland kernels never pair, B-splines do at the campaign's largest h/Δx (2; the
   quick report's 1.5) (Dehnen & Aly 2012, §5).
   The sign of Ŵ was first read with a margin of 10⁻³, which no kernel's 3D transform
   reaches (the B-splines' lobes are −5·10⁻⁴ and −2·10⁻⁵); the criterion is the sign
   itself, so it was restated to the transform's accuracy (10⁻¹²) before the report.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from sphstudy.analysis.plots import series_figure
from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.motion import lattice_density
from sphstudy.dynamics.relaxation import read_history
from sphstudy.dynamics.stability import (
    linear_growth_rate_3d,
    pairing,
    relaxed_state_errors,
    tensile_run_3d,
)
from sphstudy.report.claims import VERIFICATION, Claim, Section, figure_link, fmt, md_table, verdict
from sphstudy.scenes import scene_of

__all__ = ["CAMPAIGNS_ORDER", "CAMPAIGNS_GLASS", "CAMPAIGNS_PAIRING", "study_order",
           "study_glass_vs_jitter", "study_tension", "study_tension_quick",
           "study_pairing"]  # fmt: skip

CAMPAIGNS_ORDER = ("dynamics_glass_symmetric", "dynamics_glass_difference")
CAMPAIGNS_GLASS = ("dynamics_glass_symmetric", "dynamics_jitter")
CAMPAIGNS_PAIRING = ("dynamics_pairing",)
ORDER_ZEROTH_RATIO = 10.0
ORDER_MATRIX_RATIO = 2.0
ERROR = "l2_discretisation"  # the part of the error the particle positions make
MATCH_STATISTICS = ("zeroth_moment_median", "matrix_deviation_median", "nn_distance_median")
PREDICT_MEDIAN = math.log10(2.0)
PREDICT_MAX = math.log10(3.0)
TENSION_KERNELS = ("cubic", "quintic", "wendland_c2", "wendland_c4")
# from inside every kernel's inflection point (0.45: W″(Δx) < 0) to far past it
TENSION_DX_OVER_H = (0.45, 0.6, 0.8, 1.0, 1.2)
TENSION_PRESSURE = -0.1
TENSION_MAX_N = 12  # a box of more particles per side is skipped (cost), and says so
STRESS = {"stress_epsilon": 0.2, "stress_exponent": 4.0}
RATE_TOLERANCE = 0.02
COST_FACTOR = 2.0
PAIRED_NN = 0.5
# min Ŵ below −this is a negative lobe reached: the transform's own accuracy (1e-15,
# sphstudy.core.kernels.Kernel.fourier) with a margin; the criterion is the sign of Ŵ
PAIRING_NOISE = 1e-12


def _glass_history(row):
    """The stored statistics over time of the glass a case was evaluated on; None when the
    cache no longer holds it (the figure then leaves it out and says so)."""
    scene = scene_of(row)
    geom = scene.geometry(scene.kernel().kappa, 10**12)
    try:
        return read_history(scene.glass_file(geom))
    except (OSError, KeyError):
        return None


def _standard(rows):
    return [r for r in rows if r["estimator"] == "standard"]


# ------------------------------------------------------------------ 1. particle order
def study_order(rows, figs, root) -> Section:
    plus = {(r["kernel"], r["dx_over_h"], r["seed"]): r
            for r in _standard(rows["dynamics_glass_symmetric"])}  # fmt: skip
    diff = {(r["kernel"], r["dx_over_h"], r["seed"]): r
            for r in _standard(rows["dynamics_glass_difference"])}  # fmt: skip
    claim = Claim("order_plus_form",
                  "Interparticle forces of the \"+\" form are always repulsive, so particles tend "
                  "towards regular distributions; the difference form, exact for a constant "
                  "pressure, has no such force (Price 2012, §3.2.2).",
                  f"for every (kernel, Δx/h, seed), from the same random start, the \"+\" glass's "
                  f"zeroth-moment residual (median) is ≥ {ORDER_ZEROTH_RATIO:g}× and its "
                  f"correction-matrix deviation (median) ≥ {ORDER_MATRIX_RATIO:g}× below the "
                  "difference form's, both at the end of their relaxations")
    table, ratios, histories = [], [], {}
    unmatched = sorted(plus.keys() ^ diff.keys())  # a start relaxed by one form only
    for key in sorted(plus.keys() & diff.keys()):
        p, d = plus[key]["metrics"], diff[key]["metrics"]
        z = d["relax_final_zeroth_moment_median"] / p["relax_final_zeroth_moment_median"]
        m = d["relax_final_matrix_deviation_median"] / p["relax_final_matrix_deviation_median"]
        ratios.append((key, z, m))
        if key[2] == 0:
            pair = (_glass_history(plus[key]), _glass_history(diff[key]))
            if None not in pair:
                histories[key] = pair
    by_set = {}
    for (kernel, dxh, _), z, m in ratios:
        by_set.setdefault((kernel, dxh), []).append((z, m))
    for form, source in (("+", plus), ("difference", diff)):
        for kernel, dxh in sorted(by_set):
            members = [source[k]["metrics"] for k in source if k[:2] == (kernel, dxh)]
            mean = {s: statistics.fmean(m[f"relax_final_{s}"] for m in members)
                    for s in ("zeroth_moment_median", "matrix_deviation_median",
                              "nn_distance_median", "nn_distance_p01")}  # fmt: skip
            table.append([form, kernel, fmt(1 / dxh), len(members),
                          fmt(statistics.fmean(m["relax_steps"] for m in members)),
                          f"{sum(m['relax_settled'] > 0 for m in members)}/{len(members)}",
                          *(fmt(mean[s]) for s in mean)])
    if ratios:
        ok = all(z >= ORDER_ZEROTH_RATIO and m >= ORDER_MATRIX_RATIO for _, z, m in ratios)
        # a set relaxed by one form only cannot confirm the claim (nor refute it)
        claim.verdict = verdict(None if unmatched and ok else ok)
        worst_z = min(ratios, key=lambda t: t[1])
        worst_m = min(ratios, key=lambda t: t[2])
        claim.numbers = {"sets": len(ratios), "min_zeroth_ratio": worst_z[1],
                         "min_matrix_ratio": worst_m[2]}  # fmt: skip
        claim.evidence = (f"{len(ratios)} (kernel, Δx/h, seed) sets; smallest ratios "
                          f"{worst_z[1]:.3g}× (zeroth moment, {worst_z[0][0]} h/Δx = "
                          f"{1 / worst_z[0][1]:.3g}) and {worst_m[2]:.3g}× (matrix, "
                          f"{worst_m[0][0]} h/Δx = {1 / worst_m[0][1]:.3g})"
                          + (f"; {len(unmatched)} sets relaxed by one form only"
                             if unmatched else ""))  # fmt: skip
    else:
        claim.evidence = "no pair of glasses in the campaigns"
    series = []
    for (kernel, dxh, _), (hp, hd) in sorted(histories.items()):
        label = f"{kernel} h/Δx={1 / dxh:.3g}"
        series.append({"label": label, "x": hp["time_hc"], "y": hp["zeroth_moment_median"],
                       "style": "line"})
        series.append({"label": f"difference {label}", "colour_of": label, "legend": False,
                       "x": hd["time_hc"], "y": hd["zeroth_moment_median"], "style": "both",
                       "hollow": True})  # fmt: skip
    body = ["From one uniform random start per seed (`scene = \"glass\"`, P = c²ρ, damping "
            "time 2 h/c, CFL 0.25), each form relaxes until its disorder statistics settle "
            "(the window rule of `sphstudy.dynamics.relaxation`). Means over the seeds:\n\n"
            + md_table(
                ["form", "kernel", "h/Δx", "seeds", "steps", "settled", "zeroth moment",
                 "matrix deviation", "nn distance (median)", "nn distance (1st pct)"], table)]
    if series:
        paths = series_figure(series, figs / "dynamics_order", "t / (h/c)",
                              "zeroth-moment residual (median)", log_x=False, invert_x=False,
                              title="random start, seed 0: '+' (lines) and difference (open)")
        body.append(figure_link(paths[0], root, "Dynamics: the zeroth-moment residual over "
                                "time under the \"+\" and the difference form"))
    return Section("Dynamics 1 — do particles tend towards regular distributions?",
                   list(CAMPAIGNS_ORDER), [claim], body)


# ------------------------------------------------------------------ 2. glass against jitter
def _jitter_lines(rows):
    """``{(kernel, Δx/h, h/λ, estimator): [(σ, {statistic: seed mean}, mean log L2)]}``."""
    groups = {}
    for r in rows:
        if not r["sigma_over_dx"]:  # the perfect lattice's statistics are round-off
            continue
        key = (r["kernel"], r["dx_over_h"], r["h_over_lambda"], r["estimator"])
        groups.setdefault(key, {}).setdefault(r["sigma_over_dx"], []).append(r)
    out = {}
    for key, by_sigma in groups.items():
        line = []
        for sigma, members in sorted(by_sigma.items()):
            stats = {s: statistics.fmean(m["metrics"][s] for m in members)
                     for s in MATCH_STATISTICS}  # fmt: skip
            line.append((sigma, stats, statistics.fmean(math.log10(m["metrics"][ERROR])
                                                         for m in members)))
        out[key] = line
    return out


def _predict(line, statistic, value):
    """(predicted log L2, matched σ) at ``value`` of ``statistic`` along a jitter line; None
    when the value lies outside the line's range.  Interpolated in log of the statistic
    (linear in the nearest-neighbour distance, an O(1) ratio), log of the error, over the
    line's points sorted by the statistic."""
    x = np.array([s[statistic] for _, s, _ in line])
    logs = x > 0
    if statistic != "nn_distance_median":
        x = np.log10(np.where(logs, x, np.nan))
        value = math.log10(value) if value > 0 else math.nan
    y = np.array([e for _, _, e in line])
    sigma = np.array([sg for sg, _, _ in line])
    keep = np.isfinite(x)
    x, y, sigma = x[keep], y[keep], sigma[keep]
    if not x.size or not np.isfinite(value) or not x.min() <= value <= x.max():
        return None
    order = np.argsort(x)
    return float(np.interp(value, x[order], y[order])), float(np.interp(value, x[order],
                                                                        sigma[order]))


def study_glass_vs_jitter(rows, figs, root) -> Section:
    lines = _jitter_lines(rows["dynamics_jitter"])
    glasses = rows["dynamics_glass_symmetric"]
    claim = Claim("glass_matched_statistic",
                  "A relaxed glass's gradient error is predicted by its disorder: the jittered "
                  "lattice with the same value of some disorder statistic has the same "
                  "discretisation error (the part the particle positions make).",
                  "for the statistic that predicts the most glass cases (ties: the smallest median "
                  "|log₁₀(predicted/measured)|): median ≤ log₁₀ 2, every case within a factor 3 "
                  "(prediction: log-log interpolation along the seed-mean jitter line of the "
                  "same kernel, box and estimator); a value outside a line's range is unpredicted")
    errors = {s: [] for s in MATCH_STATISTICS}
    missing = {s: 0 for s in MATCH_STATISTICS}
    table = {}
    for r in glasses:
        key = (r["kernel"], r["dx_over_h"], r["h_over_lambda"], r["estimator"])
        line = lines.get(key)
        if not line:  # no jitter line to match it on: unpredicted by every statistic
            for s in MATCH_STATISTICS:
                missing[s] += 1
            continue
        measured = math.log10(r["metrics"][ERROR])
        cell = table.setdefault(key, {"l2": [], **{s: [] for s in MATCH_STATISTICS}})
        cell["l2"].append(r["metrics"][ERROR])
        for s in MATCH_STATISTICS:
            got = _predict(line, s, r["metrics"][s])
            if got is None:
                missing[s] += 1
                continue
            errors[s].append(abs(got[0] - measured))
            cell[s].append(got[1])
    summary = {s: (statistics.median(e), max(e), len(e)) for s, e in errors.items() if e}
    rows_md = [[s, n, missing[s], f"{10**med:.3g}×", f"{10**worst:.3g}×"]
               for s, (med, worst, n) in summary.items()]  # fmt: skip
    if summary:
        # a statistic that leaves glasses unpredicted ranks after one that predicts them all
        best = min(summary, key=lambda s: (missing[s], summary[s][0]))
        med, worst, n = summary[best]
        claim.verdict = verdict(med <= PREDICT_MEDIAN and worst <= PREDICT_MAX
                                and missing[best] == 0)  # fmt: skip
        claim.numbers = {"best": best, "median_factor": 10**med, "worst_factor": 10**worst,
                         "cases": n, "unpredicted": missing[best]}  # fmt: skip
        claim.evidence = (f"best statistic {best}: median factor {10**med:.3g}, worst "
                          f"{10**worst:.3g} over {n} cases, {missing[best]} outside its range")
    else:
        claim.evidence = "no glass case matched a jitter line"
    detail = [[k[0], fmt(1 / k[1]), k[3], fmt(statistics.fmean(c["l2"])),
               *(fmt(statistics.fmean(c[s])) if c[s] else "—" for s in MATCH_STATISTICS)]
              for k, c in sorted(table.items())]  # fmt: skip
    body = ["Each glass of `dynamics_glass_symmetric` against the jittered lattices of "
            "`dynamics_jitter` (σ/Δx from 0.0001 to 0.5, 3 seeds), matched by one statistic at a "
            "time. How well each statistic predicts the discretisation part of the L2 error "
            "(factor = 10^|Δlog₁₀|):\n\n"
            + md_table(["statistic", "cases predicted", "outside the jitter range",
                        "median factor", "worst factor"], rows_md),
            "The σ/Δx of the jittered lattice each statistic matches a glass to (seed means):\n\n"
            + md_table(["kernel", "h/Δx", "estimator", "glass L2 (discretisation)",
                        *(f"σ/Δx by {s}"
                                                                     for s in MATCH_STATISTICS)],
                       detail)]  # fmt: skip
    series = []
    for kernel in ("cubic", "wendland_c4"):
        for est in ("standard", "corrected"):
            key = next((k for k in lines if k[0] == kernel and k[3] == est
                        and abs(k[1] - 1 / 1.2) < 1e-9), None)  # fmt: skip
            if key is None:
                continue
            line = lines[key]
            label = f"{kernel} {est}"
            series.append({"label": label, "style": "line",
                           "x": [s["zeroth_moment_median"] for _, s, _ in line],
                           "y": [10**e for _, _, e in line]})  # fmt: skip
            points = [r for r in glasses if (r["kernel"], r["dx_over_h"], r["h_over_lambda"],
                                             r["estimator"]) == key]  # fmt: skip
            series.append({"label": f"{label} (glass)", "colour_of": label, "style": "markers",
                           "hollow": True, "legend": False,
                           "x": [r["metrics"]["zeroth_moment_median"] for r in points],
                           "y": [r["metrics"][ERROR] for r in points]})  # fmt: skip
    if series:
        paths = series_figure(series, figs / "dynamics_glass_jitter",
                              "zeroth-moment residual (median)", "L2 discretisation / (A₀|k|)",
                              invert_x=False,
                              title="h/Δx = 1.2, h/λ = 0.1: jitter lines, glasses (open)")
        body.append(figure_link(paths[0], root, "Dynamics: discretisation error against the "
                                "zeroth-moment residual, jittered lattices (lines) and relaxed "
                                "glasses"))
    return Section("Dynamics 2 — glass against jitter: which statistic predicts the error?",
                   list(CAMPAIGNS_GLASS), [claim], body)


# ------------------------------------------------------------------ 3. tension in 3D
def _tension_n(kernel, dx_over_h):
    return max(8, 2 * math.ceil(kernel.kappa / dx_over_h) + 2)


def tension_table(kernels=TENSION_KERNELS, dx_over_h=TENSION_DX_OVER_H, comm=None):
    """Every run of the tension section: ``{(kernel, Δx/h): {...}}`` (see the module notes).

    With ``comm`` the (kernel, Δx/h) runs are shared out over its ranks, the largest boxes
    first, each to the rank with the least work so far (cost ∝ n³), and gathered on rank
    0, which returns the table; the other ranks return None.
    """
    jobs = [(name, dxh, _tension_n(get_kernel(name), dxh)) for name in kernels
            for dxh in dx_over_h]  # fmt: skip
    jobs = [j for j in jobs if j[2] <= TENSION_MAX_N]
    if comm is None or comm.Get_size() == 1:
        return dict(_tension_run(name, dxh, n) for name, dxh, n in jobs)
    load = [0.0] * comm.Get_size()
    mine = []
    for name, dxh, n in sorted(jobs, key=lambda j: -j[2]):
        rank = load.index(min(load))
        load[rank] += n**3
        if rank == comm.Get_rank():
            mine.append(_tension_run(name, dxh, n))
    parts = comm.gather(mine, root=0)
    if comm.Get_rank() != 0:
        return None
    done = dict(item for part in parts for item in part)
    return {(name, dxh): done[(name, dxh)] for name, dxh, _ in jobs}  # the table's order


def _tension_run(name, dxh, n):
    """One (kernel, Δx/h) of :func:`tension_table`: ``((kernel, Δx/h), {...})``."""
    kernel = get_kernel(name)
    seeded = tensile_run_3d(kernel, dxh, TENSION_PRESSURE, n, start="mode")
    noise = tensile_run_3d(kernel, dxh, TENSION_PRESSURE, n, start="noise")
    stressed = tensile_run_3d(kernel, dxh, TENSION_PRESSURE, n, start="noise", **STRESS)
    cost = None
    if seeded.swegle > 0 and not stressed.unstable:
        cost = relaxed_state_errors(kernel, dxh, TENSION_PRESSURE, n, **STRESS)
    return (name, dxh), {
        "n": n, "swegle": seeded.swegle, "rate_theory": seeded.rate_predicted,
        "rate_mode": seeded.rate_measured, "noise_growth": noise.growth,
        "noise_unstable": noise.unstable,
        "rate_theory_stress": linear_growth_rate_3d(kernel, dxh, TENSION_PRESSURE,
                                                    "symmetric", n, **STRESS),
        "stress_growth": stressed.growth, "stress_unstable": stressed.unstable,
        "cost": cost}  # fmt: skip


def study_tension(rows, figs, root, kernels=TENSION_KERNELS,
                  dx_over_h=TENSION_DX_OVER_H, runs=None, seconds=None) -> Section:  # fmt: skip
    """The tension section; ``runs`` (and the ``seconds`` they took) when
    :func:`tension_table` was computed beforehand over the ranks (:func:`run_report`)."""
    t0 = time.perf_counter()
    if runs is None:
        runs = tension_table(kernels, dx_over_h)
    verify = Claim("tension_linear_theory",
                   "A seeded eigenmode of the 3D lattice under tension grows at the "
                   "rate of the 3D lattice linear theory (docs/dynamics.md).",
                   f"|measured/predicted − 1| ≤ {RATE_TOLERANCE:g} for every unstable "
                   "(kernel, Δx/h); this checks the code against its own derivation",
                   kind=VERIFICATION)
    unstable = {k: v for k, v in runs.items() if v["rate_theory"] > 0}
    devs = [abs(v["rate_mode"] / v["rate_theory"] - 1) for v in unstable.values()
            if math.isfinite(v["rate_mode"])]  # fmt: skip
    verify.verdict = verdict(len(devs) == len(unstable) and max(devs) <= RATE_TOLERANCE
                             if unstable else None)  # fmt: skip
    verify.evidence = (f"{len(unstable)} unstable cases, worst deviation {max(devs):.2%}"
                       if devs else "no unstable case")  # fmt: skip
    swegle = Claim("tension_swegle_3d",
                   "Swegle's criterion predicts the tensile instability in 3D: a lattice in "
                   "tension is unstable where W″(Δx) > 0 (Swegle, Hicks & Attaway 1995).",
                   "the noise start grows past 100× exactly in the (kernel, Δx/h) where "
                   "W″(Δx) > 0")
    wrong = [k for k, v in runs.items() if v["noise_unstable"] != (v["swegle"] > 0)]
    swegle.verdict = verdict(not wrong if runs else None)
    swegle.numbers = {"cases": len(runs), "disagree": len(wrong)}
    swegle.evidence = (f"{len(runs)} cases, {len(wrong)} disagree"
                       + (": " + ", ".join(f"{k} h/Δx={1 / d:.3g}" for k, d in wrong)
                          if wrong else ""))  # fmt: skip
    predicted = {k: v for k, v in runs.items() if v["swegle"] > 0}
    remedy = Claim("tension_artificial_stress",
                   "Monaghan's artificial stress removes the tensile instability (Monaghan 2000).",
                   f"with ε = {STRESS['stress_epsilon']:g}, n = {STRESS['stress_exponent']:g}, no "
                   "noise start grows past 100× where the criterion predicts instability")
    still = [k for k, v in predicted.items() if v["stress_unstable"]]
    remedy.verdict = verdict(not still if predicted else None)
    remedy.evidence = (f"{len(predicted)} cases the criterion calls unstable, {len(still)} "
                       "still grow")
    cost = Claim("tension_stress_cost",
                 "Where the remedy works, it keeps the particle set fit for derivatives (its "
                 "cost in accuracy is small).",
                 f"where the stress suppresses the growth, the standard-gradient L2 on the state "
                 f"after 40 h/c of damped dynamics with it is within {COST_FACTOR:g}× of the "
                 "perfect lattice's")
    factors = {k: v["cost"]["relaxed"]["standard"] / v["cost"]["lattice"]["standard"]
               for k, v in predicted.items() if v["cost"]}  # fmt: skip
    cost.verdict = verdict(max(factors.values()) <= COST_FACTOR if factors else None)
    cost.evidence = (f"L2 with stress / lattice L2: {min(factors.values()):.3g} to "
                     f"{max(factors.values()):.3g}× over the {len(factors)} cases it suppresses"
                     if factors else "the stress suppresses no case the criterion calls "
                     "unstable")  # fmt: skip
    table = [[k, fmt(1 / d), v["n"], fmt(v["swegle"]), fmt(v["rate_theory"]), fmt(v["rate_mode"]),
              fmt(v["noise_growth"]), fmt(v["rate_theory_stress"]), fmt(v["stress_growth"]),
              fmt(v["cost"]["lattice"]["standard"]) if v["cost"] else "—",
              fmt(v["cost"]["relaxed"]["standard"]) if v["cost"] else "—",
              fmt(v["cost"]["relaxed"]["corrected"]) if v["cost"] else "—"]
             for (k, d), v in sorted(runs.items())]  # fmt: skip
    skipped = [f"{k} h/Δx={1 / d:.3g}" for k in kernels for d in dx_over_h
               if (k, d) not in runs]  # fmt: skip
    body = [f"An n³ periodic cubic lattice (Δx = m = c = 1) at P₀ = {TENSION_PRESSURE:g} "
            f"(ρ₀ ≈ 1) under the \"+\" form; boxes wider than {TENSION_MAX_N} per side are not "
            f"run ({', '.join(skipped) or 'none'}). Rates in c/Δx; growth is the largest rms "
            "displacement over its start (noise 1e-7 Δx; the run stops at 1e5× or after 14 "
            "e-folds of the predicted rate, or 20 Δx/c where no mode grows). The last three "
            "columns: standard L2 on the perfect "
            "lattice, and standard and corrected L2 after 40 h/c of damped dynamics (τ = 2 h/c) "
            "from noise of 1e-3 Δx with the stress (a plane wave, one wavelength across the "
            "box), where the stress suppresses the growth.\n\n" + md_table(
                ["kernel", "h/Δx", "n", "h⁵W″(Δx)", "rate (theory)", "rate (seeded mode)",
                 "growth (noise)", "rate with stress (theory)", "growth with stress (noise)",
                 "L2 lattice", "L2 after, stress", "corrected L2 after, stress"], table),
            "The linear theory also shows the simple cubic lattice unstable in *compression* "
            "under the \"+\" form (transverse modes, through the W′/r part of the kernel's "
            "Hessian; docs/dynamics.md): for strong stress the repulsion acts like a "
            "pressure and that instability takes over, so the stress slows the tension mode "
            "but does not remove every growing mode (tests/test_dynamics.py)."]
    return Section("Dynamics 3 — tensile instability in 3D and the artificial-stress remedy", [],
                   [verify, swegle, remedy, cost], body,
                   time.perf_counter() - t0 if seconds is None else seconds)


TENSION_QUICK = (("cubic", "wendland_c4"), (0.6, 1.2))


def study_tension_quick(rows, figs, root, runs=None, seconds=None) -> Section:
    """The tension section on two kernels and two Δx/h (``sphstudy report --quick``)."""
    return study_tension(rows, figs, root, *TENSION_QUICK, runs=runs, seconds=seconds)


# ------------------------------------------------------------------ 4. pairing
def study_pairing(rows, figs, root) -> Section:
    glasses = _standard(rows["dynamics_pairing"])
    cells = []
    for r in sorted(glasses, key=lambda r: (r["kernel"], -r["dx_over_h"])):
        kernel = get_kernel(r["kernel"])
        dxh = r["dx_over_h"]
        lobe = pairing(kernel, 3, dxh)
        rho0 = lattice_density(kernel, 3, 1.0, 1.0 / dxh)
        cells.append({"kernel": r["kernel"], "dxh": dxh, "lobe": lobe,
                      "predicted": lobe < -PAIRING_NOISE,
                      "nn_p01": r["metrics"]["nn_distance_p01"],
                      "nn_median": r["metrics"]["nn_distance_median"],
                      "paired": r["metrics"]["nn_distance_p01"] < PAIRED_NN,
                      "settled": r["metrics"].get("relax_settled", 0.0) > 0,
                      "steps": r["metrics"].get("relax_steps", math.nan),
                      "sc_rate": linear_growth_rate_3d(kernel, dxh, rho0, "symmetric", 12)})
    criterion = Claim("pairing_dehnen_aly",
                      "Dehnen & Aly's criterion predicts pairing: a kernel pairs where its "
                      "Fourier transform is negative within the lattice's reach (Dehnen & Aly "
                      "2012).",
                      f"a glass is paired (1st percentile nearest-neighbour distance < "
                      f"{PAIRED_NN:g} Δx) exactly where min Ŵ(s ≤ 2πh/Δx) < −{PAIRING_NOISE:g}")
    wrong = [c for c in cells if c["paired"] != c["predicted"]]
    criterion.verdict = verdict(not wrong if cells else None)
    criterion.numbers = {"cases": len(cells), "disagree": len(wrong)}
    criterion.evidence = (f"{len(cells)} glasses, {len(wrong)} disagree" + (
        ": " + ", ".join(f"{c['kernel']} h/Δx={1 / c['dxh']:.3g}" for c in wrong)
        if wrong else ""))  # fmt: skip
    family = Claim("pairing_glass_wendland",
                   "Wendland kernels are free of the pairing instability at any neighbour number; "
                   "B-splines pair with many neighbours (Dehnen & Aly 2012, §5).",
                   "no Wendland glass is paired, and every B-spline glass at the campaign's "
                   "largest h/Δx is")
    wendland = [c for c in cells if c["kernel"].startswith("wendland")]
    smallest = min((c["dxh"] for c in cells), default=math.nan)
    splines = [c for c in cells if not c["kernel"].startswith("wendland")
               and c["dxh"] == smallest]  # fmt: skip
    family.verdict = verdict((not any(c["paired"] for c in wendland)
                              and all(c["paired"] for c in splines))
                             if wendland and splines else None)  # fmt: skip
    family.evidence = (f"{sum(c['paired'] for c in wendland)}/{len(wendland)} Wendland glasses "
                       f"paired; {sum(c['paired'] for c in splines)}/{len(splines)} B-spline "
                       f"glasses at h/Δx = {1 / smallest:.3g} paired")
    table = [[c["kernel"], fmt(1 / c["dxh"]), fmt(c["lobe"]), "yes" if c["predicted"] else "no",
              fmt(c["nn_median"]), fmt(c["nn_p01"]), "yes" if c["paired"] else "no",
              f"{c['steps']:.0f}" + ("" if c["settled"] else " (not settled)"),
              fmt(c["sc_rate"])] for c in cells]  # fmt: skip
    body = ["Glasses relaxed from a random start by the \"+\" form at P = c²ρ (each kernel its "
            "own), then measured. The last column is the 3D linear theory's fastest growth rate "
            "of the simple cubic lattice at the same pressure (c/Δx): the cubic lattice is not "
            "the equilibrium of a compressed \"+\" form, which is why the glass, not the "
            "lattice, is the test of pairing here.\n\n" + md_table(
                ["kernel", "h/Δx", "min Ŵ (s ≤ 2πh/Δx)", "criterion: pairs", "nn distance "
                 "(median)", "nn distance (1st pct)", "paired", "steps", "sc lattice rate"],
                table)]  # fmt: skip
    return Section("Dynamics 4 — pairing in 3D: Dehnen & Aly's criterion against the dynamics",
                   list(CAMPAIGNS_PAIRING), [criterion, family], body)
