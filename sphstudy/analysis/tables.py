"""Rendering reductions as Markdown, CSV, LaTeX (booktabs) and JSON.

:mod:`sphstudy.analysis.reduce` computes the numbers; this module only lays them out.
Markdown and LaTeX show rounded values (columns with no value anywhere in a
block are left out); CSV and JSON carry every number at full precision, NaN as
an empty cell / ``null``.  LaTeX is a fragment for ``\\input`` into a paper
(booktabs tables, no preamble) unless a standalone document is asked for.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math

import numpy as np

from sphstudy.analysis.reduce import disorder_group, disorder_label, unplaced_note
from sphstudy.campaign.schema import AXIS_LABELS, tex_label, text_label

__all__ = ["render_reduction", "render_work_precision", "render_recommendation", "json_safe",
           "condition_text"]

def _finite(v) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def _e(v, digits=4):
    return f"{v:.{digits}e}" if _finite(v) else ""


def condition_text(v):
    """A condition number: blank where none applies, ∞ for a singular matrix, NaN kept."""
    if v is None:
        return ""
    return "∞" if v == math.inf else "NaN" if math.isnan(v) else f"{v:.2e}"


def _g(v):
    return f"{v:.4g}" if _finite(v) else ("" if v is None or isinstance(v, float) else str(v))


def _f2(v):
    return f"{v:.2f}" if _finite(v) else ""


def _value(v):
    if v is None:  # an axis the case's scene does not read (a lattice case's grading)
        return "—"
    return _g(v) if isinstance(v, int | float) else str(v)


def json_safe(obj):
    """JSON-ready copy: numpy arrays and scalars to Python, NaN and infinities to null."""
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def _tex_escape(text: str) -> str:
    out = str(text)
    for a, b in (("\\", r"\textbackslash{}"), ("_", r"\_"), ("%", r"\%"), ("&", r"\&"),
                 ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}")):  # fmt: skip
        out = out.replace(a, b)
    for a, b in (("±", r"$\pm$"), ("≥", r"$\geq$"), ("≤", r"$\leq$"), ("∈", r"$\in$"),
                 ("λ", r"$\lambda$"), ("Δ", r"$\Delta$"), ("σ", r"$\sigma$"),
                 ("∞", r"$\infty$"), ("µ", r"$\mu$"), ("⚠", "(!)"), ("—", "--"),
                 ("−", "-"), ("^d", r"$^d$")):  # fmt: skip
        out = out.replace(a, b)
    return out


@dataclasses.dataclass
class _Table:
    """Title, columns (key, Markdown header, LaTeX header), rows of display strings, notes."""

    title: str
    columns: list
    rows: list
    notes: list


def _keep_filled(columns, rows):
    keep = [i for i, _ in enumerate(columns) if any(r[i] != "" for r in rows)]
    return [columns[i] for i in keep], [[r[i] for i in keep] for r in rows]


def _md(tables) -> str:
    out = []
    for t in tables:
        out += [f"### {t.title}", "", "| " + " | ".join(c[1] for c in t.columns) + " |",
                "|" + "|".join("---" if c[0] in ("text",) else "---:" for c in t.columns) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in t.rows]
        out += [""] + [f"- {n}" for n in t.notes] + ([""] if t.notes else [])
    return "\n".join(out).rstrip() + "\n"


def _tex(tables, standalone=False) -> str:
    """LaTeX of ``tables``: a fragment to ``\\input`` (needs booktabs), or a whole document.

    The fragment keeps its ``\\small`` inside a group, so text after the ``\\input``
    keeps the document's size.
    """
    out = [r"% sphstudy tables: \input into a document that loads booktabs "
           r"(\usepackage{booktabs})", r"\begingroup", r"\small"]  # fmt: skip
    for t in tables:
        spec = "".join("l" if c[0] == "text" else "r" for c in t.columns)
        out += [r"\noindent", rf"\begin{{tabular}}{{{spec}}}", r"\toprule",
                rf"\multicolumn{{{len(t.columns)}}}{{l}}{{{_tex_escape(t.title)}}} \\",
                r"\midrule", " & ".join(c[2] for c in t.columns) + r" \\", r"\midrule"]
        out += [" & ".join(_tex_escape(v) for v in r) + r" \\" for r in t.rows]
        out += [r"\bottomrule", r"\end{tabular}", ""]
        out += [_tex_escape(n) + r"\par" for n in t.notes] + [r"\bigskip", ""]
    out += [r"\endgroup"]
    if standalone:
        out = [r"\documentclass{article}", r"\usepackage{booktabs}",
               r"\usepackage[margin=1cm]{geometry}", r"\begin{document}", *out,
               r"\end{document}"]  # fmt: skip
    return "\n".join(out) + "\n"


def _csv(header, rows) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if isinstance(v, float) and not math.isfinite(v) else v
                         for v in row])  # fmt: skip
    return buf.getvalue()


# ------------------------------------------------------------------ convergence tables
def _block_title(red, block) -> str:
    metric = text_label(red.metric)
    # (a key the block's scene does not realise is left out, not shown as a blank)
    key = ", ".join(f"{AXIS_LABELS[k]} = {_value(v)}" for k, v in block.key.items()
                    if v is not None)  # fmt: skip
    return f"{metric} error along {AXIS_LABELS[red.along]}" + (f" — {key}" if key else "")


def _fit_note(red, line) -> str:
    series = ", ".join(f"{AXIS_LABELS[k]} = {_value(v)}" for k, v in line.series.items()
                       if v is not None)  # fmt: skip
    f = line.fit
    where = f"{series}: " if series else ""
    if f.levels < 2:
        return f"{where}least-squares order: fewer than two usable levels"
    err = f" ± {f.stderr:.2f}" if _finite(f.stderr) else ""
    return (f"{where}least-squares order {f.order:.3f}{err} over {AXIS_LABELS[red.along]} ∈ "
            f"[{f.x_lo:.4g}, {f.x_hi:.4g}] ({f.levels} levels)")  # fmt: skip


def _reduction_tables(red) -> list:
    m = text_label(red.metric)
    tm = tex_label(red.metric) or _tex_escape(red.metric)
    columns = ([(k, AXIS_LABELS[k], tex_label(k) or k) for k in red.series_keys]
               + [(red.along, AXIS_LABELS[red.along], tex_label(red.along) or red.along)]
               + [(k, AXIS_LABELS[k], tex_label(k) or k) for k in red.dependent_keys]
               + [("seeds", "seeds", "seeds"), ("mean", m, tm), ("ci", "±95%", r"$\pm$95\%"),
                  ("samp", "±sampling (1σ)", r"$\pm$sampling"),
                  ("linf", "L∞", r"$L_\infty$"), ("smooth", "smoothing", "smoothing"),
                  ("disc", "discretisation", "discr."), ("order", "order", "order"),
                  ("theory", "theory", "theory"), ("diff", f"{m} − theory", f"{tm} $-$ theory"),
                  ("cond", "max κ₁", r"max $\kappa_1$"), ("fb", "fallbacks", "fallbacks"),
                  ("text", "flags", "flags")])  # fmt: skip
    tables = []
    for block in red.blocks:
        rows, notes = [], []
        # an axis no line of the block realises (σ/Δx of a glass) is an absent column;
        # where some lines do, the others show "—"
        absent = {k for k in red.series_keys if all(ln.series[k] is None for ln in block.lines)}
        absent |= {k for k in red.dependent_keys
                   if all(lv.dependents[k] is None for ln in block.lines for lv in ln.levels)}

        def shown(key, value, absent=absent):
            return "" if key in absent else _value(value)

        for line in block.lines:
            for lv in line.levels:
                rows.append([shown(k, v) for k, v in line.series.items()]
                            + [_g(lv.x)] + [shown(k, v) for k, v in lv.dependents.items()]
                            + [str(lv.n_seeds), _e(lv.mean) or "—", _e(lv.ci95, 1),
                               _e(lv.sampling, 1),
                               _e(lv.linf, 3), _e(lv.smoothing, 3), _e(lv.discretisation, 3),
                               _f2(lv.order), _e(lv.theory), _e(lv.theory_diff, 1),
                               condition_text(lv.cond_max),
                               str(lv.fallbacks) if lv.fallbacks else "",
                               ("⚠ " + "; ".join(lv.flags)) if lv.flags else ""])  # fmt: skip
            notes.append(_fit_note(red, line))
        cols, rows = _keep_filled(columns, rows)
        tables.append(_Table(_block_title(red, block), cols, rows, notes))
    if tables and red.unplaced:
        tables[-1].notes.append("not in these tables: "
                                + unplaced_note(red.unplaced, red.along))
    return tables


def render_reduction(red, fmt="md", standalone=False) -> str:
    """``red`` as ``fmt``: md, csv, json, or tex (a fragment; ``standalone``: a document)."""
    if fmt == "json":
        return json.dumps(json_safe(dataclasses.asdict(red)), indent=2) + "\n"
    if fmt == "csv":
        header = ([*red.by, *red.series_keys, red.along, f"{red.along}_requested",
                   *red.dependent_keys, "seeds", red.metric, "ci95", "sampling_stderr", "std",
                   "linf",
                   "l2_smoothing", "l2_discretisation", "order", "theory", "theory_diff",
                   "cond_max", "fallbacks", "fit_order", "fit_stderr", "fit_lo", "fit_hi",
                   "fit_levels", "flags"])  # fmt: skip
        rows = []
        for block in red.blocks:
            for line in block.lines:
                f = line.fit
                for lv in line.levels:
                    rows.append([*block.key.values(), *line.series.values(), lv.x,
                                 lv.x_requested, *lv.dependents.values(), lv.n_seeds, lv.mean,
                                 lv.ci95, lv.sampling, lv.std, lv.linf, lv.smoothing,
                                 lv.discretisation,
                                 lv.order, lv.theory, lv.theory_diff, lv.cond_max,
                                 lv.fallbacks, f.order, f.stderr,
                                 f.x_lo, f.x_hi, f.levels, "; ".join(lv.flags)])  # fmt: skip
        return _csv(header, rows)
    tables = _reduction_tables(red)
    return _tex(tables, standalone) if fmt == "tex" else _md(tables)


# ------------------------------------------------------------------ cost against error
WP_FIELDS = ("kernel", "estimator", "volume", "dx_over_h", "h_over_lambda_realised",
             "sigma_over_dx", "seeds", "error", "error_ci95", "particles_per_lambda",
             "core_s_per_particle", "core_s_per_lambda", "pairs_per_particle", "pairs_per_lambda",
             "timing_mode", "shared_by")  # fmt: skip


def _wp_tables(configs, metric) -> list:
    m = text_label(metric)
    columns = [("text", "kernel", "kernel"), ("text", "estimator", "estimator"),
               ("text", "volume", "volume"), ("dx", "Δx/h", tex_label("dx_over_h")),
               ("hl", "h/λ", tex_label("h_over_lambda")), ("seeds", "seeds", "seeds"),
               ("err", m, tex_label(metric) or _tex_escape(metric)),
               ("ci", "±95%", r"$\pm$95\%"),
               ("ppl", "particles/λ^d", r"particles/$\lambda^d$"),
               ("sp", "core-µs/particle", r"core-$\mu$s/particle"),
               ("sl", "core-s/λ^d", r"core-s/$\lambda^d$"),
               ("pp", "pairs/particle", "pairs/particle"),
               ("pl", "pairs/λ^d", r"pairs/$\lambda^d$"),
               ("text", "flags", "flags")]  # fmt: skip
    tables = []
    by_disorder = {}  # σ/Δx, or the scene of a configuration that realises none
    for c in configs:
        by_disorder.setdefault(disorder_group(c), []).append(c)
    for group, cs in sorted(by_disorder.items()):
        rows = [[c["kernel"], c["estimator"], c["volume"], _g(c["dx_over_h"]),
                 _g(c["h_over_lambda_realised"]), str(c["seeds"]), _e(c["error"]) or "—",
                 _e(c["error_ci95"], 1), _g(c["particles_per_lambda"]),
                 _g(c["core_s_per_particle"] * 1e6), _e(c["core_s_per_lambda"], 2),
                 _g(c["pairs_per_particle"]), _e(c["pairs_per_lambda"], 2),
                 ("⚠ " + "; ".join(c["flags"])) if c["flags"] else ""] for c in cs]  # fmt: skip
        notes = []
        if any(c["timing_mode"] == "fused" for c in cs):
            shared = max(c["shared_by"] for c in cs)
            notes.append(f"times not attributed: this campaign ran with timing = \"fused\", one "
                         f"pass shared by up to {shared} cases; rerun it with timing = "
                         f"\"separate\" to measure each case alone. Pairs are each "
                         f"kernel's own (within its support).")  # fmt: skip
        cols, rows = _keep_filled(columns, rows)
        tables.append(_Table(f"cost against {m} error — {disorder_label(group)} (λ = 1; costs per "
                             f"wavelength cube λ^d)", cols, rows, notes))  # fmt: skip
    return tables


def render_work_precision(configs, metric="l2", fmt="md", standalone=False) -> str:
    """Cost against error as ``fmt``, like :func:`render_reduction`."""
    if fmt == "json":
        return json.dumps(json_safe(configs), indent=2) + "\n"
    if fmt == "csv":
        return _csv([*WP_FIELDS, "flags"],
                    [[c[k] for k in WP_FIELDS] + ["; ".join(c["flags"])] for c in configs])
    tables = _wp_tables(configs, metric)
    return _tex(tables, standalone) if fmt == "tex" else _md(tables)


def _config_text(c) -> str:
    """``kernel = …, estimator = …, Δx/h = …, h/λ = …``, leaving out what the scene does
    not realise."""
    parts = [f"kernel = {c['kernel']}", f"estimator = {c['estimator']}"]
    if c.get("dx_over_h") is not None:
        parts.append(f"Δx/h = {c['dx_over_h']:g}")
    if c.get("h_over_lambda_realised") is not None:
        parts.append(f"h/λ = {c['h_over_lambda_realised']:.4g}")
    return ", ".join(parts)


def render_recommendation(answers, metric="l2", fmt="md") -> str:
    """The answers of :func:`sphstudy.analysis.reduce.recommend` as Markdown (or ``fmt="json"``)."""
    if fmt == "json":
        return json.dumps(json_safe(answers), indent=2) + "\n"
    m = text_label(metric)
    lines = []
    for a in answers:
        unit = ("core-s per λ^d" if a["cost_key"] == "core_s_per_lambda"
                else "pair interactions per λ^d (times not measured per case)")  # fmt: skip
        disorder = a.get("disorder") or disorder_label(disorder_group(a))
        head = f"{disorder}, target {m} ≤ {a['target_error']:g}: "
        b = a["best"]
        if b:
            lines.append(head + f"cheapest is {_config_text(b)} ({b['volume']} volumes): "
                         f"{m} = {b['error']:.3e} at {b[a['cost_key']]:.3g} {unit}")
        elif a["closest"]:
            c = a["closest"]
            lines.append(head + f"no measured configuration reaches it; the lowest error is "
                         f"{c['error']:.3e} ({_config_text(c)})")
        else:
            lines.append(head + "no unflagged configuration at this disorder")
        if a["evidence"]:
            lines += ["", _md(_wp_tables(a["evidence"], metric)).split("\n", 2)[2]]
    return "\n".join(lines).rstrip() + "\n"
