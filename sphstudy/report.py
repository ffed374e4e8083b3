"""The seed's claims, measured: run the shipped study campaigns and write ``REPORT.md``.

Each study of issue 6 is a campaign (or a few) in ``campaigns/seed*.toml``.
:func:`run_report` runs them (resuming, like ``sphstudy run``), reduces the
results and, for every claim of the slides (Quinlan, Basa & Lastiwka, IJNME 66,
2006, and the talk built on it), writes the claim in plain words, the table or
figure that tests it and a verdict computed from the numbers by a rule stated
beside it.  The rules were fixed before the results were seen; where a result
disagrees with the slides the verdict says so.

``quick`` runs reduced grids (fewer seeds, levels and kernels; the overrides
are in :data:`QUICK`) so the whole report takes a few minutes; the full report
is what ``report/REPORT.md`` holds.

Shared definitions used by the rules (fixed from first principles, stated in the report):

* **smoothing-limited levels** of a perfect-lattice line: h/λ ≤ 0.1 (requested; kh ≤
  0.63, the asymptotic range) and smoothing part ≥ 10 × discretisation part.  On a
  lattice both parts share the phase of cos(k·x_a) and add linearly, so a part
  1/10 the size can bias a local order by up to 2/(1 − 1/10) − 2 ≈ 0.2;
* on disordered particles the discretisation part is incoherent with the smoothing
  part and they add in quadrature, so there a factor 3 suffices (bias ≤ 0.1) and no
  h/λ cap is applied (a large kh only lowers the smoothing order);
* **discretisation-limited levels**: discretisation part ≥ 3 × smoothing part
  (10 × on a lattice);
* **finest-half order**: the least-squares order over the finer half of a line's
  levels (negative: the error grows as h falls);
* **round-off floor** of a discretisation error: values below 1e-11 are not fitted.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .claims import Claim, Section
from .claims import figure_link as _fig
from .claims import fmt as _fmt
from .claims import md_table as _md_table
from .claims import verdict as _verdict
from .kernels import get_kernel
from .reduce import least_squares_order, load_rows, reduce
from .report_dynamics import (
    CAMPAIGNS_GLASS,
    CAMPAIGNS_ORDER,
    CAMPAIGNS_PAIRING,
    study_glass_vs_jitter,
    study_order,
    study_pairing,
    study_tension,
    study_tension_quick,
)
from .report_scenes import CAMPAIGNS as CAMPAIGNS_SCENES
from .report_scenes import study_scenes
from .report_stability import CAMPAIGNS as CAMPAIGNS_STABILITY
from .report_stability import study_stability
from .report_variable_h import CAMPAIGNS as CAMPAIGNS_VARIABLE_H
from .report_variable_h import study_variable_h
from .resources import shipped_dir

__all__ = ["run_report", "STUDIES", "QUICK", "campaign_text"]

CAMPAIGNS = shipped_dir("campaigns")  # the study specs: package data (sphstudy.resources)
FLOOR = 1e-11
SMOOTHING_LIMIT_H = 0.1
LATTICE_DOMINANCE = 10.0  # coherent parts add linearly
DISORDER_DOMINANCE = 3.0  # incoherent parts add in quadrature
THEORY_TOLERANCE = 1e-10  # in units of A0|k|, the norm's own scale

# Quick variants: grid axes replaced before parsing (the full grids are the files).
QUICK = {
    "seed1_dx_1d": {"kernel": ["cubic", "poly5", "wendland_c4"]},
    "seed1_dx_3d": {"kernel": ["cubic", "wendland_c4"],
                    "dx_over_h": [0.528, 0.5714285714285714, 0.613, 0.694, 0.8, 0.827, 0.913,
                                  1.05]},
    "seed2_h_1d": {"h_over_lambda": [0.2, 0.1, 0.05, 0.025, 0.005, 0.0012, 0.0005, 0.0003]},
    "seed3_disorder_1d": {"seed": [0, 1, 2, 3],
                          "h_over_lambda": [0.2, 0.1, 0.05, 0.025, 0.012, 0.006, 0.003]},
    "seed3_disorder_3d": {"seed": [0, 1], "h_over_lambda": [0.2, 0.14, 0.1, 0.07, 0.05]},
    "seed4_maps_3d": {"dx_over_h": [0.5, 0.7, 1.0], "h_over_lambda": [0.2, 0.1, 0.07]},
    "seed5_coupled_fixed": {"seed": [0, 1, 2, 3]},
    "seed5_coupled_p010": {"seed": [0, 1, 2, 3]},
    "seed5_coupled_p100": {"seed": [0, 1, 2, 3]},
    "seed6_laplacian_3d": {"seed": [0, 1], "h_over_lambda": [0.2, 0.1, 0.07, 0.05]},
    "seed7_conservation_3d": {"h_over_lambda": [0.2, 0.1, 0.07, 0.05]},
    "scenes": {"kernel": ["cubic"], "h_over_lambda": [0.2, 0.14, 0.1, 0.07]},
    "variable_h": {"kernel": ["cubic"], "h_over_lambda": [0.1, 0.07, 0.05]},
    "stability": {"kernel": ["cubic"], "dx_over_h": [0.5, 1.0, 1.667, 2.0],
                  "sigma_over_dx": [0.0, 0.3, 1.0], "seed": [0]},
    # one glass per form, and a pair of glasses at h/Δx = 1.5 (cubic pairs there already)
    "dynamics_glass_symmetric": {"kernel": ["cubic"], "dx_over_h": [0.8333333333333334],
                                 "seed": [0]},
    "dynamics_glass_difference": {"kernel": ["cubic"], "dx_over_h": [0.8333333333333334],
                                  "seed": [0]},
    "dynamics_jitter": {"kernel": ["cubic"], "dx_over_h": [0.8333333333333334],
                        "sigma_over_dx": [0.0, 0.0001, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3]},
    "dynamics_pairing": {"kernel": ["cubic", "wendland_c4"], "dx_over_h": [0.6666666666666666]},
}  # fmt: skip


def campaign_text(name: str, quick: bool) -> str:
    """The TOML of a study campaign, with the quick overrides applied to its [grid]."""
    text = (CAMPAIGNS / f"{name}.toml").read_text()
    if not quick:
        return text
    for axis, values in QUICK.get(name, {}).items():
        pattern = re.compile(rf"^{axis} = \[.*\]$", re.M)
        if not pattern.search(text):
            raise ValueError(f"quick override {name}.{axis}: no single-line '{axis} = [...]'")
        text = pattern.sub(f"{axis} = {json.dumps(values)}", text, count=1)
    return text.replace(f'name = "{name}"', f'name = "{name}_quick"', 1)


def _line_levels(line):
    return [lv for lv in line.levels if math.isfinite(lv.mean) and lv.mean > 0]


def _finest_half(line):
    levels = _line_levels(line)
    half = levels[len(levels) // 2:] if len(levels) >= 4 else levels[-2:]
    return least_squares_order([lv.x for lv in half], [lv.mean for lv in half])


def _smoothing_limited(line, dominance, cap=None):
    levels = [lv for lv in _line_levels(line) if (cap is None or lv.x_requested <= cap)
              and lv.smoothing >= dominance * lv.discretisation]  # fmt: skip
    return least_squares_order([lv.x for lv in levels], [lv.mean for lv in levels])


def _discretisation_limited(line, dominance):
    levels = [lv for lv in _line_levels(line) if lv.discretisation >= dominance * lv.smoothing]
    return least_squares_order([lv.x for lv in levels], [lv.mean for lv in levels]), levels


def _lines(red):
    for block in red.blocks:
        for line in block.lines:
            yield block.key | line.series, line


def _find(red, **keys):
    for label, line in _lines(red):
        if all(label.get(k) == v for k, v in keys.items()):
            return line
    return None


# ------------------------------------------------------------------ studies
def _theory_claim(all_rows) -> Claim:
    claim = Claim("lattice_matches_theory",
                  "On a perfect lattice the computed SPH gradient equals the analysis (the "
                  "exact lattice / Poisson sum) — analysis and computation are the same curve.",
                  f"max over every perfect-lattice case of every seed study of |computed L2 − "
                  f"predicted L2| ≤ {THEORY_TOLERANCE:g} (the norm is already relative to "
                  f"A₀|k|; the stability section's round-off campaigns go past this on "
                  f"purpose and are judged there)")  # fmt: skip
    worst, worst_rel, count = 0.0, 0.0, 0
    for name, rows in all_rows.items():
        if not name.startswith("seed"):
            continue
        perfect = [r for r in rows if r["sigma_over_dx"] == 0]
        if not perfect:
            continue
        axis = "dx_over_h" if len({r["dx_over_h"] for r in perfect}) > 1 else "h_over_lambda"
        red = reduce(perfect, along=axis, by=["kernel", "estimator", "dx_over_h"]
                     if axis == "h_over_lambda" else ["kernel", "estimator"])  # fmt: skip
        for _, line in _lines(red):
            for lv in line.levels:
                if math.isfinite(lv.theory) and lv.theory > 0:
                    worst = max(worst, abs(lv.theory_diff))
                    worst_rel = max(worst_rel, abs(lv.theory_diff) / lv.theory)
                    count += 1
    claim.numbers = {"max_difference": worst, "max_relative_difference": worst_rel,
                     "levels_compared": count}  # fmt: skip
    claim.verdict = _verdict(worst <= THEORY_TOLERANCE if count else None)
    claim.evidence = (f"{count} perfect-lattice levels compared; largest difference "
                      f"{worst:.1e} (largest relative to the error itself {worst_rel:.1e}, "
                      f"reached where the error is near round-off)")  # fmt: skip
    return claim


def _slope_table(rows, dim):
    """Per kernel: β, slope over generic Δx/h and along Δx/h = 2κ/(2n+1), with fits."""
    red = reduce(rows, along="dx_over_h", by=["kernel"], metric="l2_discretisation")
    table = {}
    for label, line in _lines(red):
        kernel = get_kernel(label["kernel"])
        generic, aligned = [], []
        for lv in _line_levels(line):
            m = 2 * kernel.kappa / lv.x
            near = abs(m - round(m)) < 1e-6
            if near and round(m) % 2 == 1:
                aligned.append(lv)
            elif abs(m - round(m)) > 0.1:
                generic.append(lv)
        fits = {}
        for name, lvs in (("generic", generic), ("aligned", aligned)):
            above = [lv for lv in lvs if lv.mean > FLOOR]
            fits[name] = least_squares_order([lv.x for lv in above], [lv.mean for lv in above])
        table[label["kernel"]] = {"beta": kernel.beta, "kappa": kernel.kappa, "fits": fits,
                                  "generic": generic, "aligned": aligned}  # fmt: skip
    return table


def _beta_order_violations(table, which):
    """Pairs of kernels whose slopes are not ordered like their β; None if nothing to compare."""
    ranked = [(v["beta"], k, v["fits"][which].order) for k, v in table.items()
              if k != "gaussian" and math.isfinite(v["fits"][which].order)]  # fmt: skip
    pairs = [(a, b) for a in ranked for b in ranked if a[0] < b[0]]
    if not pairs:
        return None
    return [f"{a[1]} (β={a[0]}) {a[2]:.2f} ≥ {b[1]} (β={b[0]}) {b[2]:.2f}"
            for a, b in pairs if a[2] >= b[2]]


def _study_uniform_dx(rows, figs, root):
    body, claims = [], []
    tables = {}
    for name, dim in (("seed1_dx_1d", 1), ("seed1_dx_3d", 3)):
        if name not in rows:
            continue
        table = _slope_table(rows[name], dim)
        tables[dim] = table
        body.append(f"**{dim}D** (h/λ = {rows[name][0]['h_over_lambda']:g}, perfect lattice, "
                    f"`standard`): least-squares slope of the discretisation L2 error against "
                    f"Δx/h, over generic Δx/h and along Δx/h = 2κ/(2n+1) (support ending midway "
                    f"between particles), values above {FLOOR:g} only.")  # fmt: skip
        body.append(_md_table(
            ["kernel", "β", "generic slope", "points", "aligned slope", "points", "β + 1",
             "β + 2"],
            [[k, v["beta"], _fmt(v["fits"]["generic"].order), v["fits"]["generic"].levels,
              _fmt(v["fits"]["aligned"].order), v["fits"]["aligned"].levels, v["beta"] + 1,
              v["beta"] + 2] for k, v in sorted(table.items(), key=lambda kv: kv[1]["beta"])]))
        series = []
        for k, v in sorted(table.items(), key=lambda kv: kv[1]["beta"]):
            label = f"{k} (β={v['beta']})"
            allv = sorted(v["generic"] + v["aligned"], key=lambda lv: lv.x)
            series.append({"label": label, "x": [lv.x for lv in allv],
                           "y": [lv.theory for lv in allv], "style": "line"})
            series.append({"label": f"{k} generic", "colour_of": label, "legend": False,
                           "x": [lv.x for lv in v["generic"]],
                           "y": [lv.mean for lv in v["generic"]], "style": "markers"})
            series.append({"label": f"{k} aligned", "colour_of": label, "legend": False,
                           "hollow": True, "x": [lv.x for lv in v["aligned"]],
                           "y": [lv.mean for lv in v["aligned"]], "style": "markers"})
        from .plots import series_figure

        paths = series_figure(series, figs / f"s1_discretisation_dx_{dim}d", r"$\Delta x/h$",
                              "discretisation $L_2$ error",
                              title=f"{dim}D: lines theory, filled generic, open aligned")
        body.append(_fig(paths[0], root, f"Study 1, {dim}D: discretisation error against Δx/h "
                         "(lines: analysis; filled markers: computed at generic Δx/h; open: "
                         "computed along Δx/h = 2κ/(2n+1))"))  # fmt: skip
    for which, text in (("aligned", "along Δx/h = 2κ/(2n+1)"), ("generic", "at generic Δx/h")):
        c = Claim(f"slopes_ordered_by_beta_{which}",
                  f"The discretisation error falls as a power of Δx/h that grows with the "
                  f"kernel's boundary smoothness β ({text}): smoother kernels converge faster.",
                  ("in 1D" if which == "aligned" else "in 1D and 3D")
                  + ", for every pair of kernels with β₁ < β₂ (Gaussian left out: truncated, "
                  "β = −1), slope₁ < slope₂")  # fmt: skip
        used = {d: t for d, t in tables.items() if which == "generic" or d == 1}
        results = {d: _beta_order_violations(t, which) for d, t in used.items()}
        known = {d: v for d, v in results.items() if v is not None}
        c.verdict = _verdict(not any(known.values()) if known else None)
        c.numbers = {f"{d}d": {k: v["fits"][which].order for k, v in t.items()}
                     for d, t in used.items()}  # fmt: skip
        c.evidence = "; ".join(f"{d}D: " + ", ".join(
            f"{k} (β={v['beta']}) {_fmt(v['fits'][which].order)}"
            for k, v in sorted(t.items(), key=lambda kv: kv[1]["beta"])) for d, t in
            used.items())  # fmt: skip
        violations = [f"{d}D {v}" for d, vs in known.items() for v in vs]
        if violations:
            c.evidence += "; out of order: " + "; ".join(violations)
        claims.append(c)
    def aligned_check(kernels):
        misses, checked = [], 0
        for k, v in tables.get(1, {}).items():
            slope = v["fits"]["aligned"].order
            if k not in kernels or not math.isfinite(slope):
                continue
            checked += 1
            if abs(slope - (v["beta"] + 2)) > 0.5:
                misses.append(f"{k}: {slope:.2f} vs β + 2 = {v['beta'] + 2}")
        return misses, checked

    rule = ("1D (a spherical support cannot end midway between particles in every "
            "direction, so the aligned sequence is a 1D notion): |aligned slope − (β + 2)| ≤ 0.5")
    for key, kernels, text in (
        ("aligned_slope_poly5", ("poly5",), "the slides' 10th-order polynomial kernel (poly5, "
         "β = 4)"),
        ("aligned_slope_every_kernel", tuple(k for k in tables.get(1, {}) if k != "gaussian"),
         "every compactly supported kernel (a generalisation of the slides' statement)"),
    ):  # fmt: skip
        c = Claim(key,
                  f"For uniform spacing with the support ending midway between particles "
                  f"(Δx/h = 4/(2n+1) for a support of 2h), the Euler–Maclaurin formula gives "
                  f"a discretisation error of order (Δx/h)^(β+2) — for {text}.", rule)
        misses, checked = aligned_check(kernels)
        c.verdict = _verdict(not misses if checked else None)
        c.evidence = (f"{checked} kernel(s) checked; "
                      + ("all within 0.5 of β + 2" if not misses else "off: " + "; ".join(misses)))
        c.numbers = {"misses": misses, "checked": checked}
        claims.append(c)
    for d, t in tables.items():
        offsets = [v["fits"]["generic"].order - v["beta"] for k, v in t.items()
                   if k != "gaussian" and math.isfinite(v["fits"]["generic"].order)]
        if offsets:
            body.append(f"Observation ({d}D): at generic Δx/h the slope minus β is "
                        f"{np.mean(offsets):.2f} on average (range {min(offsets):.2f} to "
                        f"{max(offsets):.2f}, Gaussian left out), i.e. slope ≈ β + "
                        f"{np.mean(offsets):.1f}.")  # fmt: skip
    return Section("Study 1 — uniform spacing, error against Δx/h",
                   ["seed1_dx_1d", "seed1_dx_3d"], claims, body)


def _study_uniform_h(rows, figs, root):
    rs = rows["seed2_h_1d"]
    red = reduce(rs, along="h_over_lambda", by=["kernel"], metric="l2")
    table, orders_ok, floor_ok = [], [], []
    for label, line in _lines(red):
        fit = _smoothing_limited(line, LATTICE_DOMINANCE, SMOOTHING_LIMIT_H)
        floor = [lv for lv in _line_levels(line)
                 if lv.discretisation >= LATTICE_DOMINANCE * lv.smoothing]  # fmt: skip
        flat = None
        if len(floor) >= 2:
            totals = [lv.mean for lv in floor]
            flat = max(totals) / min(totals) <= 1.5
            floor_ok.append(flat)
        if fit.levels >= 3:
            orders_ok.append(abs(fit.order - 2) <= 0.1)
        table.append([label["kernel"], _fmt(label["dx_over_h"]), _fmt(fit.order), fit.levels,
                      len(floor), _fmt(floor[-1].discretisation) if floor else "—",
                      "yes" if flat else "no" if flat is not None else "—"])
    c1 = Claim("smoothing_regime_h2",
               "While the smoothing error dominates, the error of the standard estimate on a "
               "uniform lattice falls as h².",
               f"for each kernel × Δx/h with ≥ 3 smoothing-limited levels (h/λ ≤ "
               f"{SMOOTHING_LIMIT_H}, smoothing ≥ {LATTICE_DOMINANCE:g}× discretisation): "
               "|least-squares order − 2| ≤ 0.1")  # fmt: skip
    c1.verdict = _verdict(all(orders_ok) if orders_ok else None)
    c1.evidence = (f"{sum(orders_ok)} of {len(orders_ok)} lines with enough levels within 0.1 "
                   f"of order 2")  # fmt: skip
    c2 = Claim("discretisation_floor",
               "As h/λ falls further the error stops falling and levels off at the "
               "discretisation error, which at fixed Δx/h does not depend on h/λ.",
               f"for each line with ≥ 2 discretisation-limited levels (discretisation ≥ "
               f"{LATTICE_DOMINANCE:g}× smoothing): the L2 error varies by ≤ 1.5× over them")
    c2.verdict = _verdict(all(floor_ok) if floor_ok else None)
    c2.evidence = (f"{sum(floor_ok)} of {len(floor_ok)} lines with enough levels level off at "
                   f"their floor")  # fmt: skip
    from .plots import convergence_figure

    paths = convergence_figure(rs, figs, along="h_over_lambda", by=["kernel"],
                               panels="dx_over_h", stem="s2_error_h_1d")  # fmt: skip
    body = [_md_table(["kernel", "Δx/h", "order (smoothing-limited)", "levels",
                       "floor levels", "floor", "levels off"], table),
            _fig(paths[0], root, "Study 2: L2 error against h/λ, 1D perfect lattice (markers "
                 "computed, lines analysis)")]  # fmt: skip
    return Section("Study 2 — uniform spacing, error against h/λ", ["seed2_h_1d"],
                   [c1, c2], body)


def _study_disorder(rows, figs, root):
    from .plots import convergence_figure

    body, grows, smooth_orders, disc_orders, keeps, table = [], {}, {}, {}, {}, []
    for name, dim in (("seed3_disorder_1d", 1), ("seed3_disorder_3d", 3)):
        rs = rows[name]
        red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
        for label, line in _lines(red):
            est, sigma = label["estimator"], label["sigma_over_dx"]
            dominance = DISORDER_DOMINANCE if sigma > 0 else LATTICE_DOMINANCE
            fine = _finest_half(line)
            smooth = _smoothing_limited(line, dominance, SMOOTHING_LIMIT_H if sigma == 0 else None)
            disc, disc_levels = _discretisation_limited(line, dominance)
            best = min(_line_levels(line), key=lambda lv: lv.mean)
            table.append([f"{dim}D", est, _fmt(sigma), _fmt(fine.order), _fmt(smooth.order),
                          smooth.levels, _fmt(disc.order), disc.levels, _fmt(best.x),
                          _fmt(_line_levels(line)[-1].mean)])  # fmt: skip
            if sigma == 0.2 and est == "standard":
                grows[dim] = fine.order
            if est in ("corrected", "rk1"):
                if smooth.levels >= 2:
                    smooth_orders[(dim, est, sigma)] = smooth.order
                if sigma > 0 and disc.levels >= 2:
                    disc_orders[(dim, est, sigma)] = disc.order
                if sigma == 0.2:
                    keeps[(dim, est)] = fine.order
        paths = convergence_figure(rs, figs, along="h_over_lambda", by=["estimator"],
                                   panels="sigma_over_dx", stem=f"s3_disorder_{dim}d")
        body.append(_fig(paths[0], root, f"Study 3, {dim}D: L2 error against h/λ per σ/Δx "
                         "(error bars: 95% over seeds)"))  # fmt: skip
    body.insert(0, _md_table(["dim", "estimator", "σ/Δx", "finest-half order",
                              "smoothing-limited order", "levels", "discretisation-limited "
                              "order", "levels", "h/λ of least error", "error at finest h/λ"],
                             table))  # fmt: skip
    c1 = Claim("disorder_standard_stops_converging",
               "Once disorder dominates (σ/Δx = 0.2), the standard SPH gradient stops "
               "converging: its error grows as h falls.",
               "finest-half order of `standard` at σ/Δx = 0.2 < 0, in 1D and in 3D")
    c1.verdict = _verdict(all(v < 0 for v in grows.values()) if grows else None)
    c1.numbers = {f"{d}d": v for d, v in grows.items()}
    c1.evidence = ", ".join(f"{d}D finest-half order {v:.2f}" for d, v in grows.items())
    c2 = Claim("disorder_corrected_second_order_smoothing_limited",
               "First-order consistent estimates (corrected SPH, RKPM) converge at second "
               "order while the smoothing error dominates, with or without disorder.",
               "least-squares order ≥ 1.8 over the smoothing-limited levels of `corrected` "
               "and `rk1`, for every σ/Δx and dimension with ≥ 2 such levels")
    c2.verdict = _verdict(all(v >= 1.8 for v in smooth_orders.values())
                          if smooth_orders else None)  # fmt: skip
    c2.numbers = {f"{d}d_{e}_{s:g}": v for (d, e, s), v in smooth_orders.items()}
    c2.evidence = "; ".join(f"{d}D {e} σ/Δx={s:g}: {v:.2f}"
                            for (d, e, s), v in sorted(smooth_orders.items()))
    c3 = Claim("disorder_corrected_first_order_discretisation_limited",
               "In their discretisation-limited range under disorder they converge at first "
               "order.",
               "least-squares order within 1 ± 0.3 over the discretisation-limited levels of "
               "`corrected` and `rk1`, for every σ/Δx > 0 and dimension with ≥ 2 such levels")
    c3.verdict = _verdict(all(abs(v - 1) <= 0.3 for v in disc_orders.values())
                          if disc_orders else None)  # fmt: skip
    c3.numbers = {f"{d}d_{e}_{s:g}": v for (d, e, s), v in disc_orders.items()}
    c3.evidence = "; ".join(f"{d}D {e} σ/Δx={s:g}: {v:.2f}"
                            for (d, e, s), v in sorted(disc_orders.items())) or "no such range"
    c4 = Claim("disorder_corrected_keeps_converging",
               "Unlike the standard estimate, they keep converging at σ/Δx = 0.2.",
               "finest-half order of `corrected` and `rk1` at σ/Δx = 0.2 > 0.5, 1D and 3D")
    c4.verdict = _verdict(all(v > 0.5 for v in keeps.values()) if keeps else None)
    c4.numbers = {f"{d}d_{e}": v for (d, e), v in keeps.items()}
    c4.evidence = "; ".join(f"{d}D {e}: {v:.2f}" for (d, e), v in sorted(keeps.items()))
    return Section("Study 3 — disorder: standard against Shepard, corrected and rk1",
                   ["seed3_disorder_1d", "seed3_disorder_3d"], [c1, c2, c3, c4], body)


def _study_maps(rows, figs, root):
    from .plots import error_map_figure

    rs = rows["seed4_maps_3d"]
    means = {}
    for r in rs:
        if r["status"] == "ok":
            means.setdefault((r["estimator"], r["dx_over_h"], r["h_over_lambda"]),
                             []).append(r["metrics"]["l2"])
    cells = sorted({(d, h) for _, d, h in means})
    better = [np.mean(means[("corrected", d, h)]) < np.mean(means[("standard", d, h)])
              for d, h in cells
              if ("corrected", d, h) in means and ("standard", d, h) in means]  # fmt: skip
    columns = sorted({d for d, _ in cells})
    trend = {}
    for est in ("standard", "corrected"):
        for d in columns:
            hs = sorted(h for e, dd, h in means if e == est and dd == d)
            if len(hs) >= 2:
                trend[(est, d)] = np.mean(means[(est, d, hs[0])]) / np.mean(
                    means[(est, d, hs[-1])])  # finest / coarsest  # fmt: skip
    c1 = Claim("maps_corrected_below_standard",
               "In 3D at high disorder (σ/Δx = 0.2) corrected SPH is more accurate than "
               "standard SPH over the whole (Δx/h, h/λ) map.",
               "corrected L2 < standard L2 in every cell of the map")
    c1.verdict = _verdict(all(better) if better else None)
    c1.evidence = f"corrected below standard in {sum(better)} of {len(better)} cells"
    c2 = Claim("maps_trends",
               "At σ/Δx = 0.2 the standard error grows as h/λ falls at every Δx/h, while the "
               "corrected error falls.",
               "per Δx/h column: standard error at the finest h/λ > at the coarsest; corrected "
               "error at the finest < at the coarsest")  # fmt: skip
    ok = [trend[("standard", d)] > 1 for d in columns if ("standard", d) in trend] + [
        trend[("corrected", d)] < 1 for d in columns if ("corrected", d) in trend]
    c2.verdict = _verdict(all(ok) if ok else None)
    c2.numbers = {f"{e}_{d:g}": v for (e, d), v in trend.items()}
    c2.evidence = "finest/coarsest error ratio per Δx/h — " + "; ".join(
        f"{e} {d:g}: {v:.2g}" for (e, d), v in sorted(trend.items()))
    paths = error_map_figure(rs, figs / "s4_error_maps_3d", by="estimator")
    body = [_fig(paths[0], root, "Study 4: log10 L2 error over (Δx/h, h/λ) at σ/Δx = 0.2, 3D, "
                 "cubic spline")]  # fmt: skip
    return Section("Study 4 — 3D standard against corrected at high disorder",
                   ["seed4_maps_3d"], [c1, c2], body)


def _study_coupled(rows, figs, root):
    from .plots import series_figure

    names = {"fixed": 0.0, "p010": 0.1, "p100": 1.0}
    table, orders, body = [], {}, []
    for sigma in (0.02, 0.2):
        series = []
        for tag, p in names.items():
            name = f"seed5_coupled_{tag}"
            if name not in rows:
                continue
            rs = [r for r in rows[name] if r["sigma_over_dx"] == sigma]
            red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
            for label, line in _lines(red):
                fine = _finest_half(line)
                orders[(sigma, p, label["estimator"])] = fine.order
                levels = _line_levels(line)
                table.append([_fmt(sigma), _fmt(p), label["estimator"], _fmt(fine.order),
                              _fmt(1.5 * p - 1) if label["estimator"] == "standard" else "—",
                              _fmt(levels[-1].dependents.get("dx_over_h", rs[0]["dx_over_h"])
                                   if levels else float("nan")),
                              _fmt(levels[-1].mean) if levels else "—"])
                if label["estimator"] == "standard" or p == 0.0:
                    series.append({"label": f"{label['estimator']}, p = {p:g}",
                                   "x": [lv.x for lv in levels], "y": [lv.mean for lv in levels],
                                   "yerr": [lv.ci95 for lv in levels]})
        paths = series_figure(series, figs / f"s5_coupled_sigma{sigma:g}", r"$h/\lambda$",
                              r"$L_2$ error", title=f"σ/Δx = {sigma:g}; Δx/h = 0.9 (h/λ/0.1)^p")
        body.append(_fig(paths[0], root, f"Study 5: coupled refinement at σ/Δx = {sigma:g}"))
    body.insert(0, _md_table(["σ/Δx", "p", "estimator", "finest-half order",
                              "scaling estimate 1.5p − 1", "Δx/h at finest", "error at finest"],
                             table))  # fmt: skip
    body.insert(1, "The scaling estimate is this report's, not the slides': the standard "
                "estimate's disorder error in d dimensions behaves like (σ/Δx)(Δx/h)^(d/2+1)"
                "/(kh), so along Δx/h ∝ h^p it goes as h^((d/2+1)p − 1), 1.5p − 1 in 1D.")
    c1 = Claim("coupled_fixed_does_not_converge",
               "With Δx/h fixed, the standard estimate on a disordered lattice does not "
               "converge as h/λ falls.",
               "finest-half order of `standard` with p = 0 < 0 at σ/Δx = 0.02 and 0.2")
    fixed = [orders.get((s, 0.0, "standard")) for s in (0.02, 0.2)]
    c1.verdict = _verdict(all(v < 0 for v in fixed) if None not in fixed else None)
    c1.evidence = ", ".join(f"σ/Δx = {s:g}: {_fmt(v)}" for s, v in zip((0.02, 0.2), fixed,
                                                                     strict=True))  # fmt: skip
    c2 = Claim("coupled_p010_restores_convergence",
               "Shrinking Δx/h with h as Δx/h ∝ (h/λ)^(1/10) restores convergence of the "
               "standard estimate.",
               "finest-half order of `standard` with p = 0.1 > 0 at σ/Δx = 0.02 and 0.2")
    tenth = [orders.get((s, 0.1, "standard")) for s in (0.02, 0.2)]
    c2.verdict = _verdict(all(v > 0 for v in tenth) if None not in tenth else None)
    c2.evidence = ", ".join(f"σ/Δx = {s:g}: {_fmt(v)}" for s, v in zip((0.02, 0.2), tenth,
                                                                     strict=True))  # fmt: skip
    c2.numbers = {f"{s:g}_{p:g}_{e}": v for (s, p, e), v in orders.items()}
    c3 = Claim("coupled_scaling_estimate",
               "(This report's model, not the slides'.) Along Δx/h ∝ (h/λ)^p the standard "
               "estimate's disorder error goes as h^(1.5p − 1) in 1D, so it converges only "
               "for p > 2/3.",
               "|finest-half order − (1.5p − 1)| ≤ 0.2 for `standard` at every p and σ/Δx")
    model = {k: v for k, v in orders.items() if k[2] == "standard"}
    c3.verdict = _verdict(all(abs(v - (1.5 * p - 1)) <= 0.2 for (_, p, _), v in model.items())
                          if model else None)  # fmt: skip
    c3.evidence = "; ".join(f"σ/Δx={s:g} p={p:g}: {v:.2f} vs {1.5 * p - 1:.2f}"
                            for (s, p, _), v in sorted(model.items()))
    return Section("Study 5 — coupled refinement of Δx/h and h/λ",
                   [f"seed5_coupled_{t}" for t in names], [c1, c2, c3], body)


def _study_laplacian(rows, figs, root):
    from .plots import series_figure

    rs = rows["seed6_laplacian_3d"]
    orders, finest, table, series = {}, {}, [], []
    for form in ("brookshaw", "corrected"):
        for sigma in (0.0, 0.1):
            sel = [r for r in rs if r["sigma_over_dx"] == sigma]
            red = reduce(sel, along="h_over_lambda", by=[], metric=f"laplacian_{form}_l2")
            for label, line in _lines(red):
                dxh = label.get("dx_over_h", sel[0]["dx_over_h"])
                h_over_dx = 1 / dxh
                fine = _finest_half(line)
                levels = _line_levels(line)
                orders[(form, sigma, round(h_over_dx, 3))] = fine.order
                finest[(form, sigma, round(h_over_dx, 3))] = levels[-1].mean
                table.append([form, _fmt(sigma), f"{h_over_dx:.2g}", _fmt(fine.order),
                              _fmt(levels[-1].mean)])
                if sigma > 0:
                    series.append({"label": f"{form}, h = {h_over_dx:.2g}Δx",
                                   "x": [lv.x for lv in levels], "y": [lv.mean for lv in levels],
                                   "yerr": [lv.ci95 for lv in levels]})
    paths = series_figure(series, figs / "s6_laplacian_3d", r"$h/\lambda$",
                          r"$L_2$ error of $\nabla^2 A$ / $(A_0|\mathbf{k}|^2)$",
                          title="σ/Δx = 0.1, 3D, cubic spline")  # fmt: skip
    c1 = Claim("brookshaw_fails_under_disorder",
               "The Brookshaw Laplacian (the popular form for viscous stress) does not "
               "converge on disordered particles.",
               "finest-half order of `brookshaw` at σ/Δx = 0.1 < 0.5 for h = Δx and h = 1.5Δx")
    b = [v for (f, s, _), v in orders.items() if f == "brookshaw" and s == 0.1]
    c1.verdict = _verdict(all(v < 0.5 for v in b) if b else None)
    c1.evidence = ", ".join(f"h = {k[2]:g}Δx: {v:.2f}" for k, v in orders.items()
                            if k[0] == "brookshaw" and k[1] == 0.1)  # fmt: skip
    c2 = Claim("brookshaw_worse_with_fewer_neighbours",
               "Its error is larger with h = Δx than with h = 1.5Δx.",
               "Brookshaw error at the finest h/λ, σ/Δx = 0.1: h = Δx > h = 1.5Δx")
    e1, e15 = finest.get(("brookshaw", 0.1, 1.0)), finest.get(("brookshaw", 0.1, 1.5))
    c2.verdict = _verdict(e1 > e15 if e1 and e15 else None)
    c2.evidence = f"h = Δx: {_fmt(e1)}, h = 1.5Δx: {_fmt(e15)}"
    c3 = Claim("corrected_laplacian_converges",
               "A consistency-corrected Laplacian keeps converging under the same disorder.",
               "finest-half order of the corrected Laplacian at σ/Δx = 0.1 > 0.5 for both h")
    cc = [v for (f, s, _), v in orders.items() if f == "corrected" and s == 0.1]
    c3.verdict = _verdict(all(v > 0.5 for v in cc) if cc else None)
    c3.evidence = ", ".join(f"h = {k[2]:g}Δx: {v:.2f}" for k, v in orders.items()
                            if k[0] == "corrected" and k[1] == 0.1)  # fmt: skip
    body = [_md_table(["Laplacian", "σ/Δx", "h/Δx", "finest-half order", "error at finest"],
                      table),
            _fig(paths[0], root, "Study 6: Laplacian error against h/λ at σ/Δx = 0.1 (95% "
                 "over seeds)")]  # fmt: skip
    return Section("Study 6 — second derivatives", ["seed6_laplacian_3d"], [c1, c2, c3], body)


def _study_conservation(rows, figs, root):
    from .plots import convergence_figure

    rs = rows["seed7_conservation_3d"]
    residual = {}
    for r in rs:
        key = (r["estimator"], r["sigma_over_dx"])
        residual[key] = max(residual.get(key, 0.0), r["metrics"].get("conservation", math.nan))
    red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
    table, fine, last = [], {}, {}
    for label, line in _lines(red):
        key = (label["estimator"], label["sigma_over_dx"])
        fine[key] = _finest_half(line).order
        last[key] = _line_levels(line)[-1].mean
        table.append([key[0], _fmt(key[1]), _fmt(fine[key]), _fmt(last[key]),
                      f"{residual[key]:.1e}"])
    sym = [v for (e, _), v in residual.items() if e == "symmetric"]
    others = [v for (e, s), v in residual.items() if e != "symmetric" and s > 0]
    c1 = Claim("symmetric_conserves",
               "The symmetric (“+”) form that emerges from the Lagrangian conserves momentum "
               "exactly, and the consistent (difference, corrected) forms do not.",
               "conservation residual |Σ V_a ĝ_a| / Σ V_a |ĝ_a| ≤ 1e-12 for every `symmetric` "
               "case and > 1e-8 for every `difference` and `corrected` case at σ/Δx = 0.2")
    c1.verdict = _verdict(max(sym) <= 1e-12 and min(others) > 1e-8 if sym and others else None)
    c1.evidence = (f"symmetric: largest {max(sym):.1e}; difference/corrected under disorder: "
                   f"smallest {min(others):.1e}")  # fmt: skip
    c2 = Claim("symmetric_is_a_bad_derivative",
               "…but it is a bad derivative: under disorder its gradient error does not "
               "converge, far above the corrected one.",
               "at σ/Δx = 0.2: finest-half order of `symmetric` < 0.5 and its error at the "
               "finest h/λ ≥ 10× that of `corrected`")  # fmt: skip
    s, c = ("symmetric", 0.2), ("corrected", 0.2)
    c2.verdict = _verdict(fine[s] < 0.5 and last[s] >= 10 * last[c] if s in fine and c in fine
                          else None)  # fmt: skip
    c2.evidence = (f"symmetric finest-half order {_fmt(fine.get(s))}, error at finest "
                   f"{_fmt(last.get(s))} vs corrected {_fmt(last.get(c))}")
    paths = convergence_figure(rs, figs, along="h_over_lambda", by=["estimator"],
                               panels="sigma_over_dx", stem="s7_conservation_3d")
    body = [_md_table(["estimator", "σ/Δx", "finest-half order", "error at finest h/λ",
                       "largest conservation residual"], table),
            _fig(paths[0], root, "Study 7: gradient error of the symmetric, difference and "
                 "corrected forms")]  # fmt: skip
    return Section("Study 7 — conservation against consistency", ["seed7_conservation_3d"],
                   [c1, c2], body)


STUDIES = (
    (("seed1_dx_1d", "seed1_dx_3d"), _study_uniform_dx),
    (("seed2_h_1d",), _study_uniform_h),
    (("seed3_disorder_1d", "seed3_disorder_3d"), _study_disorder),
    (("seed4_maps_3d",), _study_maps),
    (("seed5_coupled_fixed", "seed5_coupled_p010", "seed5_coupled_p100"), _study_coupled),
    (("seed6_laplacian_3d",), _study_laplacian),
    (("seed7_conservation_3d",), _study_conservation),
    (CAMPAIGNS_SCENES, study_scenes),
    (CAMPAIGNS_VARIABLE_H, study_variable_h),
    (CAMPAIGNS_STABILITY, study_stability),
    (CAMPAIGNS_ORDER, study_order),
    (CAMPAIGNS_GLASS, study_glass_vs_jitter),
    ((), study_tension),
    (CAMPAIGNS_PAIRING, study_pairing),
)
# studies that compute instead of reading a campaign, and their quick variants
QUICK_STUDIES = {study_tension: study_tension_quick}


# ------------------------------------------------------------------ running and writing
def run_report(out_dir, results_dir, comm, quick=False, log=None):
    """Run every study campaign over ``comm``, then (rank 0) write the report.

    Returns the claims as dicts on rank 0, None elsewhere.
    """
    import sys

    from .runner import run_campaign
    from .spec import parse_spec

    log = log or sys.stderr
    out_dir, results_dir = Path(out_dir), Path(results_dir)
    root = comm.Get_rank() == 0
    seconds, reused = {}, {}
    # the report keeps the glasses it relaxes beside its results, unless told otherwise
    os.environ.setdefault("SPHSTUDY_GLASS_CACHE", str((results_dir / "glass").resolve()))
    for names, _ in STUDIES:
        for name in names:
            if name in seconds:  # a campaign two studies read runs once
                continue
            text = campaign_text(name, quick)
            campaign = parse_spec(text, name)
            if root:
                (results_dir / "campaigns").mkdir(parents=True, exist_ok=True)
                (results_dir / "campaigns" / f"{campaign.name}.toml").write_text(text)
                print(f"sphstudy report: {campaign.name}: {len(campaign.cases)} cases",
                      file=log, flush=True)  # fmt: skip
            output = results_dir / f"{campaign.name}.h5"
            journal = Path(str(output) + ".journal")
            before = max(0, len(journal.read_bytes().splitlines()) - 1) if root and \
                journal.exists() else 0  # fmt: skip
            t0 = time.perf_counter()
            run_campaign(campaign, output, comm, quiet=True)
            seconds[name] = time.perf_counter() - t0
            reused[name] = before
    if not root:
        return None
    suffix = "_quick" if quick else ""
    rows = {name: load_rows(results_dir / f"{name}{suffix}.h5")
            for names, _ in STUDIES for name in names}  # fmt: skip
    figs = out_dir / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    sections = [_theory_section(rows)] + [
        (QUICK_STUDIES.get(fn, fn) if quick else fn)({n: rows[n] for n in names}, figs, out_dir)
        for names, fn in STUDIES]  # fmt: skip
    _write(out_dir, sections, seconds, reused, quick, comm.Get_size())
    return [asdict(c) | {"study": s.title} for s in sections for c in s.claims]


def _theory_section(rows):
    return Section("Analysis and computation", list(rows), [_theory_claim(rows)],
                   ["Every perfect-lattice case of every study is compared with the exact "
                    "prediction of `sphstudy theory` (finite lattice sums in real space, "
                    "Poisson sums where they converge)."])  # fmt: skip


def _write(out_dir, sections, seconds, reused, quick, ranks):
    import subprocess

    from . import __version__
    from .store import _git_commit

    claims = [c for s in sections for c in s.claims]
    try:
        # the code and the specs decide the numbers; the report's own files do not
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                     "--", "sphstudy", "campaigns"],
                                    capture_output=True, text=True, timeout=5,
                                    cwd=CAMPAIGNS.resolve().parent).stdout.strip())  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        dirty = False
    counts = {v: sum(c.verdict == v for c in claims) for v in ("confirmed", "not confirmed",
                                                               "untested")}  # fmt: skip
    command = ("make report-quick" if quick else "make report") + f"  (mpiexec -n {ranks} " \
        f"sphstudy report{' --quick' if quick else ''})"
    lines = [
        "# The seed's claims, measured" + (" (quick version)" if quick else ""), "",
        "Claims from the seed slides (Quinlan, Basa & Lastiwka, *Truncation error in mesh-free "
        "particle methods*, IJNME 66 (2006) 2064, and the talk built on it), each tested by a "
        "shipped campaign. Every verdict is computed from the numbers by the rule printed "
        "beside it; nothing here is typed in by hand. Errors are the non-dimensional L2 norm "
        "of the gradient error, √(Σ V_a |e_a|² / Σ V_a) / (A₀|k|), of A = sin(k·x), λ = 1. "
        "The last section stress-tests the estimators and kernels where they break "
        "(conditioning, round-off, tensile and pairing instability).", "",
        f"Regenerate: `{command}`. sphstudy {__version__}, commit {_git_commit()[:12]}"
        f"{' with local changes' if dirty else ''}, "
        f"{time.strftime('%Y-%m-%d')}; this invocation spent {sum(seconds.values()):.0f} s "
        f"running campaigns on {ranks} ranks"
        + (f" and reused {sum(reused.values())} cases already in its result files"
           if sum(reused.values()) else "") + ".", "",
        f"**Summary: {counts['confirmed']} confirmed, {counts['not confirmed']} not confirmed, "
        f"{counts['untested']} untested** (of {len(claims)} claims).", "",
        _md_table(["study", "claim", "verdict"],
                  [[s.title.split(" — ")[0], c.claim, f"**{c.verdict}**"] for s in sections
                   for c in s.claims]), "",
        "Rules use these definitions. *Smoothing-limited* levels: on a perfect lattice h/λ ≤ "
        "0.1 and smoothing error ≥ 10× discretisation error (both parts share the phase of "
        "cos k·x and add linearly, so a tenth can bias an order by 0.2); on disordered "
        "particles smoothing ≥ 3× discretisation (the parts are incoherent and add in "
        "quadrature: bias ≤ 0.1). *Discretisation-limited*: the reverse. *Finest-half order*: "
        "the least-squares order over the finer half of a line's levels (negative: the error "
        "grows as h falls). Discretisation errors below 1e-11 (round-off) are not fitted.", "",
    ]  # fmt: skip
    for s in sections:
        source = ("Campaigns: " + ", ".join(f"`campaigns/{n}.toml` ({seconds.get(n, 0):.0f} s)"
                                            for n in s.campaigns) if s.campaigns
                  else f"Computed in the report's own run ({s.seconds:.0f} s), no campaign.")
        lines += [f"## {s.title}", "", source, ""]
        for c in s.claims:
            lines += [f"**Claim.** {c.claim}", "", f"*Rule:* {c.rule}.", "",
                      f"**Verdict: {c.verdict}** — {c.evidence}.", ""]
        for block in s.body:
            lines += [block, ""]
    (out_dir / "REPORT.md").write_text("\n".join(lines).rstrip() + "\n")
    from .tables import json_safe

    (out_dir / "verdicts.json").write_text(json.dumps(json_safe([asdict(c) for c in claims]),
                                                      indent=1))
