r"""The report's "Variable smoothing length" section: h forms, adaptive h and the grad-h terms.

``campaigns/variable_h.toml``: a lattice graded along x (spacing
:math:`\Delta x_0(1 + a\sin 2\pi x/L)`, a = 0.3 and 0.6) and the uniform lattice, perfect
and jittered, with h = η × the local spacing or adaptive
(:math:`h_a = \eta(m_a/\rho_a)^{1/d}`, Newton–Raphson on the density sum); every h form
for ``standard`` and ``corrected``, and ``standard_gradh`` (the standard gradient with
its grad-h terms) beside ``standard`` where h is adaptive.  ``timing = "separate"``:
each case has its own pass, so costs are per case and measured in the same run.

The rules were fixed before the campaign was first run:

* **∇h terms** (seed, after Hernquist 1993: dropping the terms in ∇h gives "errors of
  order 10%"): with adaptive h on the graded boxes, the relative change of the L2 error
  that the grad-h terms make, :math:`|L_2(\mathtt{standard})/L_2(\mathtt{standard\_gradh})
  - 1|`, lies within half a decade of 10% (in [0.0316, 0.316]) at the coarsest h/λ, for
  every amplitude, σ/Δx and kernel;
* **their cost** (seed, after Nelson & Papaloizou 1994: "about 10% CPU time"): the extra
  time of ``standard_gradh`` over ``standard``, over the work of the standard gradient
  with adaptive h (its pass and the h solve), lies within a factor 2 of 10% (in
  [0.05, 0.2]); both run in the pair-symmetric pass, so the difference is the grad-h sum
  alone.  Timed in the report's own run by :func:`sphstudy.bench.measure.run_graded` (best of 5,
  36³ graded at a = 0.6, cubic), because the campaign's one-shot case timings spread
  from −9% to +16% between two runs; their median is shown beside it;
* **verification** — on the perfect uniform lattice the adaptive h is one value to
  round-off, so the four h forms give the same L2 to 1e-12 (relative) and the solve's
  residual is below 1e-12.  This checks the solve and the forms, it does not test a claim.
"""

from __future__ import annotations

import math
import statistics

from sphstudy.analysis.plots import series_figure
from sphstudy.analysis.reduce import least_squares_order
from sphstudy.bench.measure import run_graded
from sphstudy.core.estimators import H_FORMS
from sphstudy.report.claims import VERIFICATION, Claim, Section, figure_link, fmt, md_table, verdict

__all__ = ["CAMPAIGNS", "study_variable_h"]

CAMPAIGNS = ("variable_h",)
ORDER_OF_TEN_PERCENT = (0.1 / math.sqrt(10), 0.1 * math.sqrt(10))
COST_BAND = (0.05, 0.2)
UNIFORM_TOLERANCE = 1e-12
COST_REPEAT = 5
# the timed set of the cost claim: the campaign's finest graded box at its larger amplitude
COST_BOX = {"n": 36, "dx_over_h": 0.8, "kernel": "cubic", "sigma_over_dx": 0.0, "grading": 0.6}


def _key(r):
    return (r["scene"], r["grading"], r["sigma_over_dx"], r["kernel"], r["h_rule"], r["h_form"],
            r["estimator"])  # fmt: skip


def _lines(rows):
    """``{(scene, a, σ, kernel, h rule, h form, estimator): [rows by decreasing h/λ]}``."""
    out = {}
    for r in rows:
        out.setdefault(_key(r), []).append(r)
    return {k: sorted(v, key=lambda r: -r["realised"]["h_over_lambda"]) for k, v in out.items()}


def _order(line):
    half = line[len(line) // 2:] if len(line) >= 4 else line[-2:]
    return least_squares_order([r["realised"]["h_over_lambda"] for r in half],
                               [r["metrics"]["l2"] for r in half]).order


def _matched(line, other, finest=None):
    """``(row, other's row)`` at every h/λ both lines hold (decreasing h/λ; the last
    ``finest`` of them if given)."""
    theirs = {r["h_over_lambda"]: r for r in other or []}
    out = [(r, theirs[r["h_over_lambda"]]) for r in line if r["h_over_lambda"] in theirs]
    return out if finest is None else out[-finest:]


def _pairs(lines):
    """(graded adaptive gather ``standard`` line, its ``standard_gradh`` line) per set."""
    for key, line in lines.items():
        scene, a, sigma, kernel, rule, form, est = key
        if scene == "graded" and rule == "adaptive" and est == "standard" and form == "gather":
            other = lines.get((scene, a, sigma, kernel, rule, form, "standard_gradh"))
            if other:
                yield key, line, other


def _gradh_effect_claim(lines):
    lo, hi = ORDER_OF_TEN_PERCENT
    c = Claim("gradh_terms_order_10_percent",
              "When h = h(x) the gradient picks up terms in ∇h that fixed-h estimates drop; "
              "dropping them gives errors of order 10% (Hernquist 1993).",
              f"adaptive h on the graded boxes: |L2(standard)/L2(standard_gradh) − 1| at the "
              f"coarsest h/λ within half a decade of 10% ([{lo:.4f}, {hi:.4f}]), every "
              "amplitude, σ/Δx and kernel")
    change = {}
    finest = {}
    for (_, a, sigma, kernel, *_), std, gradh in _pairs(lines):
        change[a, sigma, kernel] = abs(std[0]["metrics"]["l2"] / gradh[0]["metrics"]["l2"] - 1)
        finest[a, sigma, kernel] = abs(std[-1]["metrics"]["l2"] / gradh[-1]["metrics"]["l2"] - 1)
    if not change:
        return c
    inside = [lo <= v <= hi for v in change.values()]
    c.verdict = verdict(all(inside))
    c.numbers = {f"{k}_a{a:g}_sigma{s:g}": v for (a, s, k), v in change.items()}
    c.evidence = (f"{sum(inside)} of {len(change)} within the band; relative change at the "
                  "coarsest (finest) h/λ: " + ", ".join(
                      f"a={a:g} σ/Δx={s:g} {k}: {v:.2%} ({finest[a, s, k]:.2%})"
                      for (a, s, k), v in sorted(change.items())))
    return c


def _extra_cost(std_row, gradh_row):
    t_std = std_row["timings"]["estimators"]
    t_gradh = gradh_row["timings"]["estimators"]
    return (t_gradh - t_std) / (t_std + std_row["timings"].get("smoothing", 0.0))


def _gradh_cost_claim(lines, timing):
    lo, hi = COST_BAND
    c = Claim("gradh_terms_cost_10_percent",
              "Correcting for the ∇h terms costs about 10% more CPU time (Nelson & Papaloizou "
              "1994).",
              f"extra time of `standard_gradh` over `standard` (the same pass, one more sum), "
              f"over the standard gradient's work with adaptive h (its pass + the h solve), "
              f"in [{lo:g}, {hi:g}] (about 10%, within a factor 2); timed best of "
              f"{COST_REPEAT} in this run (`{timing['command']}`)")
    a = timing["adaptive"]
    extra = (a["gradh_seconds"] - a["standard_seconds"]) / (a["standard_seconds"]
                                                            + a["solve_seconds"])
    pass_only = a["gradh_seconds"] / a["standard_seconds"] - 1
    costs = [_extra_cost(s, g) for _, std, gradh in _pairs(lines)
             for s, g in _matched(std, gradh, finest=2)]
    c.verdict = verdict(lo <= extra <= hi)
    c.numbers = {"extra": extra, "extra_pass_only": pass_only,
                 "solve_seconds": a["solve_seconds"], "standard_seconds": a["standard_seconds"],
                 "gradh_seconds": a["gradh_seconds"]}
    c.evidence = (f"{extra:.1%} (standard {a['standard_seconds']:.3f} s, standard_gradh "
                  f"{a['gradh_seconds']:.3f} s, solve {a['solve_seconds']:.3f} s); against the "
                  f"standard pass alone, without the solve: {pass_only:.1%}")
    if costs:
        c.evidence += (f"; the campaign's one-shot case timings (graded adaptive, two finest "
                       f"h/λ): median {statistics.median(costs):.1%} of pass + solve over "
                       f"{len(costs)} cases, range {min(costs):.1%} to {max(costs):.1%}")
    return c


def _uniform_check(lines):
    c = Claim("adaptive_uniform_lattice",
              "On the perfect uniform lattice the adaptive h is one value and "
              "every h form gives the gather form's error.",
              f"σ/Δx = 0, lattice, adaptive: L2 of each form / L2 of gather − 1 within "
              f"±{UNIFORM_TOLERANCE:g}, h_max/h_min − 1 and the solve's residual below "
              f"{UNIFORM_TOLERANCE:g}, every kernel, estimator and h/λ", kind=VERIFICATION)
    worst_form, worst_h, worst_residual, checked = 0.0, 0.0, 0.0, 0
    for (scene, a, sigma, kernel, rule, _, est), line in lines.items():
        if scene != "lattice" or sigma != 0.0 or rule != "adaptive":
            continue
        gather = lines.get((scene, a, sigma, kernel, rule, "gather", est))
        for r, g in _matched(line, gather):
            m = r["metrics"]
            worst_form = max(worst_form, abs(m["l2"] / g["metrics"]["l2"] - 1))
            worst_h = max(worst_h, m["adaptive_h_max_over_h0"] / m["adaptive_h_min_over_h0"] - 1)
            worst_residual = max(worst_residual, m["adaptive_residual_max"])
            checked += 1
    ok = max(worst_form, worst_h, worst_residual) <= UNIFORM_TOLERANCE
    c.verdict = verdict(ok if checked else None)
    c.evidence = (f"{checked} cases: largest form difference {worst_form:.1e}, h spread "
                  f"{worst_h:.1e}, residual {worst_residual:.1e}")
    return c


def _error_table(lines, kernel):
    head = ["scene", "a", "σ/Δx", "h rule", "estimator"] + [f"{f}" for f in H_FORMS] + [
        "order (gather)"]
    body = []
    seen = sorted({k[:3] + k[4:5] + k[6:] for k in lines if k[3] == kernel},
                  key=lambda k: (k[0] != "graded", k[1] or 0, k[2], k[3], k[4]))
    for scene, a, sigma, rule, est in seen:
        cells = []
        for form in H_FORMS:
            line = lines.get((scene, a, sigma, kernel, rule, form, est))
            cells.append(fmt(line[-1]["metrics"]["l2"]) if line else "—")
        gather = lines.get((scene, a, sigma, kernel, rule, "gather", est))
        body.append([scene, fmt(a) if a is not None else "—", fmt(sigma), rule, f"`{est}`"]
                    + cells + [fmt(_order(gather)) if gather else "—"])  # fmt: skip
    return md_table(head, body)


def _cost_table(lines):
    """Median estimator time of each form over gather's, same set and estimator (graded)."""
    ratios = {}
    for (scene, a, sigma, kernel, rule, form, est), line in lines.items():
        gather = lines.get((scene, a, sigma, kernel, rule, "gather", est))
        if scene != "graded" or not gather or est == "standard_gradh":
            continue
        for r, g in _matched(line, gather, finest=2):
            ratios.setdefault((est, form), []).append(
                r["timings"]["estimators"] / g["timings"]["estimators"])
    head = ["estimator"] + list(H_FORMS)
    body = []
    for est in ("standard", "corrected"):
        body.append([f"`{est}`"] + [fmt(statistics.median(ratios[est, f]), 3)
                                    if (est, f) in ratios else "—" for f in H_FORMS])
    return md_table(head, body)


def _solve_table(lines, kernel):
    head = ["scene", "a", "σ/Δx", "Newton steps mean", "max", "worst residual", "h/h₀ min",
            "max", "Ω min", "max", "solve s", "standard pass s"]
    body = []
    for (scene, a, sigma, k, rule, form, est), line in sorted(
            lines.items(), key=lambda kv: (kv[0][0] != "graded", kv[0][1] or 0, kv[0][2])):
        if k != kernel or rule != "adaptive" or form != "gather" or est != "standard":
            continue
        r = line[-1]
        m = r["metrics"]
        body.append([scene, fmt(a) if a is not None else "—", fmt(sigma),
                     fmt(m["adaptive_iterations_mean"], 3), str(m["adaptive_iterations_max"]),
                     fmt(m["adaptive_residual_max"], 2), fmt(m["adaptive_h_min_over_h0"], 4),
                     fmt(m["adaptive_h_max_over_h0"], 4), fmt(m["adaptive_omega_min"], 4),
                     fmt(m["adaptive_omega_max"], 4), fmt(r["timings"]["smoothing"], 3),
                     fmt(r["timings"]["estimators"], 3)])  # fmt: skip
    return md_table(head, body)


def _figures(lines, figs, root, kernel):
    out = []
    for est in ("standard", "corrected"):
        series = []
        for form in H_FORMS:
            line = lines.get(("graded", 0.6, 0.0, kernel, "scene", form, est))
            if line:
                series.append({"label": form, "x": [r["realised"]["h_over_lambda"] for r in line],
                               "y": [r["metrics"]["l2"] for r in line]})
        if series:
            paths = series_figure(series, figs / f"variable_h_forms_{est}", "h/λ",
                                  "L2 / (A₀|k|)", title=f"{est}, graded a = 0.6, σ/Δx = 0, "
                                  f"{kernel}, h = η × local spacing")  # fmt: skip
            out.append(figure_link(paths[0], root, f"Variable h: `{est}` error against h/λ "
                                   "for each h form on the graded lattice (a = 0.6)"))
    series = []
    for a in (0.3, 0.6):
        for sigma in (0.0, 0.1):
            for est, hollow in (("standard", False), ("standard_gradh", True)):
                line = lines.get(("graded", a, sigma, kernel, "adaptive", "gather", est))
                if line:
                    series.append({"label": f"{est} a={a:g} σ/Δx={sigma:g}", "hollow": hollow,
                                   "x": [r["realised"]["h_over_lambda"] for r in line],
                                   "y": [r["metrics"]["l2"] for r in line]})
    if series:
        paths = series_figure(series, figs / "variable_h_gradh", "h/λ", "L2 / (A₀|k|)",
                              title=f"adaptive h, graded, {kernel}: without and with ∇h terms")
        out.append(figure_link(paths[0], root, "Variable h: the standard gradient without "
                               "(filled) and with (hollow) its grad-h terms, adaptive h"))
    return out


def study_variable_h(rows, figs, root):
    """The Variable smoothing length section from the rows of ``campaigns/variable_h.toml``."""
    lines = _lines(rows["variable_h"])
    kernel = "cubic"
    timing = run_graded(**COST_BOX, repeat=COST_REPEAT)
    claims = [_gradh_effect_claim(lines), _gradh_cost_claim(lines, timing),
              _uniform_check(lines)]
    body = [f"L2 errors at the finest h/λ (units of A₀|k|, {kernel}) for each h form, and the "
            "finest-half order of the gather form; `a` is the grading amplitude, the h rule "
            "`scene` is η × the local spacing:\n\n" + _error_table(lines, kernel),
            "Cost of each h form: estimator time over the gather form's on the same set and "
            "estimator (median over the graded cases at the two finest h/λ; "
            "`timing = \"separate\"`, so each case has its own pass; the pair-symmetric pass "
            "serves `standard`, the general pass `corrected`):\n\n" + _cost_table(lines),
            f"The adaptive solve at the finest h/λ ({kernel}; Newton–Raphson with bisection "
            "fallback to a relative change of h below `h_tolerance`):\n\n"
            + _solve_table(lines, kernel)]
    body += _figures(lines, figs, root, kernel)
    return Section("Variable smoothing length — h forms, adaptive h and the grad-h terms",
                   list(CAMPAIGNS), claims, body)
