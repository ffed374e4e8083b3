r"""The report's "Scenes" section: the lattice against a free surface, and the boundary claim.

``campaigns/scenes.toml``: standard, corrected and rk1 gradients at Δx/h = 0.5 on the
perfect and jittered lattice and on a free-surface slab (vacuum beyond both z-faces),
error against h/λ.  On the slab each case also records its error in the *interior*
(farther than κh from a face: a full support) and in the *surface layer* (within κh:
a truncated support), and its error profile against the distance from the face.

The rules were fixed before the campaign was first run:

* **boundary claim** (seed: corrected kernels "give better approximations near
  boundaries"): at every h/λ, σ/Δx and kernel, the surface-layer L2 of ``corrected``
  and of ``rk1`` is below half that of ``standard``;
* **truncation** (a consequence the slides imply: a cut support leaves
  :math:`\sum_b V_b A_b\nabla W_{ab} \approx A_a\,O(1/h)` of its zeroth moment, so the
  standard error in units of A₀|k| grows as 1/(kh)): the finest-half order of
  ``standard``'s surface-layer L2 is negative for every kernel and σ/Δx;
* **verification** — the slab's interior is the lattice: on the perfect lattice
  (σ = 0) interior particles have the periodic lattice's full neighbourhood and the
  wave depends on x alone, so the interior L2 equals the lattice scene's to 1e-10
  (relative), every estimator, kernel and h/λ.  This checks the scene's geometry,
  it does not test a claim.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from sphstudy.analysis import rules
from sphstudy.analysis.plots import series_figure
from sphstudy.analysis.reduce import reduce
from sphstudy.report.claims import VERIFICATION, Claim, Section, figure_link, fmt, md_table, verdict

__all__ = ["CAMPAIGNS", "study_scenes"]

CAMPAIGNS = ("scenes",)
BOUNDARY_FACTOR = 0.5
INTERIOR_TOLERANCE = 1e-10
CORRECTED = ("corrected", "rk1")
STATISTICS = (("zeroth_moment_median", "|ΣV∇W|h median"), ("zeroth_moment_p99", "p99"),
              ("matrix_deviation_median", "‖M−I‖ median"), ("matrix_deviation_p99", "p99"),
              ("nn_distance_p01", "r_nn/Δx p01"), ("nn_distance_median", "median"))


def _key(r):
    return (r["scene"], r["sigma_over_dx"], r["kernel"], r["estimator"])


def _seed_means(rows):
    """One row per case but the seed: its metrics the mean over the seeds (lists, such as
    the error profile, element by element); a single seed is left as it is."""
    groups = {}
    for r in rows:
        groups.setdefault((*_key(r), r["h_over_lambda"]), []).append(r)
    out = []
    for group in groups.values():
        if len(group) == 1:
            out.append(group[0])
            continue
        mean = copy.deepcopy(group[0])
        for name, value in group[0]["metrics"].items():
            values = [g["metrics"].get(name) for g in group]
            if isinstance(value, (int, float)) and all(isinstance(v, (int, float))
                                                       for v in values):  # fmt: skip
                mean["metrics"][name] = float(np.mean(values))
            elif isinstance(value, list) and all(isinstance(v, list) and len(v) == len(value)
                                                 for v in values):  # fmt: skip
                mean["metrics"][name] = np.mean(np.array(values, dtype=float), axis=0).tolist()
        mean["seeds"] = len(group)
        out.append(mean)
    return out


def _group(rows):
    """``{(scene, σ, kernel, estimator): [rows by decreasing h/λ]}``."""
    out = {}
    for r in rows:
        out.setdefault(_key(r), []).append(r)
    return {k: sorted(v, key=lambda r: -r["realised"]["h_over_lambda"]) for k, v in out.items()}


def _lines(rows):
    """:func:`_group` of the seed means (:func:`_seed_means`): one row per h/λ."""
    return _group(_seed_means(rows))


def _order(rows, metric):
    """The finest-levels order of a line's rows (every seed) with its 95% interval, as the
    report's rules fit it (:func:`sphstudy.analysis.rules.fit_order`); None with too few levels."""
    red = reduce(rows, along="h_over_lambda", by=[], metric=metric, theory=False)
    return rules.fit_order(rules.finest(red.blocks[0].lines[0].levels))


def _boundary_claim(lines):
    c = Claim("corrected_better_at_surface",
              "Corrected kernels give better approximations near boundaries: at a free "
              "surface, where the support is cut, the corrected gradients stay accurate.",
              f"at every h/λ, σ/Δx and kernel of the free-surface slab, the surface-layer L2 "
              f"of `corrected` and of `rk1` is below {BOUNDARY_FACTOR:g}× that of `standard`")
    ratios = {}  # (estimator, kernel, σ, realised h/λ) → surface L2 / standard's
    for (scene, sigma, kernel, est), line in lines.items():
        if scene != "free_surface" or est not in CORRECTED:
            continue
        standard = {r["h_over_lambda"]: r for r in lines[(scene, sigma, kernel, "standard")]}
        for r in line:
            ratios[est, kernel, sigma, r["realised"]["h_over_lambda"]] = (
                r["metrics"]["l2_surface"]
                / standard[r["h_over_lambda"]]["metrics"]["l2_surface"])
    if not ratios:
        return c
    (est, kernel, sigma, h_lambda), worst = max(ratios.items(), key=lambda kv: kv[1])
    passing = sum(v < BOUNDARY_FACTOR for v in ratios.values())
    finest = min(k[3] for k in ratios)
    at_finest = [v for k, v in ratios.items() if k[3] == finest]
    c.verdict = verdict(worst < BOUNDARY_FACTOR)
    c.numbers = {"comparisons": len(ratios), "below_factor": passing, "largest_ratio": worst,
                 "largest_at_finest": max(at_finest)}
    c.evidence = (f"{passing} of {len(ratios)} comparisons below {BOUNDARY_FACTOR:g}; every "
                  f"ratio below {max(ratios.values()):.3g}, the largest for `{est}` ({kernel}, "
                  f"σ/Δx = {sigma:g}) at h/λ = {h_lambda:.3g}; at the finest h/λ = {finest:.3g} "
                  f"the largest ratio is {max(at_finest):.3g}")
    return c


def _truncation_claim(raw):
    c = Claim("standard_diverges_at_surface",
              "Near a free surface the standard estimate does not converge: the cut support "
              "leaves an error that grows as h falls (of order 1/(kh)).",
              "for every kernel and σ/Δx, the order of `standard`'s surface-layer L2 against "
              "h/λ over the finest levels has its 95% interval below 0")
    fits = {(sigma, kernel): _order(line, "l2_surface")
            for (scene, sigma, kernel, est), line in raw.items()
            if scene == "free_surface" and est == "standard"}  # fmt: skip
    c.verdict = rules.combine(rules.side(o, 0.0, "below") for o in fits.values())
    c.numbers = {f"{k}_sigma{s:g}": o.value if o else math.nan for (s, k), o in fits.items()}
    c.evidence = ", ".join(f"{k} σ/Δx={s:g}: {o if o else '—'}"
                           for (s, k), o in sorted(fits.items()))
    return c


def _interior_check(lines):
    c = Claim("slab_interior_is_lattice",
              "Farther than κh from its faces the perfect-lattice slab is the "
              "periodic lattice.",
              f"at σ/Δx = 0: interior L2 of the slab / L2 of the lattice scene − 1 within "
              f"±{INTERIOR_TOLERANCE:g}, every estimator, kernel and h/λ", kind=VERIFICATION)
    worst, checked = 0.0, 0
    for (scene, sigma, kernel, est), line in lines.items():
        if scene != "free_surface" or sigma != 0.0 or ("lattice", 0.0, kernel, est) not in lines:
            continue
        lattice = {r["h_over_lambda"]: r for r in lines[("lattice", 0.0, kernel, est)]}
        for r in line:
            ref = lattice[r["h_over_lambda"]]["metrics"]["l2"]
            worst = max(worst, abs(r["metrics"]["l2_interior"] / ref - 1.0))
            checked += 1
    c.verdict = verdict(worst <= INTERIOR_TOLERANCE if checked else None)
    c.evidence = f"{checked} comparisons, largest relative difference {worst:.1e}"
    return c


def _tables(lines, raw):
    head = ["scene", "σ/Δx", "kernel", "estimator", "L2 (all)", "interior", "surface layer",
            "order (all)", "order (surface)"]
    body = []
    for (scene, sigma, kernel, est), line in sorted(lines.items()):
        m = line[-1]["metrics"]
        orders = [_order(raw[(scene, sigma, kernel, est)], metric) for metric in
                  ("l2", "l2_surface")[:2 if scene == "free_surface" else 1]]  # fmt: skip
        body.append([scene, fmt(sigma), kernel, est, fmt(m["l2"]), fmt(m.get("l2_interior")),
                     fmt(m.get("l2_surface"))] + [str(o) if o else "—" for o in orders]
                    + ([] if scene == "free_surface" else ["—"]))
    errors = md_table(head, body)
    stats = []
    for (scene, sigma, kernel, est), line in sorted(lines.items()):
        if est != "standard":  # the statistics belong to the particle set and kernel
            continue
        m = line[-1]["metrics"]
        stats.append([scene, fmt(sigma), kernel] + [fmt(m.get(k), 2) for k, _ in STATISTICS])
    disorder = md_table(["scene", "σ/Δx", "kernel"] + [label for _, label in STATISTICS], stats)
    return errors, disorder


def _figures(lines, rows, figs, root):
    out = []
    kernel = "cubic"
    for est in ("standard", "corrected", "rk1"):
        series = []
        for sigma in (0.0, 0.2):
            lattice = lines.get(("lattice", sigma, kernel, est))
            slab = lines.get(("free_surface", sigma, kernel, est))
            if not lattice or not slab:
                continue
            x = [r["realised"]["h_over_lambda"] for r in lattice]
            series.append({"label": f"lattice σ/Δx={sigma:g}", "x": x,
                           "y": [r["metrics"]["l2"] for r in lattice]})
            xs = [r["realised"]["h_over_lambda"] for r in slab]
            series.append({"label": f"slab interior σ/Δx={sigma:g}", "x": xs, "hollow": True,
                           "y": [r["metrics"]["l2_interior"] for r in slab]})
            series.append({"label": f"slab surface σ/Δx={sigma:g}", "x": xs,
                           "y": [r["metrics"]["l2_surface"] for r in slab]})
        if series:
            paths = series_figure(series, figs / f"scenes_{est}", "h/λ", "L2 / (A₀|k|)",
                                  title=f"{est}, {kernel}, Δx/h = 0.5")
            out.append(figure_link(paths[0], root, f"Scenes: `{est}` gradient error against "
                                   "h/λ on the lattice and on the free-surface slab (cubic; "
                                   "at σ/Δx = 0 the lattice's line lies under the slab "
                                   "interior's)"))
    # the error profile against the distance from the face, at the middle h/λ
    series = []
    for est in ("standard", "corrected", "rk1"):
        slab = lines.get(("free_surface", 0.05, kernel, est))
        if not slab:
            continue
        r = slab[len(slab) // 2]
        edges = r["geometry"]["profile_edges_over_h"]
        centres = [(a + b) / 2 for a, b in zip(edges[:-1], edges[1:], strict=True)]
        series.append({"label": est, "x": centres, "y": r["metrics"]["profile_l2"]})
    if series:
        h_lambda = r["realised"]["h_over_lambda"]
        paths = series_figure(series, figs / "scenes_profile", "distance from the face / h",
                              "L2 / (A₀|k|)", invert_x=False, log_x=False,
                              title=f"slab, σ/Δx = 0.05, h/λ = {h_lambda:.3g}, {kernel}")
        out.append(figure_link(paths[0], root, "Scenes: gradient error against the distance "
                               "from the free surface (bins of h/2; κh = 2h is the layer)"))
    return out


def study_scenes(rows, figs, root):
    """The Scenes section from the rows of ``campaigns/scenes.toml``."""
    rs = rows["scenes"]
    lines, raw = _lines(rs), _group(rs)
    boundary = _boundary_claim(lines)
    truncation = _truncation_claim(raw)
    interior = _interior_check(lines)
    errors, disorder = _tables(lines, raw)
    body = ["L2 errors at the finest h/λ (units of A₀|k|) and finest-levels orders with their "
            "95% intervals (every seed, as the claims fit them); the surface "
            "layer is the particles within κh of a face, the interior the rest:\n\n" + errors,
            "Disorder statistics of each particle set at the finest h/λ (no test field: "
            "zeroth-moment residual |Σ_b V_b ∇W_ab| h_a, correction-matrix deviation ‖M_a − I‖_F, "
            "nearest-neighbour distance over Δx; percentiles over the particles, read off "
            "1/100-decade histograms):\n\n" + disorder]
    body += _figures(lines, rs, figs, root)
    return Section("Scenes — a free surface beside the lattice", list(CAMPAIGNS),
                   [boundary, truncation, interior], body)
