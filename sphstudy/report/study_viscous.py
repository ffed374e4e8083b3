r"""The report's "Viscous flows" section (issue 36): the seed's viscous-operator claims measured.

The seed ends its accuracy story with flows: Graham & Hughes (2007)'s error against 1/h at
h = Δx and h = 1.5Δx, and Basa, Quinlan & Lastiwka (2008)'s first-order-consistent method
beside the uncorrected one; its slide on second derivatives says why it matters (the
Brookshaw / Morris form relies on :math:`\nabla W_{ab} \parallel \mathbf x_{ab}`, which a
corrected kernel breaks).  Two benchmarks with exact references, each run with the viscous
operators of :mod:`sphstudy.dynamics.viscous` (``morris``, ``monaghan``, ``corrected`` — the
corrected Laplacian of each velocity component, exact for quadratics):

* **plane Poiseuille flow** (``campaigns/viscous_poiseuille_{morris,corrected}.toml``,
  :mod:`sphstudy.scenes.poiseuille`): Morris et al. (1997)'s channel at Re = 0.0125 from
  rest between Adami walls, to 0.4 L²/ν, n = 10 … 40 across, h = 1.3Δx; error
  ``channel_l2`` against the exact transient series;
* **the Taylor–Green vortex** (``campaigns/viscous_tgv_transport_{morris,monaghan,
  corrected}.toml``, :mod:`sphstudy.scenes.vortex`): Re = 100 with the transport velocity of
  Adami, Hu & Adams (2013) (p_b = ρ₀c₀², the density summed) to t = 1, the decay rate fitted
  over [0.5, 1], at h = Δx and h = 1.5Δx for the same h (h/λ = 1/16 … 1/32); the lines read
  here start jittered (σ/Δx = 0.1, seed 0; the campaigns also run the lattice start, shown in
  docs/dynamics.md); error ``velocity_l2`` over the exact RMS speed, and the decay rate
  against the exact 8π²ν;
* **the lid-driven cavity** (``campaigns/viscous_cavity_{morris,corrected}.toml``,
  :mod:`sphstudy.scenes.cavity`): Re = 100 from rest to the scene's steady rule, n = 30 and
  50, h = 1.3Δx; error ``ghia_rms``, the RMS deviation (units of U) of the window-averaged
  centrelines from Ghia, Ghia & Shin (1982)'s 30 interior points.  **This line was added
  after the 50² runs of docs/dynamics.md had been seen** (corrected/Morris 1.31 in this
  metric), and is said here for that reason; its rule is the channel's, unchanged.  The
  kinetic energy against time (the Basa et al. 2008 figure) has no tabulated reference, so
  it is shown (``tools/cavity_profiles.py``), not judged.

**A vortex line decides only where it is the Taylor–Green flow**: where every level's decay
rate is within 20% of the exact 8π²ν.  Without the transport velocity the weakly
compressible vortex's particles leave the lattice and clump, and it decays two to five times
too fast (the plain campaigns ``viscous_tgv_{morris,monaghan,corrected}``, Re = 100 to
t = 0.5 from the lattice: every line failed this guard); an operator's error on such a run
measures the clumping, not the operator.  This guard was added after a first look at the
Morris vortex campaign, before the other operators' vortex runs, and is said here for that
reason.  **The vortex lines moved to the transport-velocity campaigns after those had been
run and seen** (the plain lines deciding nothing, as this note had announced), and to their
jittered start after their lattice start had been seen to fail the guard at h = Δx (bursts
of rearrangement, up to 1.30× the exact rate) and at h = 1.5Δx where n/2 is odd (a lattice
row on each separatrix, 1.6×): said here for that reason; the guard and every rule below
are unchanged.

Every run is deterministic (a lattice, or a jitter of fixed seed): a "line" (one benchmark,
one operator, one h/Δx) has one value per level, and a ratio of two lines at a level is a
number, not an estimate. So the comparisons below are point comparisons at **every common
level**: below 1 at each → confirmed, above 1 at each → contradicted, otherwise
inconclusive — the strictest member of the family {finest level, finer half, every level},
whose other two verdicts are shown beside it to say where a sign changes (a ratio below 1
everywhere is below 1 on every subset, so the family cannot confirm what every level does
not). Two lines are compared only on the same levels (h/λ, Δx/h and kernel alike); a line
with a run that did not end ok, or whose levels differ from its partner's, decides nothing
and says why. The rules were fixed before the campaigns were first run (the cavity's line:
above):

* **the corrected operator is more accurate than Morris's** (claim; Basa et al. 2008, the
  seed's "accuracy of viscous flow models"): on a benchmark line (Poiseuille; the vortex at
  h = Δx; at h = 1.5Δx; the cavity), the corrected error over Morris's below 1 at every
  common level → confirmed; above 1 at every one → contradicted; otherwise inconclusive.
  The claim: confirmed when every decided line confirms, contradicted when every decided
  line contradicts, inconclusive when they disagree (the evidence names each line's verdict
  and how many lines decided);
* **more neighbours at the same h lower the error** (claim; our reading of the seed's Graham
  & Hughes figure, error against 1/h at h = Δx and h = 1.5Δx): per operator, the vortex's
  error at h = 1.5Δx over that at h = Δx at the same h/λ, judged by the same family and the
  same combination over the operators;
* **the corrected operator converges to the exact channel flow** (verification): the
  observed order of its Poiseuille error over all levels has its 95% interval (the fit's
  residual: the data are deterministic) above 1;
* **Morris's operator conserves momentum** (verification): its vortex runs' momentum change
  at most 1e-13 of Σm|v| at every level (pair-antisymmetric; the corrected operator is not,
  and its figure is shown beside it);
* orders with their intervals, the decay rates and each case's core-seconds are tables
  (no verdict).
"""

from __future__ import annotations

import math

from sphstudy.analysis import rules
from sphstudy.analysis.plots import series_figure
from sphstudy.analysis.reduce import reduce
from sphstudy.report.claims import VERIFICATION, Claim, Section, figure_link, fmt, md_table

__all__ = ["CAMPAIGNS", "viscous_claims", "study_viscous"]

POISEUILLE = {"morris": "viscous_poiseuille_morris", "corrected": "viscous_poiseuille_corrected"}
VORTEX = {op: f"viscous_tgv_transport_{op}" for op in ("morris", "monaghan", "corrected")}
VORTEX_SIGMA = 0.1  # the jittered start the vortex lines read (module notes)
CAVITY = {"morris": "viscous_cavity_morris", "corrected": "viscous_cavity_corrected"}
CAMPAIGNS = tuple(POISEUILLE.values()) + tuple(VORTEX.values()) + tuple(CAVITY.values())
H_OVER_DX = {1.0: "h = Δx", 1.5: "h = 1.5Δx"}
MOMENTUM_LIMIT = 1e-13
FAMILY = ("finest level", "finer half", "every level")


def _line(rows, h_over_dx):
    """The ok rows of one campaign at one h/Δx, coarsest first, and how many of its rows there
    did not end ok."""
    mine = [r for r in rows if math.isclose(1 / r["dx_over_h"], h_over_dx, rel_tol=1e-9)]
    out = [r for r in mine if r["status"] == "ok"]
    return sorted(out, key=lambda r: -r["realised"]["h_over_lambda"]), len(mine) - len(out)


def _order(line, metric):
    """The least-squares order of ``metric`` along h/λ with its 95% interval, or None (a
    line of fewer than two levels has no order: the quick report's cavity is one level)."""
    if len({round(r["realised"]["h_over_lambda"], 12) for r in line}) < 2:
        return None
    red = reduce(line, along="h_over_lambda", by=["estimator"], metric=metric, theory=False)
    return rules.fit_order(red.blocks[0].lines[0].levels)


def _lines(rows) -> tuple[dict, dict]:
    """(benchmark, operator) → its ok rows, coarsest first; and → how many did not end ok."""
    out, broken = {}, {}
    for op, name in POISEUILLE.items():
        out[("Poiseuille, h = 1.3Δx", op)], broken[("Poiseuille, h = 1.3Δx", op)] = _line(
            rows.get(name, []), 1.3)
    for op, name in VORTEX.items():
        jittered = [r for r in rows.get(name, []) if r["sigma_over_dx"] == VORTEX_SIGMA]
        for k, label in H_OVER_DX.items():
            out[(f"vortex, {label}", op)], broken[(f"vortex, {label}", op)] = _line(
                jittered, k)
    for op, name in CAVITY.items():
        key = ("cavity Re = 100, h = 1.3Δx", op)
        out[key], broken[key] = _line(rows.get(name, []), 1.3)
    return out, broken


DECAY_TOLERANCE = 0.2


def _not_the_flow(*named) -> str:
    """Why vortex lines decide nothing (a decay off the exact rate), or "": ``named`` are
    (name, line) pairs."""
    off = []
    for name, line in named:
        worst = max((abs(r["metrics"].get("decay_rate_error", math.nan)) for r in line),
                    default=math.nan)  # fmt: skip
        if line and not worst <= DECAY_TOLERANCE:
            off.append(f"{name} decays up to {1 + worst:.2g}× the exact rate")
    if off:
        return (f"not the Taylor–Green flow ({', '.join(off)}; the guard allows "
                f"±{DECAY_TOLERANCE:.0%})")
    return ""


def _metric(benchmark):
    if benchmark.startswith("Poiseuille"):
        return "channel_l2"
    return "ghia_rms" if benchmark.startswith("cavity") else "velocity_l2"


def family_verdict(ratios) -> tuple[str, list]:
    """The verdict of "the ratio is below 1" at every level, and each member's of the family
    (module notes: the every-level verdict is the strictest, and decides).

    ``ratios`` are one line's ratios at its common levels, coarsest first.  Returns the
    verdict and each member's (name, verdict).
    """
    ratios = [r for r in ratios if math.isfinite(r)]
    if not ratios:
        return rules.UNTESTED, []
    members = {"finest level": ratios[-1:], "finer half": ratios[len(ratios) // 2:],
               "every level": ratios}  # fmt: skip
    said = []
    for name in FAMILY:
        values = members[name]
        said.append((name, rules.CONFIRMED if all(r < 1 for r in values) else
                     rules.CONTRADICTED if all(r > 1 for r in values) else
                     rules.INCONCLUSIVE))  # fmt: skip
    verdicts = {v for _, v in said}
    return (verdicts.pop() if len(verdicts) == 1 else rules.INCONCLUSIVE), said


def agreement(verdicts) -> str:
    """Lines combined (module notes): all decided confirm → confirmed, all contradict →
    contradicted, otherwise inconclusive; untested lines do not count."""
    decided = [v for v in verdicts if v != rules.UNTESTED]
    if not decided:
        return rules.UNTESTED
    if all(v == rules.CONFIRMED for v in decided):
        return rules.CONFIRMED
    if all(v == rules.CONTRADICTED for v in decided):
        return rules.CONTRADICTED
    return rules.INCONCLUSIVE


def _level(row) -> tuple:
    return (round(row["h_over_lambda"], 12), round(row["dx_over_h"], 12), row["kernel"])


def _ratios(numerator, denominator, metric, same_h=False):
    """numerator / denominator level by level (h/λ, Δx/h and kernel alike; ``same_h``: h/λ
    and kernel only, for lines at two Δx/h), coarsest first, and why they cannot be
    compared ("" where they can): a level twice in a line, or levels one line lacks."""
    def key(row):
        return _level(row)[::2] if same_h else _level(row)

    keys = [[key(r) for r in line] for line in (numerator, denominator)]
    if any(len(set(k)) != len(k) for k in keys):
        return [], "a level appears twice in a line"
    if set(keys[0]) != set(keys[1]):
        return [], (f"the lines' levels differ ({len(set(keys[0]) - set(keys[1]))} and "
                    f"{len(set(keys[1]) - set(keys[0]))} levels of one missing from the other)")
    below = {key(r): r["metrics"][metric] for r in denominator}
    return [r["metrics"][metric] / below[key(r)] if below[key(r)] > 0 else math.nan
            for r in numerator], ""


def _said(members) -> str:
    return ", ".join(f"{name}: {v}" for name, v in members)


def _unusable(broken, *keys) -> str:
    """Why lines decide nothing because some of their runs did not end ok, or ""."""
    said = [f"{broken[k]} {k[1]} run{'s' if broken[k] > 1 else ''} did not end ok"
            for k in keys if broken.get(k)]
    return "; ".join(said)


def _decided(verdicts) -> str:
    n = sum(v != rules.UNTESTED for v in verdicts)
    return f"decided by {n} of {len(verdicts)} lines: "


def _corrected_claim(lines, broken) -> Claim:
    verdicts, evidence, numbers = [], [], {}
    for benchmark in sorted({b for b, _ in lines}):
        ours = lines.get((benchmark, "corrected"), [])
        theirs = lines.get((benchmark, "morris"), [])
        ratios, unpaired = _ratios(ours, theirs, _metric(benchmark))
        v, members = family_verdict(ratios)
        why = (_not_the_flow(("corrected", ours), ("Morris", theirs))
               if benchmark.startswith("vortex") else "")  # fmt: skip
        why = "; ".join(filter(None, (why, unpaired, _unusable(
            broken, (benchmark, "corrected"), (benchmark, "morris")))))
        if why:
            v = rules.UNTESTED
        verdicts.append(v)
        evidence.append(f"{benchmark}: corrected/Morris {', '.join(fmt(r) for r in ratios)} "
                        f"(coarsest first; {why or _said(members)}) → {v}")
        numbers[benchmark] = {"ratios": ratios, "verdict": v}
    return Claim(
        "viscous_corrected_more_accurate",
        "A first-order-consistent viscous operator is more accurate than the Brookshaw / "
        "Morris form (seed, after Basa, Quinlan & Lastiwka 2008)",
        "per benchmark line (a vortex line only where it is the Taylor–Green flow: decay "
        "rate within 20% of the exact one at every level), the corrected operator's error "
        "over Morris's below 1 at every common level (above 1 at every one: contradicted; "
        "else inconclusive; the finest level's and the finer half's verdicts shown); confirmed "
        "when every decided line confirms, contradicted when every one contradicts",
        agreement(verdicts), _decided(verdicts) + "; ".join(evidence), numbers)


def _neighbours_claim(lines, broken) -> Claim:
    verdicts, evidence, numbers = [], [], {}
    for op in VORTEX:
        wide = lines.get(("vortex, h = 1.5Δx", op), [])
        narrow = lines.get(("vortex, h = Δx", op), [])
        ratios, unpaired = _ratios(wide, narrow, "velocity_l2", same_h=True)
        v, members = family_verdict(ratios)
        why = "; ".join(filter(None, (_not_the_flow(("h = 1.5Δx", wide), ("h = Δx", narrow)),
                                      unpaired, _unusable(broken, ("vortex, h = 1.5Δx", op),
                                                          ("vortex, h = Δx", op)))))
        if why:
            v = rules.UNTESTED
        verdicts.append(v)
        evidence.append(f"{op}: error at 1.5Δx / at Δx {', '.join(fmt(r) for r in ratios)} "
                        f"(coarsest first; {why or _said(members)}) → {v}")
        numbers[op] = {"ratios": ratios, "verdict": v}
    return Claim(
        "viscous_more_neighbours_lower_error",
        "At the same h, h = 1.5Δx gives a smaller viscous-flow error than h = Δx (our reading "
        "of the seed's Graham & Hughes 2007 figure, error against 1/h at both)",
        "per operator, the vortex's velocity error at h = 1.5Δx over that at h = Δx at the "
        "same h/λ, judged as the corrected-against-Morris claim (the same family, the same "
        "guard on the decay rate, and the same combination over the operators)",
        agreement(verdicts), _decided(verdicts) + "; ".join(evidence), numbers)


_ABOVE_ONE = {rules.CONFIRMED: "its interval above 1", rules.CONTRADICTED: "its interval below 1",
              rules.INCONCLUSIVE: "its interval holds 1", rules.UNTESTED: "too few levels"}


def _convergence_check(lines, broken) -> Claim:
    line = lines.get(("Poiseuille, h = 1.3Δx", "corrected"), [])
    order = _order(line, "channel_l2")
    verdict = rules.side(order, 1.0, "above")
    failed = _unusable(broken, ("Poiseuille, h = 1.3Δx", "corrected"))
    if failed:
        verdict, order = rules.UNTESTED, f"— ({failed})"
    morris = _order(lines.get(("Poiseuille, h = 1.3Δx", "morris"), []), "channel_l2")
    return Claim(
        "viscous_corrected_converges",
        "The corrected operator converges to the exact channel flow (Morris et al. 1997's "
        "series), faster than first order",
        "the observed order of the corrected Poiseuille error over every level has its 95% "
        "interval (the fit's residual: deterministic data) above 1",
        verdict, f"corrected order {order or '—'} ({_ABOVE_ONE[verdict]}); Morris's for "
                 f"comparison {morris or '—'}", {"order": str(order), "morris": str(morris)},
        kind=VERIFICATION)


def _momentum_check(lines) -> Claim:
    morris = [r for k, v in lines.items() if k[1] == "morris" and k[0].startswith("vortex")
              for r in v]  # fmt: skip
    corrected = [r for k, v in lines.items() if k[1] == "corrected" and
                 k[0].startswith("vortex") for r in v]  # fmt: skip
    worst = max((abs(r["metrics"]["momentum_change"]) for r in morris), default=math.nan)
    theirs = max((abs(r["metrics"]["momentum_change"]) for r in corrected), default=math.nan)
    verdict = (rules.UNTESTED if not morris else
               rules.CONFIRMED if worst <= MOMENTUM_LIMIT else rules.CONTRADICTED)
    return Claim(
        "viscous_morris_conserves_momentum",
        "Morris's operator conserves linear momentum to round-off in the periodic vortex "
        "(pair-antisymmetric); the corrected operator does not",
        f"|ΔP|/Σm|v| ≤ {MOMENTUM_LIMIT:g} at every level of the Morris vortex runs",
        verdict, f"Morris: largest {worst:.2g}; corrected (not antisymmetric pair by pair): "
                 f"largest {theirs:.2g}",
        kind=VERIFICATION)


def viscous_claims(rows) -> tuple[dict, list]:
    """The section's lines and claims (module notes) from the rows of :data:`CAMPAIGNS`."""
    lines, broken = _lines(rows)
    return lines, [_corrected_claim(lines, broken), _neighbours_claim(lines, broken),
                   _convergence_check(lines, broken), _momentum_check(lines)]


def _tables(lines) -> list:
    errors, orders = [], []
    for (benchmark, op), line in lines.items():
        if not line:
            continue
        metric = _metric(benchmark)
        for r in line:
            m = r["metrics"]
            errors.append([benchmark, op, r["geometry"]["n"], fmt(r["realised"]["h_over_lambda"]),
                           fmt(m[metric]), fmt(m.get("decay_rate", math.nan), 4),
                           fmt(m.get("decay_rate_exact", math.nan), 4), m["steps"],
                           fmt(r["core_seconds"])])  # fmt: skip
        orders.append([benchmark, op, str(_order(line, metric) or "—")])
    return [md_table(["benchmark", "operator", "n", "h/λ", "velocity error", "decay rate",
                      "exact rate", "steps", "core-s"], errors),
            md_table(["benchmark", "operator", "order of the velocity error [95%, fit "
                      "residual]"], orders)]


def _figure(lines, figs, root) -> list:
    series = []
    for (benchmark, op), line in lines.items():
        if line:
            series.append({"label": op, "x": [r["realised"]["h_over_lambda"] for r in line],
                           "y": [r["metrics"][_metric(benchmark)] for r in line],
                           "style": "both", "panel": benchmark})  # fmt: skip
    if not series:
        return []
    path = series_figure(series, figs / "viscous_errors",
                         "h/λ (λ = L: the channel, the box or the cavity)", "velocity error",
                         title="viscous flows: velocity error against the resolution, each "
                         "viscous operator")  # fmt: skip
    return [figure_link(path[0], root, "Viscous flows: velocity error against h/λ — Poiseuille "
                        "(RMS, units of U, against Morris's exact series), the Taylor–Green "
                        "vortex at h = Δx and 1.5Δx (RMS over the exact RMS speed) and the "
                        "Re = 100 cavity (RMS deviation of the centrelines from Ghia et al. "
                        "1982, units of U) — for Morris's, Monaghan's and the corrected "
                        "operator")]


def study_viscous(rows, figs, root) -> Section:
    """The section (module notes) from the rows of :data:`CAMPAIGNS`."""
    lines, claims = viscous_claims(rows)
    tables = _tables(lines)
    body = ["Each benchmark from its lattice (quintic; walls of ⌈κh/Δx⌉ layers with the "
            "generalised wall condition of Adami, Hu & Adams 2012; c₀ = 10U; the \"+\" "
            "pressure force; `sphstudy.scenes.poiseuille`, `sphstudy.scenes.vortex`, "
            "`sphstudy.scenes.cavity`: the cavity's error is the RMS deviation of its "
            "centrelines, averaged over the steady rule's last window, from Ghia et al.'s "
            "interior points). The "
            "vortex runs with the transport velocity of Adami, Hu & Adams (2013) from a "
            f"jittered start (σ/Δx = {VORTEX_SIGMA:g}), and its decay rate is the "
            "least-squares slope of ln of the RMS speed over t ∈ [0.5, 1]; without the "
            "transport velocity its particles leave the lattice and clump and it decays two "
            "to five times too fast (docs/dynamics.md).", tables[0],
            "Orders are least-squares slopes along h/λ over every level with their 95% "
            "interval — for these deterministic runs the interval measures the fit's residual "
            "(how far the levels are from one power law), not a sampling uncertainty.",
            tables[1]]
    body += _figure(lines, figs, root)
    return Section("Viscous flows — operators against exact flows", list(CAMPAIGNS), claims,
                   body)
