"""The report's records: a claim, the rule that decides it, and a section of the report.

Shared by every study module of the report (:mod:`sphstudy.report`,
:mod:`sphstudy.report_scenes`, :mod:`sphstudy.report_stability`), so none of them
imports another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Claim", "Section", "verdict", "fmt", "md_table", "figure_link"]


@dataclass
class Claim:
    """One claim of the slides, the rule that tests it, and what the numbers said."""

    key: str
    claim: str
    rule: str
    verdict: str = "untested"  # confirmed | not confirmed | untested (not enough data)
    evidence: str = ""
    numbers: dict = field(default_factory=dict)


@dataclass
class Section:
    title: str
    campaigns: list
    claims: list
    body: list  # Markdown blocks: tables, figure links, observations
    seconds: float = 0.0  # a section that computes rather than reads campaigns: its time


def verdict(ok) -> str:
    """``None`` → untested (the data cannot decide), else confirmed / not confirmed."""
    return "untested" if ok is None else "confirmed" if ok else "not confirmed"


def fmt(v, digits=3) -> str:
    return f"{v:.{digits}g}" if isinstance(v, float) and math.isfinite(v) else "—"


def md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def figure_link(path: Path, root: Path, caption: str) -> str:
    return f"![{caption}]({path.relative_to(root).as_posix()})\n\n*{caption}*"
