"""The report's records: a claim, the rule that decides it, and a section of the report.

Shared by every study module of the report (:mod:`sphstudy.report.build`,
:mod:`sphstudy.report.study_scenes`, :mod:`sphstudy.report.study_stability`), so none of them
imports another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Claim", "Section", "verdict", "fmt", "md_table", "figure_link", "CLAIM",
           "VERIFICATION"]


CLAIM, VERIFICATION = "claim", "verification"
# a claim: confirmed | contradicted | inconclusive (the interval straddles the rule's
# threshold) | untested (the data hold no instance the rule can judge);
# a verification (of the code or the set-up, not of the slides): passed | failed | untested
CLAIM_VERDICTS = ("confirmed", "contradicted", "inconclusive", "untested")
VERIFICATION_VERDICTS = ("passed", "failed", "untested")


@dataclass
class Claim:
    """One claim of the slides (or one verification), the rule that decides it, and the verdict.

    ``kind`` is :data:`CLAIM` for a statement of the slides or of the literature the
    numbers can confirm or contradict, :data:`VERIFICATION` for a check that the code
    computes what it should (the lattice oracle, a conservation that holds by
    construction, bookkeeping): passing it tests no analysis.  Rules set ``verdict`` in
    the claim vocabulary; :meth:`settle` renames it for a verification.
    """

    key: str
    claim: str
    rule: str
    verdict: str = "untested"
    evidence: str = ""
    numbers: dict = field(default_factory=dict)
    kind: str = CLAIM

    def settle(self) -> Claim:
        """Put the verdict in its kind's vocabulary, and check it is one of them."""
        if self.kind == VERIFICATION:
            self.verdict = {"confirmed": "passed", "contradicted": "failed"}.get(self.verdict,
                                                                                  self.verdict)
            allowed = VERIFICATION_VERDICTS
        else:
            allowed = CLAIM_VERDICTS
        if self.verdict not in allowed:
            raise ValueError(f"claim {self.key}: verdict {self.verdict!r} is not one of "
                             f"{', '.join(allowed)} (its kind is {self.kind})")
        return self


@dataclass
class Section:
    title: str
    campaigns: list
    claims: list
    body: list  # Markdown blocks: tables, figure links, observations
    seconds: float = 0.0  # a section that computes rather than reads campaigns: its time


def verdict(ok) -> str:
    """A yes/no rule: ``None`` → untested (no instance to judge), else confirmed / contradicted."""
    return "untested" if ok is None else "confirmed" if ok else "contradicted"


def fmt(v, digits=3) -> str:
    return f"{v:.{digits}g}" if isinstance(v, float) and math.isfinite(v) else "—"


def md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def figure_link(path: Path, root: Path, caption: str) -> str:
    return f"![{caption}]({path.relative_to(root).as_posix()})\n\n*{caption}*"
