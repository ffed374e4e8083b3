"""The report's stability section (issue 8): where each estimator holds, round-off floors, kernels.

Three parts, each with rules fixed before the numbers were seen:

* **extremes** (``campaigns/stability.toml``, 3D): disorder up to σ/Δx = 1 and h/Δx
  down to 0.5 (supports with a handful of neighbours), every estimator; each
  cell is *holds*, *degraded* or *fails* by the rule in :data:`CELL_RULE`, with
  its fallback count and worst κ₁;
* **round-off floors** (``campaigns/stability_roundoff_float{64,32}.toml``, 1D
  perfect lattice down to h/λ = 1e-4): the residual against the exact lattice
  value, its slope against the round-off model, float32 over float64;
* **kernel stability**: Swegle's and Dehnen & Aly's criteria per kernel and Δx/h
  beside the exact linear theory and the dynamic check of
  :mod:`sphstudy.dynamics.stability`.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from sphstudy.analysis import rules
from sphstudy.analysis.plots import series_figure
from sphstudy.analysis.tables import condition_text
from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.stability import pairing, swegle, tensile_run
from sphstudy.report.claims import VERIFICATION, Claim, Section, figure_link, md_table, verdict

CAMPAIGNS = ("stability", "stability_roundoff_float64", "stability_roundoff_float32")
HOLDS_ERROR = 0.1  # L2 in units of A0|k|: a 10% gradient
FAILS_ERROR = 1.0  # an error as large as the gradient carries no information
HOLDS_ORDER = 0.5  # still converging between the two h/λ levels
CELL_RULE = (f"*holds*: L2 < {HOLDS_ERROR} at the finer h/λ, observed order between the two "
             f"h/λ levels ≥ {HOLDS_ORDER}, no fallback; *fails*: a non-finite value, L2 ≥ "
             f"{FAILS_ERROR}, or an error that grows as h falls (order < 0); *degraded*: "
             "anything between. Means over the seeds, fallback cases included (their "
             "fallback particles carry the uncorrected estimate)")  # fmt: skip
ROUNDOFF_MODEL = {"standard": -2.0, "difference": -1.0, "corrected": -1.0}
SLOPE_TOLERANCE = 0.4
RATIO_TOLERANCE = 3.0
# the model's ε L/h term dominates the O(ε) noise of evaluating sin, cos and the
# exact lattice sums only once L/h is large; slopes and ratios are read from here on
MODEL_RANGE_H = 0.01
KERNELS = ("cubic", "quintic", "wendland_c2", "wendland_c4", "poly5", "gaussian")
DX_OVER_H = (0.4, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2)
TENSION, COMPRESSION = -0.1, 0.5  # P0 in units of rho0 c^2
DURATION = 20.0  # Δx/c
RATE_TOLERANCE = 0.08


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else math.nan


def _cell(rows_fine, rows_coarse, x_fine, x_coarse):
    """Classify one (kernel, estimator, Δx/h, σ/Δx) cell from its seeds at two h/λ."""
    fine = _mean([r["metrics"]["l2"] for r in rows_fine])
    coarse = _mean([r["metrics"]["l2"] for r in rows_coarse])
    order = math.log(coarse / fine) / math.log(x_coarse / x_fine) if fine > 0 and coarse > 0 \
        else math.nan  # fmt: skip
    fallbacks = sum(int(r["metrics"].get("fallbacks", 0)) for r in rows_fine + rows_coarse)
    particles = sum(int(r["n_particles"]) for r in rows_fine + rows_coarse)
    conds = [float(r["metrics"]["cond_max"]) for r in rows_fine + rows_coarse
             if "cond_max" in r["metrics"]]  # fmt: skip
    nonfinite = any(r["status"] == "non-finite" for r in rows_fine + rows_coarse)
    if nonfinite or not math.isfinite(fine) or fine >= FAILS_ERROR or order < 0:
        verdict = "fails"
    elif fine < HOLDS_ERROR and order >= HOLDS_ORDER and not fallbacks:
        verdict = "holds"
    else:
        verdict = "degraded"
    return {"l2": fine, "order": order, "fallbacks": fallbacks, "particles": particles,
            "cond_max": max(conds, default=None, key=lambda v: math.inf if math.isnan(v) else v),
            "verdict": verdict}  # fmt: skip


def extremes_map(rows) -> dict:
    """``{(kernel, estimator, dx_over_h, sigma_over_dx): cell}`` from the stability campaign."""
    levels = sorted({r["h_over_lambda"] for r in rows}, reverse=True)
    coarse_x, fine_x = levels[0], levels[-1]
    groups = {}
    for r in rows:
        key = (r["kernel"], r["estimator"], r["dx_over_h"], r["sigma_over_dx"])
        groups.setdefault(key, {}).setdefault(r["h_over_lambda"], []).append(r)
    out = {}
    for key, by_level in groups.items():
        if coarse_x in by_level and fine_x in by_level:
            x_f = _mean([r["realised"]["h_over_lambda"] for r in by_level[fine_x]])
            x_c = _mean([r["realised"]["h_over_lambda"] for r in by_level[coarse_x]])
            out[key] = _cell(by_level[fine_x], by_level[coarse_x], x_f, x_c)
    return out


def _extremes_tables(cells):
    mark = {"holds": "✓", "degraded": "~", "fails": "✗"}
    kernels = sorted({k[0] for k in cells})
    estimators = [e for e in ("standard", "difference", "shepard", "corrected", "rk1")
                  if any(k[1] == e for k in cells)]  # fmt: skip
    blocks = []
    for kernel in kernels:
        rows = []
        for dxh in sorted({k[2] for k in cells if k[0] == kernel}):
            for sigma in sorted({k[3] for k in cells if k[0] == kernel}):
                row = [f"{1 / dxh:.2g}", f"{sigma:g}"]
                for est in estimators:
                    c = cells.get((kernel, est, dxh, sigma))
                    if c is None:
                        row.append("")
                        continue
                    extra = ""
                    if c["cond_max"] is not None:
                        extra = f", κ₁ ≤ {condition_text(c['cond_max'])}"
                        if c["fallbacks"]:
                            extra += f", {c['fallbacks']} fb"
                    row.append(f"{mark[c['verdict']]} {c['l2']:.1e} (p {c['order']:.2f}{extra})")
                rows.append(row)
        blocks.append(f"**{kernel}** — L2 at the finer h/λ (observed order p; κ₁ the worst "
                      "condition number; fb = particles that fell back, over both levels and "
                      "all seeds):\n\n" + md_table(["h/Δx", "σ/Δx", *estimators], rows))
    return blocks


def _regions(cells):
    """Per (estimator, kernel): the (h/Δx, σ/Δx) cells where it holds, and where it fails."""
    out = {}
    for est, kernel in sorted({(k[1], k[0]) for k in cells}):
        mine = {k: c for k, c in cells.items() if k[1] == est and k[0] == kernel}
        out[(est, kernel)] = {v: sorted((round(1 / k[2], 3), k[3]) for k, c in mine.items()
                                        if c["verdict"] == v)
                              for v in ("holds", "degraded", "fails")}  # fmt: skip
    return out


# ------------------------------------------------------------------ round-off
def roundoff_floors(rows_by_precision) -> dict:
    """``{(precision, estimator): {"x": h/λ, "residual": ..., "l2": ..., "slope": ...}}``."""
    out = {}
    for precision, rows in rows_by_precision.items():
        for est in sorted({r["estimator"] for r in rows}):
            mine = sorted((r for r in rows if r["estimator"] == est),
                          key=lambda r: -r["realised"]["h_over_lambda"])  # fmt: skip
            x = np.array([r["realised"]["h_over_lambda"] for r in mine])
            res = np.array([r["metrics"]["lattice_residual"] for r in mine])
            l2 = np.array([r["metrics"]["l2"] for r in mine])
            fit = x <= MODEL_RANGE_H * (1 + 1e-9)
            order = rules.fit_order([SimpleNamespace(x=float(a), mean=float(b), seed_values=[])
                                     for a, b in zip(x[fit], res[fit], strict=True)])
            slope = order.value if order else math.nan
            out[(precision, est)] = {"x": x, "residual": res, "l2": l2, "slope": slope, "fit": fit,
                                     "order": order,
                                     "best_h_over_lambda": float(x[int(np.argmin(l2))]),
                                     "best_l2": float(l2.min())}  # fmt: skip
    return out


# ------------------------------------------------------------------ kernels
def kernel_table(kernels=KERNELS, dx_over_h=DX_OVER_H):
    """Criteria, linear theory and the dynamic check per kernel and Δx/h (a few seconds)."""
    rows = []
    for name in kernels:
        kernel = get_kernel(name)
        for dxh in dx_over_h:
            row = {"kernel": name, "dx_over_h": dxh, "swegle": swegle(kernel, dxh),
                   "pairing_1d": pairing(kernel, 1, dxh), "pairing_3d": pairing(kernel, 3, dxh)}
            for label, p in (("tension", TENSION), ("compression", COMPRESSION)):
                for form in ("symmetric", "standard"):
                    run = tensile_run(kernel, dxh, p, form, duration=DURATION)
                    row[f"{label}_{form}"] = run
            rows.append(row)
    return rows


def _kernel_md(rows):
    def dyn(run):
        return (f"{'**U**' if run.unstable else 's'} ×{run.growth:.0e} "
                f"(γ {run.rate_predicted:.2f})")

    table = [[r["kernel"], f"{r['dx_over_h']:g}", f"{r['swegle']:+.2f}",
              f"{r['pairing_1d']:+.0e}", f"{r['pairing_3d']:+.0e}",
              dyn(r["tension_symmetric"]), dyn(r["tension_standard"]),
              dyn(r["compression_symmetric"]), dyn(r["compression_standard"])]
             for r in rows]  # fmt: skip
    return md_table(["kernel", "Δx/h", "h³W''(Δx)", "min ŵ₁", "min ŵ₃",
                     f"tension P₀ = {TENSION} sym", "tension std",
                     f"compression P₀ = +{COMPRESSION} sym", "compression std"], table)


# ------------------------------------------------------------------ the section
def study_stability(rows, figs, root, ktable=None):
    """The report's stability section: extremes, round-off floors and kernel stability.

    Parameters
    ----------
    rows : dict
        The rows of each campaign of :data:`CAMPAIGNS`, by campaign name.
    figs : Path
        Where the round-off figure is written.
    root : Path
        The report's folder, which the figure link is relative to.
    ktable : list of dict, optional
        The kernel table (:func:`kernel_table`); computed when None (a few seconds).

    Returns
    -------
    sphstudy.report.claims.Section
        The seven claims and verifications, and the Markdown body: the extremes tables
        and regions, the round-off table and figure, and the kernel table.
    """
    body = _extremes_blocks(extremes_map(rows["stability"]))
    every_case = [r for name in CAMPAIGNS for r in rows[name]]
    claims = [_fallback_claim(every_case), _nonfinite_claim(every_case)]

    floors = roundoff_floors({"float64": rows["stability_roundoff_float64"],
                              "float32": rows["stability_roundoff_float32"]})
    claims += [_roundoff_model_claim(floors), _float32_floor_claim(floors)]
    body += [_roundoff_block(floors), _roundoff_figure(floors, figs, root)]

    ktable = kernel_table() if ktable is None else ktable  # a test may pass its own
    claims += [_dynamic_rate_claim(ktable), _swegle_claim(ktable), _pairing_claim(ktable)]
    body.append(_kernel_block(ktable))
    return Section("Stability — where the estimators and kernels break", list(CAMPAIGNS),
                   claims, body)


def _extremes_blocks(cells) -> list:
    """The extremes part of the body: its rule, one table per kernel, and the regions."""
    blocks = ["### Extremes: disorder up to σ/Δx = 1, h/Δx from 2 down to 0.5 (3D)\n\n"
              f"Rule: {CELL_RULE}. ✓ holds, ~ degraded, ✗ fails."]  # fmt: skip
    blocks += _extremes_tables(cells)
    summary = [[est, kernel, ", ".join(f"({a:g}, {b:g})" for a, b in reg["holds"]) or "nowhere",
                ", ".join(f"({a:g}, {b:g})" for a, b in reg["fails"]) or "nowhere"]
               for (est, kernel), reg in _regions(cells).items()]  # fmt: skip
    blocks.append("Regions as (h/Δx, σ/Δx) cells; the cells in neither list are degraded:\n\n"
                  + md_table(["estimator", "kernel", "holds at", "fails at"], summary))
    return blocks


def _fallback_claim(rows) -> Claim:
    """Every corrected case's fallback count is its count of ill-conditioned particles."""
    claim = Claim("fallback_rule",
                  "Corrections fall back exactly where the documented rule says: a particle "
                  "whose correction matrix has κ₁ above ε^(-1/2) of the working precision.",
                  "in every `corrected` and `rk1` case, the fallback count equals the number "
                  "of particles with recorded κ₁ > ε^(-1/2) (and at least one case falls "
                  "back). Both counts come from the same pass, so this checks the bookkeeping "
                  "of a whole campaign; the independent check, against numpy's κ₁ of "
                  "reference matrices, is tests/test_conditioning.py", kind=VERIFICATION)
    checked = [r for r in rows if "ill_conditioned" in r["metrics"]]
    mismatched = [r["name"] for r in checked
                  if int(r["metrics"]["fallbacks"]) != int(r["metrics"]["ill_conditioned"])]
    total_fb = sum(int(r["metrics"]["fallbacks"]) for r in checked)
    claim.verdict = verdict(not mismatched and total_fb > 0 if checked else None)
    claim.numbers = {"cases": len(checked), "fallbacks": total_fb, "mismatches": len(mismatched)}
    claim.evidence = (f"{len(checked)} cases checked, {total_fb} fallback particles in all, "
                      f"{len(mismatched)} mismatches" + (f" ({', '.join(mismatched[:3])})"
                                                         if mismatched else ""))  # fmt: skip
    return claim


def _nonfinite_claim(rows) -> Claim:
    """Every case with a non-finite L2 or L∞ carries the status ``non-finite``."""
    claim = Claim("nonfinite_flagged",
                  "No non-finite value reaches a table unflagged.",
                  "every case whose L2 or L∞ is not finite has status `non-finite` with a "
                  "reason; untested where no case of these campaigns produced a non-finite "
                  "value (the flagging itself is exercised by tests/test_conditioning.py)",
                  kind=VERIFICATION)
    bad = [r["name"] for r in rows
           if not (math.isfinite(r["metrics"]["l2"]) and math.isfinite(r["metrics"]["linf"]))
           and r["status"] != "non-finite"]  # fmt: skip
    n_nonfinite = sum(r["status"] == "non-finite" for r in rows)
    claim.verdict = verdict(not bad if n_nonfinite or bad else None)
    claim.numbers = {"nonfinite": n_nonfinite, "unflagged": len(bad)}
    claim.evidence = (f"{n_nonfinite} non-finite cases, {len(bad)} unflagged" if n_nonfinite
                      or bad else "no case produced a non-finite value, so the check saw no "
                      "instance")  # fmt: skip
    return claim


# ------------------------------------------------------------------ the section: round-off
def _roundoff_model_claim(floors) -> Claim:
    """Each floor's slope against h/λ is the round-off model's, in both precisions."""
    claim = Claim("roundoff_model",
                  "The round-off floors follow the model: the standard form's cancellation "
                  "makes its floor rise as (h/λ)^-2, the difference and corrected forms' as "
                  "(h/λ)^-1.",
                  f"least-squares slope of the lattice residual against h/λ, its 95% interval "
                  f"within ±{SLOPE_TOLERANCE} of the model's, in both precisions, over h/λ ≤ "
                  f"{MODEL_RANGE_H:g} (coarser, "
                  "float64's residual is the ~1e-15 noise of evaluating the sines and the "
                  "exact lattice sums, not the ε L/h of the model)")  # fmt: skip
    claim.verdict = rules.combine(rules.band(v["order"], ROUNDOFF_MODEL[k[1]], SLOPE_TOLERANCE)
                                  for k, v in floors.items())  # fmt: skip
    claim.evidence = ", ".join(f"{e} {p} {v['order'] or '—'}" for (p, e), v in
                               sorted(floors.items()))  # fmt: skip
    claim.numbers = {f"{p}_{e}": {"model": ROUNDOFF_MODEL[e], "value": v["slope"],
                                  "lo": v["order"].lo if v["order"] else None,
                                  "hi": v["order"].hi if v["order"] else None}
                     for (p, e), v in floors.items()}  # fmt: skip
    return claim


def _float32_floor_claim(floors) -> Claim:
    """float32's floor over float64's is the ratio of their machine epsilons."""
    claim = Claim("float32_floor",
                  "float32's round-off floor lies above float64's by the ratio of their "
                  "machine epsilons, 2^29 ≈ 5.4e8.",
                  f"residual(float32)/residual(float64) within a factor {RATIO_TOLERANCE:g} of "
                  f"2^29 at every h/λ ≤ {MODEL_RANGE_H:g}, for the difference and corrected "
                  "forms")
    eps_ratio = np.finfo(np.float32).eps / np.finfo(np.float64).eps
    ratios = {e: (floors[("float32", e)]["residual"] / floors[("float64", e)]["residual"])[
                  floors[("float64", e)]["fit"]]
              for e in ("difference", "corrected")
              if ("float32", e) in floors and ("float64", e) in floors}  # fmt: skip
    claim.verdict = verdict(all(np.all(np.abs(np.log(r / eps_ratio)) <= math.log(RATIO_TOLERANCE))
                                for r in ratios.values()) if ratios else None)  # fmt: skip
    claim.numbers = {e: [float(v) for v in r / eps_ratio] for e, r in ratios.items()}
    claim.evidence = "; ".join(f"{e}: ratio / 2^29 from {np.min(r / eps_ratio):.2f} to "
                               f"{np.max(r / eps_ratio):.2f}" for e, r in ratios.items())
    return claim


def _roundoff_block(floors) -> str:
    """The round-off part of the body: the model, and each floor against h/λ."""
    floor_rows = []
    for (p, e), f in sorted(floors.items()):
        floor_rows.append([p, e] + [f"{v:.1e}" for v in f["residual"]]
                          + [f"{f['slope']:.2f} ({ROUNDOFF_MODEL[e]:g})",
                             f"{f['best_l2']:.1e} at {f['best_h_over_lambda']:.2g}"])
    # every floor has the same h/λ levels: any one heads the columns
    some = next(iter(floors.values()))
    return ("### Round-off floors (1D perfect lattice, cubic, Δx/h = 0.5, one wavelength)\n\n"
            "Lattice residual = L2 of (estimate − its exact lattice value), round-off "
            "alone. Model: rounded positions carry ε·L in each separation (L the box), a "
            "relative ε L/h in each ∇W; the difference form sums terms the size of its "
            "result (floor ~ε L/h ∝ (h/λ)^-1), the standard form terms 1/(kh) larger that "
            "cancel (~ε (L/h)/(kh) ∝ (h/λ)^-2). The last column is where the *total* error "
            "stops falling — below that h/λ the estimate gets worse with resolution.\n\n"
            + md_table(["precision", "estimator"] + [f"h/λ = {x:.2g}" for x in some["x"]]
                       + ["slope (model)", "smallest L2 at h/λ"], floor_rows))


def _roundoff_figure(floors, figs, root) -> str:
    """Draw the floors (float32 hollow) as ``stability_roundoff``; return the figure link."""
    series = [{"label": f"{e}, {p}", "x": f["x"].tolist(), "y": f["residual"].tolist(),
               "hollow": p == "float32"} for (p, e), f in sorted(floors.items())]
    paths = series_figure(series, figs / "stability_roundoff", r"$h/\lambda$",
                          "residual against the exact lattice value")
    return figure_link(paths[0], root, "Round-off floors: residual against the exact lattice "
                       "value, float64 and float32")


# ------------------------------------------------------------------ the section: kernels
def _runs(ktable) -> list:
    """Every dynamic run of the kernel table, tension and compression, both forms."""
    return [r[k] for r in ktable for k in r if k.startswith(("tension", "compression"))]


def _dynamic_rate_claim(ktable) -> Claim:
    """The dynamic check's measured growth rates are the linear theory's."""
    claim = Claim("dynamic_rate",
                  "The dynamic check's disorder grows at the rate the linear theory of the "
                  "lattice predicts.",
                  f"for every unstable run with a measured rate, |measured − predicted| ≤ "
                  f"{RATE_TOLERANCE:.0%} of predicted, for every kernel that vanishes smoothly "
                  "at its support (not the truncated Gaussian: its jump at r = κh puts a delta "
                  "function in the force, which the linear theory through W'' leaves out, and "
                  "at Δx/h = 0.5, 0.6, 1 a neighbour sits exactly on the jump)",
                  kind=VERIFICATION)
    runs = _runs(ktable)
    rated = [r for r in runs if r.unstable and math.isfinite(r.rate_measured)
             and not r.kernel.startswith("gaussian")]  # fmt: skip
    worst = max((abs(r.rate_measured / r.rate_predicted - 1) for r in rated), default=math.nan)
    claim.verdict = verdict(worst <= RATE_TOLERANCE if rated else None)
    claim.numbers = {"runs": len(rated), "largest_relative_deviation": worst}
    gauss = [r for r in runs if r.unstable and math.isfinite(r.rate_measured)
             and r.kernel.startswith("gaussian")]  # fmt: skip
    claim.evidence = (f"{len(rated)} unstable runs; largest relative deviation {worst:.1%} "
                      "(truncated Gaussian, outside the rule: " + ", ".join(
                          f"{r.dx_over_h:g} {r.form} measured {r.rate_measured:.2f} vs "
                          f"{r.rate_predicted:.2f}" for r in gauss) + ")")  # fmt: skip
    return claim


def _swegle_claim(ktable) -> Claim:
    """The cubic lattice in tension is unstable exactly where W''(Δx) > 0."""
    claim = Claim("swegle_cubic",
                  "Swegle's criterion: a lattice in tension is unstable where W''(Δx) > 0 (the "
                  "nearest neighbour beyond the inflection point), stable where W''(Δx) < 0.",
                  f"cubic spline, symmetric form, P₀ = {TENSION} ρ₀c² (Δx = m = c = 1, ρ₀ ≈ 1), "
                  f"{DURATION:g} Δx/c: the "
                  "dynamic check is unstable exactly where h³W''(Δx) > 0, at every Δx/h with "
                  "|h³W''(Δx)| ≥ 0.15 (closer to the inflection point the zig-zag mode grows "
                  "too slowly to tell in the window)")
    cubic = [r for r in ktable if r["kernel"] == "cubic" and abs(r["swegle"]) >= 0.15]
    agree = [r["tension_symmetric"].unstable == (r["swegle"] > 0) for r in cubic]
    claim.verdict = verdict(all(agree) if cubic else None)
    claim.evidence = f"{sum(agree)} of {len(agree)} Δx/h agree"
    return claim


def _pairing_claim(ktable) -> Claim:
    """Under compression Wendland lattices do not pair, a negative-transform kernel's can."""
    claim = Claim("pairing_wendland",
                  "Dehnen & Aly: kernels with a non-negative Fourier transform (Wendland) do "
                  "not pair under compression; a kernel whose transform goes negative can.",
                  f"under compression (P₀ = +{COMPRESSION} ρ₀c²), no Wendland run is unstable, "
                  "and at least one run of a kernel with min ŵ₁ < 0 over the lattice's "
                  "wavenumbers is")
    wend = [r for r in ktable if r["kernel"].startswith("wendland")]
    negative = [r for r in ktable if r["pairing_1d"] < 0]
    claim.verdict = verdict(not any(r["compression_symmetric"].unstable
                                    or r["compression_standard"].unstable for r in wend)
                            and any(r["compression_symmetric"].unstable for r in negative))
    claim.evidence = (f"Wendland compression runs unstable: "
                      f"{sum(r['compression_symmetric'].unstable for r in wend)}; "
                      "negative-transform kernels unstable in compression at " + ", ".join(
                          f"{r['kernel']} {r['dx_over_h']:g}" for r in negative
                          if r["compression_symmetric"].unstable))  # fmt: skip
    return claim


def _kernel_block(ktable) -> str:
    """The kernel part of the body: what each column means, and the kernel table."""
    return ("### Kernel stability: criteria, linear theory and the dynamic check (1D)\n\n"
            "h³W''(Δx): Swegle's criterion (> 0 unstable in tension, < 0 in compression). "
            "min ŵ_d: the smallest Fourier transform over 0 ≤ kh ≤ 2πh/Δx, Dehnen & Aly's "
            "pairing criterion read per Δx/h (negative: prone to pairing; a simplification "
            "of their analysis). Dynamic check: 64 particles perturbed by 1e-6 Δx, "
            f"P = P₀ + c²(ρ − ρ₀), {DURATION:g} Δx/c; **U** unstable (disorder grew > 100×), s "
            "stable; ×growth; γ the fastest linear growth rate of the box (c/Δx; 0: "
            "linearly stable). The linear theory (`sphstudy.dynamics.stability.dispersion`) is "
            "exact for this system; the two criteria are its nearest-neighbour and "
            "continuum readings.\n\n" + _kernel_md(ktable))
