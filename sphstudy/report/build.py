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
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sphstudy.analysis import rules
from sphstudy.analysis.plots import (
    convergence_figure,
    error_map_figure,
    metric_label,
    series_figure,
)
from sphstudy.analysis.reduce import load_rows, reduce
from sphstudy.analysis.tables import json_safe
from sphstudy.campaign.resources import checkout_commit, machine_text, shipped_dir
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import parse_spec
from sphstudy.core.asymptotics import (
    discretisation_error_1d,
    discretisation_series_1d,
    disorder_error,
    leading_order_1d,
    smoothing_error,
    smoothing_series,
)
from sphstudy.core.kernels import get_kernel
from sphstudy.core.version import __version__
from sphstudy.report.claims import (
    CLAIM_VERDICTS,
    VERIFICATION,
    VERIFICATION_VERDICTS,
    Claim,
    Section,
)
from sphstudy.report.claims import figure_link as _fig
from sphstudy.report.claims import fmt as _fmt
from sphstudy.report.claims import md_table as _md_table
from sphstudy.report.claims import verdict as _verdict
from sphstudy.report.study_dynamics import (
    CAMPAIGNS_GLASS,
    CAMPAIGNS_ORDER,
    CAMPAIGNS_PAIRING,
    TENSION_DX_OVER_H,
    TENSION_KERNELS,
    TENSION_QUICK,
    study_glass_vs_jitter,
    study_order,
    study_pairing,
    study_tension,
    study_tension_quick,
    tension_table,
)
from sphstudy.report.study_scenes import CAMPAIGNS as CAMPAIGNS_SCENES
from sphstudy.report.study_scenes import study_scenes
from sphstudy.report.study_shocks import CAMPAIGNS as CAMPAIGNS_SHOCKS
from sphstudy.report.study_shocks import study_shocks
from sphstudy.report.study_stability import CAMPAIGNS as CAMPAIGNS_STABILITY
from sphstudy.report.study_stability import study_stability
from sphstudy.report.study_variable_h import CAMPAIGNS as CAMPAIGNS_VARIABLE_H
from sphstudy.report.study_variable_h import study_variable_h
from sphstudy.report.study_viscous import CAMPAIGNS as CAMPAIGNS_VISCOUS
from sphstudy.report.study_viscous import study_viscous

__all__ = ["run_report", "STUDIES", "QUICK", "campaign_text"]

CAMPAIGNS = shipped_dir("campaigns")  # the study specs: package data (sphstudy.campaign.resources)
FLOOR = 1e-11
SMOOTHING_LIMIT_H = 0.1
LATTICE_DOMINANCE = 10.0  # coherent parts add linearly
DISORDER_DOMINANCE = 3.0  # incoherent parts add in quadrature
THEORY_TOLERANCE = 1e-10  # in units of A0|k|, the norm's own scale

# Study 5's campaigns: name → (dimension, exponent p of Δx/h = 0.9 (h/λ / 0.1)^p)
COUPLED = {"seed5_coupled_fixed": (1, 0.0), "seed5_coupled_p010": (1, 0.1),
           "seed5_coupled_p050": (1, 0.5), "seed5_coupled_p060": (1, 0.6),
           "seed5_coupled_p067": (1, 2 / 3), "seed5_coupled_p075": (1, 0.75),
           "seed5_coupled_p090": (1, 0.9), "seed5_coupled_p100": (1, 1.0),
           "seed5_coupled_3d_fixed": (3, 0.0), "seed5_coupled_3d_p010": (3, 0.1),
           "seed5_coupled_3d_p050": (3, 0.5), "seed5_coupled_3d_p060": (3, 0.6),
           "seed5_coupled_3d_p067": (3, 2 / 3), "seed5_coupled_3d_p075": (3, 0.75),
           "seed5_coupled_3d_p090": (3, 0.9)}  # fmt: skip

# Quick variants: grid axes replaced before parsing (the full grids are the files).
QUICK = {
    "seed1_dx_1d": {"kernel": ["cubic", "poly5", "wendland_c4"]},
    "seed1_dx_3d": {"kernel": ["cubic", "wendland_c4"],
                    "dx_over_h": [0.528, 0.5714285714285714, 0.613, 0.694, 0.8, 0.827, 0.913,
                                  1.05], "volume": ["nominal"]},
    "seed2_h_1d": {"h_over_lambda": [0.2, 0.1, 0.07, 0.05, 0.035, 0.025, 0.005, 0.0012, 0.0005,
                                     0.0003]},
    "seed3_disorder_1d": {"seed": [0, 1, 2, 3], "volume": ["nominal"],
                          "h_over_lambda": [0.2, 0.1, 0.05, 0.025, 0.012, 0.006, 0.003]},
    "seed3_disorder_3d": {"seed": [0, 1, 2], "volume": ["nominal"],
                          "h_over_lambda": [0.2, 0.14, 0.1, 0.07, 0.05]},
    "seed3_disorder_3d_oblique": {"seed": [0, 1, 2], "volume": ["nominal"],
                                  "sigma_over_dx": [0.0, 0.2],
                                  "h_over_lambda": [0.2, 0.14, 0.1, 0.07]},
    "seed4_maps_3d": {"dx_over_h": [0.5, 0.7, 1.0], "h_over_lambda": [0.2, 0.14, 0.1, 0.07],
                      "seed": [0, 1, 2], "volume": ["nominal"]},
    "seed6_laplacian_3d": {"seed": [0, 1, 2], "h_over_lambda": [0.2, 0.14, 0.1, 0.07],
                           "volume": ["nominal"]},
    "seed7_conservation_3d": {"h_over_lambda": [0.2, 0.14, 0.1, 0.07], "seed": [0, 1, 2],
                              "volume": ["nominal"]},
    "scenes": {"kernel": ["cubic"], "h_over_lambda": [0.2, 0.14, 0.1, 0.07], "seed": [0, 1, 2]},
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
    # four levels each (the fewest an order's interval needs), n = 128 … 1024 and 64 … 512
    "shocks_sod": {"h_over_lambda": [0.009375, 0.0046875, 0.00234375, 0.001171875]},
    "shocks_blast": {"h_over_lambda": [0.01875, 0.009375, 0.0046875, 0.00234375]},
    # four levels each: n = 10 … 28 across the channel, h/λ = 1/16 … 1/28 for the vortex
    **{name: {"h_over_lambda": [0.13, 0.09285714285714286, 0.065, 0.04642857142857143]}
       for name in ("viscous_poiseuille_morris", "viscous_poiseuille_corrected")},
    **{f"viscous_tgv_transport_{op}": {
        "h_over_lambda": [0.0625, 0.05, 0.041666666666666664, 0.03571428571428571],
        "sigma_over_dx": [0.1]} for op in ("morris", "monaghan", "corrected")},
    # one level, n = 24: at n = 20 (the fewest the lid's boundary layer allows) the two
    # operators' deviations differ by 0.1% (0.999), a verdict any round-off could flip; at 24
    # by 4.5%; the full campaign's 30 and 50 by 14% and 30%
    **{name: {"h_over_lambda": [0.05416666666666667]}
       for name in ("viscous_cavity_morris", "viscous_cavity_corrected")},
}  # fmt: skip
QUICK |= {name: {"seed": [0, 1, 2, 3] if dim == 1 else [0, 1, 2], "volume": ["nominal"]}
          for name, (dim, _) in COUPLED.items()}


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


def _label_text(label, keys=("volume",)):
    """The series keys beside a line's main key, e.g. ", summation" (nominal not named)."""
    parts = [str(label[k]) for k in keys if k in label and label[k] != "nominal"]
    return (", " + ", ".join(parts)) if parts else ""


def _lines(red):
    for block in red.blocks:
        for line in block.lines:
            yield block.key | line.series, line


def _o(order) -> str:
    """An order and its interval as the tables print them; — where no fit was possible."""
    return "—" if order is None else str(order)


def _decided(verdicts_by_line) -> dict:
    return {k: v for k, v in verdicts_by_line.items() if v != rules.UNTESTED}


def _numbers(items) -> dict:
    """verdicts.json's record of each line a claim judged: value, interval and verdict."""
    return {tag: {"value": o.value, "lo": o.lo, "hi": o.hi, "verdict": v} if o is not None
            else {"value": None, "verdict": v} for tag, o, v in items}  # fmt: skip


def _evidence(items) -> str:
    """'name: order [lo, hi] → verdict; …' for a claim's evidence line, the lines the rule
    could not judge (too few qualifying levels) counted at the end rather than listed."""
    judged = [f"{name}: {_o(order)} → {v}" for name, order, v in items if v != rules.UNTESTED]
    left = len(items) - len(judged)
    text = "; ".join(judged) or "no line with enough qualifying levels"
    return text + (f"; {left} line(s) with fewer than {rules.MIN_LEVELS} qualifying levels, "
                   "not judged" if left and judged else "")


# ------------------------------------------------------------------ studies
def _theory_claim(all_rows) -> Claim:
    claim = Claim("lattice_matches_theory",
                  "On a perfect lattice the computed SPH gradient equals the exact lattice sum "
                  "(`sphstudy theory`). In 3D that sum is the same sum in real space, so this "
                  "verifies the code; it does not test the slides' asymptotic analysis, which "
                  "the studies below draw beside it.",
                  f"max over every perfect-lattice case of every seed study of |computed L2 − "
                  f"predicted L2| ≤ {THEORY_TOLERANCE:g} (the norm is already relative to "
                  f"A₀|k|; the stability section's round-off campaigns go past this on "
                  f"purpose and are judged there)", kind=VERIFICATION)  # fmt: skip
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


def _slope_table(rows):
    """Per kernel × volume: β, the fitted slope (with interval) over generic Δx/h and along
    Δx/h = 2κ/(2n+1), and the levels of each sequence."""
    red = reduce(rows, along="dx_over_h", by=["kernel"], metric="l2_discretisation")
    realised = {round(r["dx_over_h"], 12): r["realised"]["h_over_lambda"] for r in rows}
    table = {}
    for label, line in _lines(red):
        kernel = get_kernel(label["kernel"])
        generic, aligned = [], []
        for lv in rules.usable(line.levels):
            m = 2 * kernel.kappa / lv.x
            if abs(m - round(m)) < 1e-6 and round(m) % 2 == 1:
                aligned.append(lv)
            elif abs(m - round(m)) > 0.1:
                generic.append(lv)
        for lv in generic + aligned:  # the realised h/λ of each level, for the asymptotics
            lv.h_over_lambda = realised[round(lv.x_requested, 12)]
        fits = {name: rules.fit_order([lv for lv in lvs if lv.mean > FLOOR])
                for name, lvs in (("generic", generic), ("aligned", aligned))}  # fmt: skip
        table[(label["kernel"], label.get("volume", rows[0]["volume"]))] = {
            "beta": kernel.beta, "kappa": kernel.kappa, "fits": fits, "generic": generic,
            "aligned": aligned}  # fmt: skip
    return table


def _em_order(kernel_name):
    """The generalised Euler–Maclaurin leading order along the aligned sequence (1D)."""
    return leading_order_1d(get_kernel(kernel_name), aligned=True).power


def _study1_figure(table, dim, figs, root):
    """Study 1's figure: one panel per Δx/h sequence (generic, aligned), nominal volumes.

    Per kernel: markers computed, solid line the exact lattice sum over that panel's
    levels only (a line through both sequences zig-zags between them), in 1D the
    leading Euler–Maclaurin term (dotted, :mod:`sphstudy.core.asymptotics`), and a dashed
    reference slope β + 1 (generic) or β + 2 (aligned) through the kernel's finest point.
    """
    panels = ({"generic": "generic Δx/h", "aligned": "aligned Δx/h = 2κ/(2n+1)"} if dim == 1
              else {"generic": "every Δx/h"})
    series, references = [], []
    for (k, vol), v in sorted(table.items(), key=lambda kv: (kv[1]["beta"], kv[0])):
        if vol != "nominal":
            continue
        label = f"{k} (β={v['beta']})"
        for panel, title in panels.items():
            # in 3D a spherical support cannot end midway between particles in every
            # direction: one panel of every Δx/h
            chosen = v[panel] if dim == 1 else (v["generic"] + v["aligned"] if panel ==
                                                "generic" else [])  # fmt: skip
            levels = sorted((lv for lv in chosen if lv.mean > FLOOR), key=lambda lv: lv.x)
            if not levels:
                continue
            x = [lv.x for lv in levels]
            series.append({"label": label, "panel": title, "x": x,
                           "y": [lv.mean for lv in levels], "style": "markers",
                           "hollow": panel == "aligned"})
            series.append({"label": f"{k} exact sum", "colour_of": label, "legend": False,
                           "panel": title, "x": x, "y": [lv.theory for lv in levels],
                           "style": "line"})
            em = _em_line(k, dim, levels)
            if em is not None:
                series.append({"label": f"{k} Euler–Maclaurin", "colour_of": label,
                               "legend": False, "panel": title, "x": x, "y": em,
                               "style": "line", "linestyle": ":"})
            if k != "gaussian" and len(x) >= 2:
                order = v["beta"] + (1 if panel == "generic" else 2)
                references.append({"panel": title, "order": order,
                                   "x": [x[0], min(2 * x[0], x[-1])],
                                   "y0": levels[0].mean / 3, "colour_of": label,
                                   "label": f"{order}"})
    paths = series_figure(series, figs / f"s1_discretisation_dx_{dim}d", r"$\Delta x/h$",
                          metric_label("l2_discretisation"), references=references,
                          title=f"{dim}D perfect lattice; dashed: slopes β+1 (generic)"
                          + (", β+2 (aligned)" if dim == 1 else ""), invert_x=False)
    return _fig(paths[0], root, f"Study 1, {dim}D: discretisation error against Δx/h"
                + (", generic Δx/h (left) and Δx/h = 2κ/(2n+1) (right)" if dim == 1 else "")
                + "; markers computed, solid "
                "the exact lattice sum" + (", dotted the leading Euler–Maclaurin term"
                                            if dim == 1 else " (no asymptotic derivation in "
                                            "3D)") + ", dashed reference slopes β + 1"
                + (" and β + 2" if dim == 1 else ""))


def _em_line(kernel_name, dim, levels):
    """The leading 1D Euler–Maclaurin prediction at each level; None in 3D (none derived)."""
    if dim != 1 or kernel_name == "gaussian":
        return None
    kh = [2 * math.pi * lv.h_over_lambda for lv in levels]
    return [float(v) for v in discretisation_error_1d(get_kernel(kernel_name),
                                                      np.array([lv.x for lv in levels]),
                                                      np.array(kh))]


def _study_uniform_dx(rows, figs, root):
    body, claims, tables = [], [], {}
    for name, dim in (("seed1_dx_1d", 1), ("seed1_dx_3d", 3)):
        if name not in rows:
            continue
        table = _slope_table(rows[name])
        tables[dim] = table
        body.append(f"**{dim}D** (h/λ = {rows[name][0]['h_over_lambda']:g}, perfect lattice, "
                    f"`standard`): least-squares slope of the discretisation L2 error against "
                    f"Δx/h with its 95% interval, over generic Δx/h and along Δx/h = 2κ/(2n+1) "
                    f"(support ending midway between particles), values above {FLOOR:g} "
                    f"only.")  # fmt: skip
        header = ["kernel", "volume", "β", "generic slope", "points", "aligned slope", "points",
                  "β + 1", "β + 2"]
        out = []
        for (k, vol), v in sorted(table.items(), key=lambda kv: (kv[1]["beta"], kv[0])):
            g, a = v["fits"]["generic"], v["fits"]["aligned"]
            out.append([k, vol, v["beta"], _o(g), g.levels if g else len(v["generic"]), _o(a),
                        a.levels if a else len(v["aligned"]), v["beta"] + 1, v["beta"] + 2])
        body.append(_md_table(header, out))
        body.append(_study1_figure(table, dim, figs, root))
    for which, text, dims in (
        ("aligned", "along Δx/h = 2κ/(2n+1), in 1D", (1,)),
        ("generic", "at generic Δx/h, in 1D and 3D — an empirical statement: the slides' "
         "analysis covers the aligned 1D sequence, and no derivation is given for generic "
         "Δx/h or for 3D", (1, 3)),
    ):  # fmt: skip
        c = Claim(f"slopes_ordered_by_beta_{which}",
                  f"The discretisation error falls as a power of Δx/h that grows with the "
                  f"kernel's boundary smoothness β ({text}): smoother kernels converge faster.",
                  "for every pair of kernels with β₁ < β₂ (Gaussian left out: truncated, β = "
                  "−1), per dimension and volume: slope₁'s interval below slope₂'s (confirmed),"
                  " above it (contradicted), overlapping (inconclusive)")  # fmt: skip
        verdicts, notes = [], []
        for d in dims:
            for vol in sorted({vol for _, vol in tables.get(d, {})}):
                orders = {(v["beta"], k): v["fits"][which] for (k, vv), v in
                          tables[d].items() if vv == vol and k != "gaussian"}  # fmt: skip
                verdict_, pairs = rules.ordered(orders)
                verdicts.append(verdict_)
                notes += [f"{d}D {vol}: {p}" for p in pairs]
                c.numbers[f"{d}d_{vol}"] = {k: o.value if o else None for (_, k), o in
                                            orders.items()}  # fmt: skip
        c.verdict = rules.combine(verdicts)
        c.evidence = "; ".join(f"{d}D {vol}: " + ", ".join(
            f"{k} (β={v['beta']}) {_o(v['fits'][which])}"
            for (k, vv), v in sorted(tables[d].items(), key=lambda kv: kv[1]["beta"])
            if vv == vol) for d in dims if d in tables
            for vol in sorted({vol for _, vol in tables[d]}))  # fmt: skip
        if notes:
            c.evidence += "; not in order: " + "; ".join(notes)
        claims.append(c)
    # the slides' statement, for a kernel smooth inside its support
    smooth = Claim("aligned_slope_smooth_kernel",
                   "For uniform spacing with the support ending midway between particles "
                   "(Δx/h = 2κ/(2n+1)), the second Euler–Maclaurin formula gives a "
                   "discretisation error of order (Δx/h)^(β+2) for a kernel smooth inside its "
                   "support — the slides' 10th-order polynomial kernel, poly5 = (4 − q²)⁵, β = "
                   "4 (the only shipped kernel whose every derivative is continuous for 0 ≤ q "
                   "< κ).",
                   "1D, each volume: the aligned slope's 95% interval inside β + 2 ± 0.5")
    analysis = Claim("aligned_slope_breakpoints",
                     "(This report's analysis, docs/asymptotics.md, not the slides'.) Counting "
                     "the interior breakpoints where a kernel is not smooth — the B-splines' "
                     "knots, and q = 0 where the d = 3 Wendland forms have odd powers of |q| in"
                     " 1D — the generalised Euler–Maclaurin formula predicts each kernel's "
                     "aligned slope: the lowest order any breakpoint contributes.",
                     "1D, each kernel but the Gaussian and each volume: the aligned slope's 95%"
                     " interval inside the predicted order ± 0.5 (the quintic spline's knots "
                     "make its predicted power alternate along the sequence, 6 at n ≡ 1 mod 3 "
                     "and 5 elsewhere: the lower sets the envelope the fit follows)")  # fmt: skip
    for c, kernels in ((smooth, ("poly5",)), (analysis, None)):
        items = []
        for (k, vol), v in sorted(tables.get(1, {}).items()):
            if k == "gaussian" or (kernels and k not in kernels):
                continue
            expected = v["beta"] + 2 if kernels else _em_order(k)
            fit = v["fits"]["aligned"]
            items.append((f"{k} {vol} (expected {expected:g})", fit,
                          rules.band(fit, expected, 0.5)))
            c.numbers[f"{k}_{vol}"] = {"expected": expected, "order": fit.value if fit else None}
        c.verdict = rules.combine(v for _, _, v in items)
        c.evidence = _evidence(items)
        claims.append(c)
    if 1 in tables:
        out = []
        for (k, vol), v in sorted(tables[1].items(), key=lambda kv: (kv[1]["beta"], kv[0])):
            if vol != "nominal" or k == "gaussian":
                continue
            lead = {a: leading_order_1d(get_kernel(k), aligned=a) for a in (False, True)}
            out.append([k, v["beta"], lead[False].power, _o(v["fits"]["generic"]),
                        lead[True].power, _o(v["fits"]["aligned"]),
                        ", ".join(f"q = {b:g}" for b in lead[True].breakpoints)])
        body.append("Observation (1D, nominal volumes): the B-splines and the d = 3 Wendland "
                    "forms are not smooth inside their support, and their slopes follow the "
                    "breakpoint the generalised Euler–Maclaurin formula says sets the leading "
                    "power (`sphstudy.core.asymptotics.leading_order_1d`), not β + 2:\n\n"
                    + _md_table(["kernel", "β", "predicted, generic", "measured, generic",
                                 "predicted, aligned", "measured, aligned",
                                 "breakpoints setting it"], out))  # fmt: skip
    return Section("Study 1 — uniform spacing, error against Δx/h",
                   ["seed1_dx_1d", "seed1_dx_3d"], claims, body)


def _study2_figure(red, figs, root):
    """Study 2's figure: a panel per Δx/h; per kernel the computed error (markers), the
    exact lattice sum (solid) and the asymptotics (dotted): the leading Taylor smoothing
    term −μ₂(kh)²/2 and the first two Euler–Maclaurin powers added with their signs (on a
    lattice both multiply cos k·x_a, so they add linearly and can cancel; two powers,
    because near an aligned Δx/h the leading one nearly vanishes)."""
    series, references = [], []
    for label, line in _lines(red):
        if label.get("volume", "nominal") != "nominal":
            continue
        kernel = get_kernel(label["kernel"])
        panel = f"Δx/h = {label['dx_over_h']:g}"
        levels = rules.usable(line.levels)
        x = np.array([lv.x for lv in levels])
        kh = 2 * math.pi * x
        asymptotic = np.abs(discretisation_series_1d(kernel, label["dx_over_h"], kh, terms=2)
                            - smoothing_series(kernel, 1, kh)) / math.sqrt(2)  # fmt: skip
        name = f"{kernel.name} (β={kernel.beta})"
        series += [{"label": name, "panel": panel, "x": x.tolist(),
                    "y": [lv.mean for lv in levels], "style": "markers"},
                   {"label": f"{name} exact", "colour_of": name, "legend": False,
                    "panel": panel, "x": x.tolist(), "y": [lv.theory for lv in levels],
                    "style": "line"},
                   {"label": f"{name} asymptotic", "colour_of": name, "legend": False,
                    "panel": panel, "x": x.tolist(), "y": asymptotic.tolist(), "style": "line",
                    "linestyle": ":"}]  # fmt: skip
        if len(x) >= 3 and kernel.name == "poly5":
            references.append({"panel": panel, "order": 2, "x": [x[0], x[2]],
                               "y0": levels[0].mean / 5, "label": "2"})
    paths = series_figure(series, figs / "s2_error_h_1d", r"$h/\lambda$", metric_label("l2"),
                          references=references, title="1D perfect lattice, nominal volumes")
    return _fig(paths[0], root, "Study 2: L2 error against h/λ, 1D perfect lattice (markers "
                "computed; solid: exact lattice sum; dotted: leading Taylor smoothing term and "
                "first two Euler–Maclaurin powers with their signs, which hold while Δx/h is "
                "small and fail at Δx/h = 0.7 for poly5; grey: slope 2)")


def _study_uniform_h(rows, figs, root):
    rs = rows["seed2_h_1d"]
    red = reduce(rs, along="h_over_lambda", by=["kernel"], metric="l2")
    table, smooth_items, floor_items = [], [], []
    for label, line in _lines(red):
        name = f"{label['kernel']} Δx/h={label['dx_over_h']:g}{_label_text(label)}"
        fit = rules.fit_order(rules.smoothing_limited(line.levels, LATTICE_DOMINANCE,
                                                      SMOOTHING_LIMIT_H))  # fmt: skip
        floor = rules.discretisation_limited(line.levels, LATTICE_DOMINANCE)
        flat = rules.fit_order(floor)
        smooth_items.append((name, fit, rules.band(fit, 2.0, 0.1)))
        floor_items.append((name, flat, rules.band(flat, 0.0, 0.1)))
        table.append([label["kernel"], _fmt(label["dx_over_h"]), label.get("volume", "nominal"),
                      _o(fit), fit.levels if fit else 0, _o(flat), len(floor),
                      _fmt(floor[-1].discretisation) if floor else "—"])
    c1 = Claim("smoothing_regime_h2",
               "While the smoothing error dominates, the error of the standard estimate on a "
               "uniform lattice falls as h².",
               f"for each kernel × Δx/h × volume with ≥ {rules.MIN_LEVELS} smoothing-limited "
               f"levels (h/λ ≤ {SMOOTHING_LIMIT_H}, smoothing ≥ {LATTICE_DOMINANCE:g}× "
               "discretisation): the order's 95% interval inside 2 ± 0.1")  # fmt: skip
    c1.verdict = rules.combine(v for _, _, v in smooth_items)
    c1.evidence = _evidence(smooth_items)
    c2 = Claim("discretisation_floor",
               "As h/λ falls further the error stops falling and levels off at the "
               "discretisation error, which at fixed Δx/h does not depend on h/λ.",
               f"for each line with ≥ {rules.MIN_LEVELS} discretisation-limited levels "
               f"(discretisation ≥ {LATTICE_DOMINANCE:g}× smoothing): the order's 95% interval "
               "inside 0 ± 0.1")  # fmt: skip
    c2.verdict = rules.combine(v for _, _, v in floor_items)
    c2.evidence = _evidence(floor_items)
    body = [_md_table(["kernel", "Δx/h", "volume", "order (smoothing-limited)", "levels",
                       "order (floor)", "floor levels", "floor"], table),
            _study2_figure(red, figs, root)]
    return Section("Study 2 — uniform spacing, error against h/λ", ["seed2_h_1d"],
                   [c1, c2], body)


DISORDER_CAMPAIGNS = (("seed3_disorder_1d", "1D"), ("seed3_disorder_3d", "3D"),
                      ("seed3_disorder_3d_oblique", "3D oblique"))


def _study3_figure(red, rs, where, figs, root):
    """Study 3's figure: a panel per σ/Δx, each estimator's error (95% over seeds); on the
    perfect lattice the exact sum (solid), under disorder this report's model for
    `standard` (dashed): the lattice's error and C(σ/Δx)(Δx/h)^(d/2+1)/(kh) in quadrature
    (:func:`sphstudy.core.asymptotics.disorder_error`, the lattice-sum coefficient)."""
    kernel, dim = get_kernel(rs[0]["kernel"]), rs[0]["dim"]
    lines = {(label["estimator"], label["sigma_over_dx"]): line for label, line in _lines(red)
             if label.get("volume", "nominal") == "nominal"}  # fmt: skip
    lattice = {round(lv.x_requested, 12): lv.theory for lv in
               lines[("standard", 0.0)].levels} if ("standard", 0.0) in lines else {}
    series, references = [], []
    for (est, sigma), line in sorted(lines.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        levels = rules.usable(line.levels)
        panel = f"σ/Δx = {sigma:g}"
        x = [lv.x for lv in levels]
        series.append({"label": est, "panel": panel, "x": x, "y": [lv.mean for lv in levels],
                       "yerr": [lv.ci95 for lv in levels], "style": "markers"})
        if sigma == 0 and any(math.isfinite(lv.theory) for lv in levels):
            series.append({"label": f"{est} exact sum", "colour_of": est, "legend": False,
                           "panel": panel, "x": x, "y": [lv.theory for lv in levels],
                           "style": "line"})
        if sigma > 0 and est == "standard" and lattice:
            dxh = rs[0]["dx_over_h"]
            kh = 2 * math.pi * np.array(x)
            random = disorder_error(kernel, dim, sigma, dxh, kh, lattice=True)
            floor = np.array([lattice.get(round(lv.x_requested, 12), math.nan) for lv in levels])
            series.append({"label": "standard, model", "colour_of": est, "legend": False,
                           "panel": panel, "x": x, "y": np.hypot(floor, random).tolist(),
                           "style": "line", "linestyle": "--"})
        if est == "corrected" and sigma == 0 and len(x) >= 2:
            references.append({"panel": panel, "order": 2, "x": [x[0], x[len(x) // 2]],
                               "y0": levels[0].mean / 4, "label": "2"})
        if est == "standard" and sigma == 0.2 and len(x) >= 2:
            references.append({"panel": panel, "order": -1, "x": [x[-1], x[len(x) // 2]],
                               "y0": levels[-1].mean * 2, "label": "−1"})
    stem = f"s3_disorder_{where.replace(' ', '_').lower()}"
    paths = series_figure(series, figs / stem, r"$h/\lambda$", metric_label("l2"),
                          references=references, title=f"{where}, {kernel.name}, Δx/h = "
                          f"{rs[0]['dx_over_h']:g}, nominal volumes")
    return _fig(paths[0], root, f"Study 3, {where}: L2 error against h/λ per σ/Δx (error "
                "bars: 95% over seeds; solid: exact lattice sum; dashed: this report's "
                "disorder model for `standard`, C(σ/Δx)(Δx/h)^(d/2+1)/(kh) in quadrature with "
                "the lattice error; grey: the claims' slopes 2 and −1)")


def _study_disorder(rows, figs, root):
    body, table = [], []
    grows, smooth, disc, keeps = [], [], [], []
    for name, where in DISORDER_CAMPAIGNS:
        if name not in rows:
            continue
        rs = rows[name]
        red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
        for label, line in _lines(red):
            est, sigma = label["estimator"], label["sigma_over_dx"]
            tag = f"{where} {est} σ/Δx={sigma:g}{_label_text(label)}"
            dominance = DISORDER_DOMINANCE if sigma > 0 else LATTICE_DOMINANCE
            fine = rules.fit_order(rules.finest(line.levels))
            sm = rules.fit_order(rules.smoothing_limited(
                line.levels, dominance, SMOOTHING_LIMIT_H if sigma == 0 else None))
            di = rules.fit_order(rules.discretisation_limited(line.levels, dominance))
            levels = rules.usable(line.levels)
            table.append([where, est, _fmt(sigma), label.get("volume", "nominal"), _o(fine),
                          _o(sm), _o(di), levels[0].n_seeds if levels else 0,
                          _fmt(levels[-1].mean) if levels else "—"])
            if sigma == 0.2 and est == "standard":
                grows.append((tag, fine, rules.side(fine, 0.0, "below")))
            if est in ("corrected", "rk1"):
                smooth.append((tag, sm, rules.band(sm, 2.0, 0.2)))
                if sigma > 0:
                    disc.append((tag, di, rules.band(di, 1.0, 0.3)))
                if sigma == 0.2:
                    keeps.append((tag, fine, rules.side(fine, 0.0, "above")))
        body.append(_study3_figure(red, rs, where, figs, root))
    body.insert(0, _md_table(["where", "estimator", "σ/Δx", "volume", "finest-levels order",
                              "smoothing-limited order", "discretisation-limited order",
                              "seeds", "error at finest h/λ"], table))  # fmt: skip
    c1 = Claim("disorder_standard_stops_converging",
               "Once disorder dominates (σ/Δx = 0.2), the standard SPH gradient stops "
               "converging: its error grows as h falls.",
               "for `standard` at σ/Δx = 0.2, each dimension, wave direction and volume: the "
               "order over the finest levels has its 95% interval below 0")
    c2 = Claim("disorder_corrected_second_order_smoothing_limited",
               "First-order consistent estimates (corrected SPH, RKPM) converge at second "
               "order while the smoothing error dominates, with or without disorder.",
               f"`corrected` and `rk1`, every σ/Δx, dimension, direction and volume with ≥ "
               f"{rules.MIN_LEVELS} smoothing-limited levels: the order's 95% interval inside 2 "
               "± 0.2")  # fmt: skip
    c3 = Claim("disorder_corrected_first_order_discretisation_limited",
               "In their discretisation-limited range under disorder they converge at first "
               "order.",
               f"`corrected` and `rk1`, every σ/Δx > 0 with ≥ {rules.MIN_LEVELS} "
               "discretisation-limited levels: the order's 95% interval inside 1 ± 0.3")
    c4 = Claim("disorder_corrected_keeps_converging",
               "Unlike the standard estimate, they keep converging at σ/Δx = 0.2.",
               "`corrected` and `rk1` at σ/Δx = 0.2: the order over the finest levels has its "
               "95% interval above 0")  # fmt: skip
    for c, items in ((c1, grows), (c2, smooth), (c3, disc), (c4, keeps)):
        c.verdict = rules.combine(v for _, _, v in items)
        c.evidence = _evidence(items)
        c.numbers = _numbers(items)
    return Section("Study 3 — disorder: standard against Shepard, corrected and rk1",
                   [n for n, _ in DISORDER_CAMPAIGNS], [c1, c2, c3, c4], body)


def _study_maps(rows, figs, root):
    rs = rows["seed4_maps_3d"]
    red = reduce(rs, along="h_over_lambda", by=["estimator", "dx_over_h"], metric="l2")
    lines = {(label["estimator"], label["dx_over_h"], label.get("volume", "nominal")): line
             for label, line in _lines(red)}  # fmt: skip
    cells, trends = [], []
    for (est, dxh, vol), line in sorted(lines.items()):
        if est != "corrected" or ("standard", dxh, vol) not in lines:
            continue
        standard = {round(lv.x_requested, 12): lv for lv in lines[("standard", dxh, vol)].levels}
        for lv in rules.usable(line.levels):
            other = standard.get(round(lv.x_requested, 12))
            if other is None:
                continue
            ratio = rules.ratio_interval(rules.seed_map(lv), rules.seed_map(other))
            cells.append((f"Δx/h={dxh:g} h/λ={lv.x_requested:g} {vol}", ratio,
                          rules.side(ratio, 1.0, "below")))
    for (est, dxh, vol), line in sorted(lines.items()):
        fit = rules.fit_order(line.levels)
        claimed = "below" if est == "standard" else "above"
        trends.append((f"{est} Δx/h={dxh:g} {vol}", fit, rules.side(fit, 0.0, claimed)))
    c1 = Claim("maps_corrected_below_standard",
               "In 3D at high disorder (σ/Δx = 0.2) corrected SPH is more accurate than "
               "standard SPH over the whole (Δx/h, h/λ) map.",
               "every cell: the ratio corrected L2 / standard L2, paired by seed, has its 95% "
               "interval below 1")
    c1.verdict = rules.combine(v for _, _, v in cells)
    decided = {v: sum(1 for *_, w in cells if w == v) for v in
               (rules.CONFIRMED, rules.CONTRADICTED, rules.INCONCLUSIVE)}  # fmt: skip
    c1.evidence = (f"{len(cells)} cells: {decided[rules.CONFIRMED]} below 1, "
                   f"{decided[rules.CONTRADICTED]} above, {decided[rules.INCONCLUSIVE]} "
                   "undecided; largest ratio " + max((str(r) for _, r, _ in cells if r),
                                                     key=lambda s: float(s.split()[0]),
                                                     default="—"))  # fmt: skip
    c1.numbers = _numbers(cells)
    c2 = Claim("maps_trends",
               "At σ/Δx = 0.2 the standard error grows as h/λ falls at every Δx/h, while the "
               "corrected error falls.",
               "per Δx/h column, the order over all its h/λ levels: `standard`'s 95% interval "
               "below 0, `corrected`'s above 0")  # fmt: skip
    c2.verdict = rules.combine(v for _, _, v in trends)
    c2.evidence = _evidence(trends)
    c2.numbers = _numbers(trends)
    paths = error_map_figure([r for r in rs if r.get("volume", "nominal") == "nominal"],
                             figs / "s4_error_maps_3d", by="estimator")
    body = [_fig(paths[0], root, "Study 4: log10 L2 error over (Δx/h, h/λ) at σ/Δx = 0.2, 3D, "
                 "cubic spline, nominal volumes, mean over seeds")]  # fmt: skip
    return Section("Study 4 — 3D standard against corrected at high disorder",
                   ["seed4_maps_3d"], [c1, c2], body)




def _model_order(dim, p):
    """This report's disorder model: (σ/Δx)(Δx/h)^(d/2+1)/(kh) along Δx/h ∝ h^p."""
    return (dim / 2 + 1) * p - 1


def _study_coupled(rows, figs, root):
    table, body, fine, model = [], [], {}, []
    for sigma in (0.02, 0.2):
        for dim in (1, 3):
            series = []
            for name, (d, p) in COUPLED.items():
                if d != dim or name not in rows:
                    continue
                rs = [r for r in rows[name] if r["sigma_over_dx"] == sigma]
                if not rs:
                    continue
                red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
                for label, line in _lines(red):
                    est, vol = label["estimator"], label.get("volume", "nominal")
                    order = rules.fit_order(rules.finest(line.levels))
                    fine[(dim, sigma, p, est, vol)] = order
                    levels = rules.usable(line.levels)
                    dominated = rules.fit_order(rules.discretisation_limited(
                        line.levels, DISORDER_DOMINANCE))
                    if est == "standard":
                        expected = _model_order(dim, p)
                        model.append((f"{dim}D σ/Δx={sigma:g} p={p:.3g} {vol} (model "
                                       f"{expected:.2f})", dominated,
                                       rules.band(dominated, expected, 0.2)))  # fmt: skip
                    table.append([f"{dim}D", _fmt(sigma), f"{p:.3g}", est, vol, _o(order),
                                  _o(dominated) if est == "standard" else "—",
                                  f"{_model_order(dim, p):.2f}" if est == "standard" else "—",
                                  _fmt(levels[-1].dependents.get("dx_over_h", rs[0]["dx_over_h"])
                                       if levels else float("nan")),
                                  _fmt(levels[-1].mean) if levels else "—"])
                    if vol == "nominal" and (est == "standard" or p == 0.0):
                        label = f"{est}, p = {p:.3g}"
                        series.append({"label": label, "x": [lv.x for lv in levels],
                                       "y": [lv.mean for lv in levels], "style": "markers",
                                       "yerr": [lv.ci95 for lv in levels]})
                        if est == "standard":
                            series.append({"label": f"{label} model", "colour_of": label,
                                           "legend": False, "x": [lv.x for lv in levels],
                                           "y": _coupled_model(rs[0], levels), "style": "line",
                                           "linestyle": "--"})
            if series:
                paths = series_figure(series, figs / f"s5_coupled_{dim}d_sigma{sigma:g}",
                                      r"$h/\lambda$", r"$L_2$ error / $(A_0|\mathbf{k}|)$",
                                      title=f"{dim}D, σ/Δx = {sigma:g}; Δx/h = 0.9 (h/λ/0.1)^p")
                body.append(_fig(paths[0], root, f"Study 5: coupled refinement, {dim}D, σ/Δx = "
                                 f"{sigma:g}, nominal volumes (markers computed, 95% over "
                                 "seeds; dashed: this report's model, the Taylor smoothing "
                                 "error and C(σ/Δx)(Δx/h)^(d/2+1)/(kh) in quadrature)"))
    body.insert(0, _md_table(["dim", "σ/Δx", "p", "estimator", "volume", "finest-levels order",
                              "disorder-limited order", "model (d/2+1)p − 1", "Δx/h at finest",
                              "error at finest"], table))  # fmt: skip
    body.insert(1, "The model is this report's, not the slides': the standard estimate's "
                "disorder error in d dimensions behaves like (σ/Δx)(Δx/h)^(d/2+1)/(kh) "
                "(docs/asymptotics.md derives the coefficient), so along Δx/h ∝ h^p it goes "
                "as h^((d/2+1)p − 1): it converges only for p > 2/(d+2), 2/3 in 1D and 0.4 in "
                "3D. The slides' p = 1/10 would need p above that threshold; "
                + _threshold_text(fine))
    items_fixed = [(f"{d}D σ/Δx={s:g} {v}", o, rules.side(o, 0.0, "below"))
                   for (d, s, p, e, v), o in sorted(fine.items()) if p == 0 and e == "standard"]
    items_tenth = [(f"{d}D σ/Δx={s:g} {v}", o, rules.side(o, 0.0, "above"))
                   for (d, s, p, e, v), o in sorted(fine.items()) if p == 0.1 and e == "standard"]
    c1 = Claim("coupled_fixed_does_not_converge",
               "With Δx/h fixed, the standard estimate on a disordered lattice does not "
               "converge as h/λ falls.",
               "`standard` with p = 0, each σ/Δx, dimension and volume: the order over the "
               "finest levels has its 95% interval below 0")
    c2 = Claim("coupled_p010_restores_convergence",
               "Shrinking Δx/h with h as Δx/h ∝ (h/λ)^(1/10) restores convergence of the "
               "standard estimate.",
               "`standard` with p = 0.1, each σ/Δx, dimension and volume: the order over the "
               "finest levels has its 95% interval above 0")
    c3 = Claim("coupled_scaling_estimate",
               "(This report's model, not the slides'.) Along Δx/h ∝ (h/λ)^p the standard "
               "estimate's disorder error goes as h^((d/2+1)p − 1), so it converges only for "
               "p > 2/(d+2): 2/3 in 1D, 0.4 in 3D.",
               f"`standard`, every p, σ/Δx, dimension and volume with ≥ {rules.MIN_LEVELS} "
               f"disorder-limited levels (discretisation part ≥ {DISORDER_DOMINANCE:g}× the "
               "smoothing part): the order's 95% interval inside (d/2+1)p − 1 ± 0.2")
    for c, items in ((c1, items_fixed), (c2, items_tenth), (c3, model)):
        c.verdict = rules.combine(v for _, _, v in items)
        c.evidence = _evidence(items)
        c.numbers = _numbers(items)
    return Section("Study 5 — coupled refinement of Δx/h and h/λ", list(COUPLED),
                   [c1, c2, c3], body)


def _coupled_model(row, levels) -> list:
    """This report's model of a coupled line's `standard` error at each level: the leading
    Taylor smoothing error and the disorder term (lattice-sum coefficient) in quadrature."""
    kernel, dim = get_kernel(row["kernel"]), row["dim"]
    kh = 2 * math.pi * np.array([lv.x for lv in levels])
    dxh = np.array([lv.dependents.get("dx_over_h", row["dx_over_h"]) for lv in levels])
    random = disorder_error(kernel, dim, row["sigma_over_dx"], dxh, kh, lattice=True)
    return np.hypot(smoothing_error(kernel, dim, kh), random).tolist()


def _threshold_text(fine) -> str:
    """Where the measured finest-levels order of `standard` crosses 0, by interpolation in p."""
    parts = []
    for dim in (1, 3):
        for sigma in (0.02, 0.2):
            pts = sorted((p, o.value) for (d, s, p, e, v), o in fine.items()
                         if d == dim and s == sigma and e == "standard" and v == "nominal"
                         and o is not None)  # fmt: skip
            cross = [p0 + (p1 - p0) * (-o0) / (o1 - o0) for (p0, o0), (p1, o1) in
                     zip(pts, pts[1:], strict=False) if o0 < 0 <= o1]  # fmt: skip
            if cross:
                parts.append(f"{dim}D σ/Δx = {sigma:g}: measured order crosses 0 at p ≈ "
                             f"{cross[0]:.2f} (model {2 / (dim + 2):.2f})")
    return ("; ".join(parts) + ".") if parts else "the scan holds no crossing of order 0."


def _study_laplacian(rows, figs, root):
    rs = rows["seed6_laplacian_3d"]
    lines, table, series = {}, [], []
    for form in ("brookshaw", "corrected"):
        red = reduce(rs, along="h_over_lambda", by=["dx_over_h", "sigma_over_dx"],
                     metric=f"laplacian_{form}_l2")
        for label, line in _lines(red):
            h_over_dx = round(1 / label["dx_over_h"], 3)
            key = (form, label["sigma_over_dx"], h_over_dx, label.get("volume", "nominal"))
            lines[key] = line
            levels = rules.usable(line.levels)
            table.append([form, _fmt(key[1]), f"{h_over_dx:.2g}", key[3],
                          _o(rules.fit_order(rules.finest(line.levels))),
                          _fmt(levels[-1].mean) if levels else "—"])
            if key[3] == "nominal":
                name = f"{form}, h = {h_over_dx:.2g}Δx"
                series.append({"label": name if key[1] > 0 else f"{name}, lattice",
                               "colour_of": name, "legend": key[1] > 0,
                               "x": [lv.x for lv in levels], "y": [lv.mean for lv in levels],
                               "yerr": [lv.ci95 for lv in levels] if key[1] > 0 else None,
                               "style": "both" if key[1] > 0 else "line",
                               "linestyle": "-" if key[1] > 0 else ":"})
    paths = series_figure(series, figs / "s6_laplacian_3d", r"$h/\lambda$",
                          r"$L_2$ error of $\nabla^2 A$ / $(A_0|\mathbf{k}|^2)$",
                          title="σ/Δx = 0.1 (dotted: σ/Δx = 0), 3D, cubic spline")  # fmt: skip
    diverge, worse, converge = [], [], []
    for (form, sigma, hdx, vol), line in sorted(lines.items()):
        if sigma == 0:
            continue
        if form == "brookshaw":
            floor = lines.get((form, 0.0, hdx, vol))
            verdict_, nums = rules.grows_above_floor(line.levels, floor.levels if floor else [])
            diverge.append((f"h = {hdx:g}Δx {vol}: order {_o(nums['order'])}, finest / lattice"
                            f" {_o(nums['ratio'])}", None, verdict_))  # fmt: skip
            other = lines.get((form, sigma, 1.5, vol))
            if hdx == 1.0 and other is not None:
                a, b = rules.usable(line.levels), rules.usable(other.levels)
                ratio = rules.ratio_interval(rules.seed_map(a[-1]), rules.seed_map(b[-1]))
                worse.append((f"{vol}: h = Δx / h = 1.5Δx at finest", ratio,
                              rules.side(ratio, 1.0, "above")))
        else:
            fit = rules.fit_order(rules.finest(line.levels))
            converge.append((f"h = {hdx:g}Δx {vol}", fit, rules.side(fit, 0.0, "above")))
    c1 = Claim("brookshaw_fails_under_disorder",
               "The Brookshaw Laplacian (the popular form for viscous stress) does not "
               "converge on disordered particles.",
               "σ/Δx = 0.1, each h/Δx and volume: the order over the finest levels has its 95% "
               "interval below 0 *and* the error at the finest level is above 3× the same "
               "line's perfect-lattice error (95% over seeds) — the order alone cannot tell "
               "divergence from a lattice's cancellation dip followed by its floor")
    c2 = Claim("brookshaw_worse_with_fewer_neighbours",
               "Its error is larger with h = Δx than with h = 1.5Δx.",
               "σ/Δx = 0.1, finest h/λ, each volume: the ratio of the two errors, paired by "
               "seed, has its 95% interval above 1")
    c3 = Claim("corrected_laplacian_converges",
               "A consistency-corrected Laplacian keeps converging under the same disorder.",
               "σ/Δx = 0.1, each h/Δx and volume: the corrected Laplacian's order over the "
               "finest levels has its 95% interval above 0")
    for c, items in ((c1, diverge), (c2, worse), (c3, converge)):
        c.verdict = rules.combine(v for _, _, v in items)
        c.evidence = "; ".join(f"{t} → {v}" if o is None else f"{t}: {_o(o)} → {v}"
                               for t, o, v in items) or "no line to judge"
    body = [_md_table(["Laplacian", "σ/Δx", "h/Δx", "volume", "finest-levels order",
                       "error at finest"], table),
            _fig(paths[0], root, "Study 6: Laplacian error against h/λ at σ/Δx = 0.1 (95% "
                 "over seeds); dotted: the same form on the perfect lattice, the floor the "
                 "divergence rule compares with")]  # fmt: skip
    return Section("Study 6 — second derivatives", ["seed6_laplacian_3d"], [c1, c2, c3], body)


def _study_conservation(rows, figs, root):
    rs = rows["seed7_conservation_3d"]
    residual = {}
    for r in rs:
        key = (r["estimator"], r["sigma_over_dx"])
        residual[key] = max(residual.get(key, 0.0), r["metrics"].get("conservation", math.nan))
    red = reduce(rs, along="h_over_lambda", by=["estimator"], metric="l2")
    table, lines = [], {}
    for label, line in _lines(red):
        key = (label["estimator"], label["sigma_over_dx"], label.get("volume", "nominal"))
        lines[key] = line
        levels = rules.usable(line.levels)
        table.append([key[0], _fmt(key[1]), key[2], _o(rules.fit_order(rules.finest(
            line.levels))), _fmt(levels[-1].mean) if levels else "—",
            f"{residual[key[:2]]:.1e}"])  # fmt: skip
    sym = [v for (e, _), v in residual.items() if e == "symmetric"]
    others = [v for (e, s), v in residual.items() if e != "symmetric" and s > 0]
    c1 = Claim("symmetric_conserves",
               "The symmetric (“+”) form conserves momentum to round-off and the consistent "
               "(difference, corrected) forms do not. The first holds by the antisymmetry of "
               "∇W_ab, so this checks the code, not a claim about accuracy.",
               "conservation residual |Σ V_a ĝ_a| / Σ V_a |ĝ_a| ≤ 1e-12 for every `symmetric` "
               "case and > 1e-8 for every `difference` and `corrected` case under disorder",
               kind=VERIFICATION)  # fmt: skip
    c1.verdict = _verdict(max(sym) <= 1e-12 and min(others) > 1e-8 if sym and others else None)
    c1.evidence = (f"symmetric: largest {max(sym):.1e}; difference/corrected under disorder: "
                   f"smallest {min(others):.1e}") if sym and others else "no cases"
    items = []
    for (est, sigma, vol), line in sorted(lines.items()):
        corrected = lines.get(("corrected", sigma, vol))
        if est != "symmetric" or sigma != 0.2 or corrected is None:
            continue
        fit = rules.fit_order(rules.finest(line.levels))
        a, b = rules.usable(line.levels), rules.usable(corrected.levels)
        ratio = rules.ratio_interval(rules.seed_map(a[-1]), rules.seed_map(b[-1]))
        trend, far = rules.side(fit, 0.0, "below"), rules.side(ratio, 10.0, "above")
        both = rules.combine([trend, far])
        items.append((f"{vol}: order {_o(fit)}, finest symmetric / corrected {_o(ratio)}", None,
                      both))
    c2 = Claim("symmetric_is_a_bad_derivative",
               "…but it is a bad derivative: under disorder its gradient error does not "
               "converge, far above the corrected one.",
               "at σ/Δx = 0.2, each volume: `symmetric`'s order over the finest levels has its "
               "95% interval below 0, and its error at the finest h/λ over `corrected`'s, "
               "paired by seed, has its interval above 10")  # fmt: skip
    c2.verdict = rules.combine(v for _, _, v in items)
    c2.evidence = "; ".join(f"{t} → {v}" for t, _, v in items) or "no line to judge"
    paths = convergence_figure([r for r in rs if r["volume"] == "nominal"], figs,
                               along="h_over_lambda", by=["estimator"], panels="sigma_over_dx",
                               stem="s7_conservation_3d", slopes={0.2: (-1,)})
    body = [_md_table(["estimator", "σ/Δx", "volume", "finest-levels order",
                       "error at finest h/λ", "largest conservation residual"], table),
            _fig(paths[0], root, "Study 7: gradient error of the symmetric, difference and "
                 "corrected forms, nominal volumes (the triangle: the order −1 of an error "
                 "growing as 1/(kh))")]  # fmt: skip
    return Section("Study 7 — conservation against consistency", ["seed7_conservation_3d"],
                   [c1, c2], body)


STUDIES = (
    (("seed1_dx_1d", "seed1_dx_3d"), _study_uniform_dx),
    (("seed2_h_1d",), _study_uniform_h),
    (tuple(name for name, _ in DISORDER_CAMPAIGNS), _study_disorder),
    (("seed4_maps_3d",), _study_maps),
    (tuple(COUPLED), _study_coupled),
    (("seed6_laplacian_3d",), _study_laplacian),
    (("seed7_conservation_3d",), _study_conservation),
    (CAMPAIGNS_SCENES, study_scenes),
    (CAMPAIGNS_VARIABLE_H, study_variable_h),
    (CAMPAIGNS_STABILITY, study_stability),
    (CAMPAIGNS_ORDER, study_order),
    (CAMPAIGNS_GLASS, study_glass_vs_jitter),
    ((), study_tension),
    (CAMPAIGNS_PAIRING, study_pairing),
    (CAMPAIGNS_SHOCKS, study_shocks),
    (CAMPAIGNS_VISCOUS, study_viscous),
)
# studies that compute instead of reading a campaign, and their quick variants
QUICK_STUDIES = {study_tension: study_tension_quick}


# ------------------------------------------------------------------ running and writing
def run_report(out_dir, results_dir, comm, quick=False, log=None):
    """Run every study campaign over ``comm``, then (rank 0) write the report.

    Returns the claims as dicts on rank 0, None elsewhere.
    """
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
    # the tension section's dynamic runs are the report's largest computation outside a
    # campaign: shared over the ranks here, before only rank 0 goes on to write
    t0 = time.perf_counter()
    tension = tension_table(*(TENSION_QUICK if quick else (TENSION_KERNELS, TENSION_DX_OVER_H)),
                            comm=comm)  # fmt: skip
    tension_seconds = time.perf_counter() - t0
    if not root:
        return None
    suffix = "_quick" if quick else ""
    rows = {name: load_rows(results_dir / f"{name}{suffix}.h5")
            for names, _ in STUDIES for name in names}  # fmt: skip
    figs = out_dir / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    sections = [_theory_section(rows)]
    for names, fn in STUDIES:
        study = QUICK_STUDIES.get(fn, fn) if quick else fn
        extra = {"runs": tension, "seconds": tension_seconds} if fn is study_tension else {}
        sections.append(study({n: rows[n] for n in names}, figs, out_dir, **extra))
    _write(out_dir, sections, seconds, reused, quick, comm.Get_size())
    return [asdict(c) | {"study": s.title} for s in sections for c in s.claims]


CROSSCHECK = CAMPAIGNS.resolve().parent / "report" / "crosscheck.json"


def _crosscheck_claim(path=CROSSCHECK) -> Claim:
    """The external cross-check (``make crosscheck``), read from the JSON it wrote."""
    claim = Claim("pysph_crosscheck",
                  "sphstudy's standard, difference, Shepard and corrected gradients equal "
                  "PySPH's own equations (its VelocityGradient3D, KernelCorrection, "
                  "GradientCorrectionPreStep/GradientCorrection with the gate opened; Σ V A ∇W "
                  "and the Shepard gradient as minimal PySPH Equations), particle by particle, "
                  "on a disordered periodic 3D set.",
                  "max over particles and components of |sphstudy − PySPH| / max|ĝ| ≤ the "
                  "tolerance `make crosscheck` states, for all four, and its two controls "
                  "(PySPH's default gate, an open box) disagree; read from "
                  "`report/crosscheck.json`, which `make crosscheck` writes (not rerun by the "
                  "report: it builds PySPH in its own environment, ~7 minutes)",
                  kind=VERIFICATION)  # fmt: skip
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        claim.evidence = f"no {Path(path).name}: run `make crosscheck`"
        return claim
    worst = {e: v["max_rel_diff"] for e, v in data["estimators"].items()}
    claim.verdict = _verdict(bool(data.get("passed")) and all(
        v <= data["tolerance_rel"] for v in worst.values()))
    claim.numbers = {"max_rel_diff": worst, "tolerance": data["tolerance_rel"],
                     "particles": data["particles"], "pysph": data.get("pysph_version")}
    claim.evidence = (f"PySPH {data.get('pysph_version')}, {data['particles']} particles, "
                      f"σ/Δx = {data['set']['sigma_over_dx']:g}, h = "
                      f"{data['set']['h_over_dx']:g}Δx: largest relative difference "
                      + ", ".join(f"{e} {v:.1e}" for e, v in worst.items())
                      + f" (tolerance {data['tolerance_rel']:g})")  # fmt: skip
    return claim


def _theory_section(rows):
    return Section("Analysis and computation", list(rows), [_theory_claim(rows),
                                                           _crosscheck_claim()],
                   ["Every perfect-lattice case of every study is compared with the exact "
                    "prediction of `sphstudy theory` (finite lattice sums in real space, "
                    "Poisson sums where they converge)."])  # fmt: skip


def _write(out_dir, sections, seconds, reused, quick, ranks):
    claims = [c for s in sections for c in s.claims]
    try:
        # the code and the specs decide the numbers; the report's own files do not
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                     "--", "sphstudy", "campaigns"],
                                    capture_output=True, text=True, timeout=5,
                                    cwd=CAMPAIGNS.resolve().parent).stdout.strip())  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        dirty = False
    for c in claims:
        c.settle()
    checks = [(s, c) for s in sections for c in s.claims if c.kind == VERIFICATION]
    stated = [(s, c) for s in sections for c in s.claims if c.kind != VERIFICATION]

    def summary(pairs, verdicts):
        counts = {v: sum(c.verdict == v for _, c in pairs) for v in verdicts}
        return ", ".join(f"{n} {v}" for v, n in counts.items())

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
        f"Regenerate: `{command}`. sphstudy {__version__}, commit {checkout_commit()[:12]}"
        f"{' with local changes' if dirty else ''}, "
        f"{time.strftime('%Y-%m-%d')}; this invocation spent {sum(seconds.values()):.0f} s "
        f"running campaigns on {ranks} ranks"
        + (f" and reused {sum(reused.values())} cases already in its result files"
           if sum(reused.values()) else "") + f". Machine and libraries: {machine_text()} (the "
        "numbers of cases run now are this machine's; a reused case keeps the machine that "
        "made it, named by hostname in each result file).", "",
        "The report keeps two kinds of entry apart. A **verification** checks that the code "
        "computes what it should (the exact lattice sum, a conservation that holds by "
        "construction, the fallback bookkeeping): passing it tests no analysis. A **claim** is "
        "a statement of the slides or the literature (or, marked so, of this report's own "
        "analysis) that the numbers can confirm or contradict. A check or rule that found no "
        "instance to judge is *untested*, never passed.", "",
        f"**Claims: {summary(stated, CLAIM_VERDICTS)}** (of {len(stated)}). "
        f"**Verifications: {summary(checks, VERIFICATION_VERDICTS)}** (of {len(checks)}).", "",
        "### Claims", "",
        _md_table(["study", "claim", "verdict"],
                  [[s.title.split(" — ")[0], c.claim, f"**{c.verdict}**"] for s, c in stated]),
        "", "### Verifications", "",
        _md_table(["study", "check", "result"],
                  [[s.title.split(" — ")[0], c.claim, f"**{c.verdict}**"] for s, c in checks]),
        "",
        "Rules on fitted orders decide by intervals (`sphstudy/analysis/rules.py`): the order "
        "is the "
        "least-squares slope of ln e against ln x over the levels the rule names, fitted to "
        "the seed means, with a 95% interval whose half-width is the wider of t·(the slope's "
        "standard error from the residuals, n − 2 degrees of freedom) and t·(the spread of the "
        "slopes fitted to each seed alone, /√S). A claim is *confirmed* when the interval lies "
        "wholly on the claimed side of its threshold (or inside its band), *contradicted* when "
        f"wholly on the other, *inconclusive* when it straddles; a fit needs ≥ "
        f"{rules.MIN_LEVELS} levels. Ratios of two errors use the per-seed log ratios, paired "
        "by seed. *Smoothing-limited* levels: on a perfect lattice h/λ ≤ "
        "0.1 and smoothing error ≥ 10× discretisation error (both parts share the phase of "
        "cos k·x and add linearly, so a tenth can bias an order by 0.2); on disordered "
        "particles smoothing ≥ 3× discretisation (the parts are incoherent and add in "
        "quadrature: bias ≤ 0.1). *Discretisation-limited*: the reverse. *Finest levels*: the "
        f"finer half of a line's levels, and never fewer than {rules.MIN_LEVELS} (negative "
        "order: the error grows as h falls). Discretisation errors below 1e-11 (round-off) "
        "are not fitted.", "",
    ]  # fmt: skip
    for s in sections:
        source = ("Campaigns: " + ", ".join(f"`campaigns/{n}.toml` ({seconds.get(n, 0):.0f} s)"
                                            for n in s.campaigns) if s.campaigns
                  else f"Computed in the report's own run ({s.seconds:.0f} s), no campaign.")
        lines += [f"## {s.title}", "", source, ""]
        for c in s.claims:
            lines += [f"**{'Verification' if c.kind == VERIFICATION else 'Claim'}.** {c.claim}",
                      "", f"*Rule:* {c.rule}.", "",
                      f"**Verdict: {c.verdict}** — {c.evidence}.", ""]
        for block in s.body:
            lines += [block, ""]
    (out_dir / "REPORT.md").write_text("\n".join(lines).rstrip() + "\n")
    (out_dir / "verdicts.json").write_text(json.dumps(json_safe([asdict(c) for c in claims]),
                                                      indent=1))
