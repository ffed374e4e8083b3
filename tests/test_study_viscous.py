"""The rules of the report's "Viscous flows" section, on rows made to a model.

Each test builds the campaigns' rows from closed forms — an error c·h^p per operator, a
decay rate at or off the exact one — so the truth of every rule is known, then makes a
claim false and checks that the section says so.  The runs themselves are the report's
(``make report``); here only its decisions are tested.
"""

import math

import pytest

from sphstudy.analysis import rules
from sphstudy.campaign.rows import rows_from_records
from sphstudy.report.study_viscous import (
    CAVITY,
    POISEUILLE,
    VORTEX,
    agreement,
    family_verdict,
    study_viscous,
    viscous_claims,
)

CHANNEL = (10, 14, 20, 28, 40)
CAVITY_LEVELS = (30, 50)
VORTEX_LEVELS = (16, 20, 24, 28, 32)  # λ/h


def _record(scene, op, dx_over_h, h_over_lambda, metrics, n):
    params = {"scene": scene, "kernel": "quintic", "estimator": "symmetric",
              "volume": "nominal", "h_over_lambda": h_over_lambda, "dx_over_h": dx_over_h,
              "dim": 2, "precision": "float64", "test_function": "sine", "operator": op,
              "sigma_over_dx": 0.1 if scene == "taylor_green" else 0.0}  # fmt: skip
    return {"case_id": f"{scene}{op}{dx_over_h}{n}", "name": f"{scene}{op}{n}", "status": "ok",
            "reason": "", "params": params,
            "geometry": {"dx_over_h": dx_over_h, "h_over_lambda": h_over_lambda, "n": n,
                         "n_particles": n * n, "ranks": 1},
            "metrics": metrics | {"steps": 10 * n}, "timings": {"dynamics": 1e-3 * n}}


def _campaigns(channel, vortex, decay_error=0.05, momentum=1e-16, cavity=None):
    """Rows of every campaign: ``channel[op](h)``, ``vortex[op](h, h_over_dx)`` and
    ``cavity[op](h)`` errors (the cavity's as the channel's where not given)."""
    rows = {}
    for op, name in CAVITY.items():
        error = (cavity or channel)[op]
        rows[name] = rows_from_records([
            _record("cavity", op, 1 / 1.3, 1.3 / n, {"ghia_rms": error(1.3 / n)}, n)
            for n in CAVITY_LEVELS])  # fmt: skip
    for op, name in POISEUILLE.items():
        rows[name] = rows_from_records([
            _record("poiseuille", op, 1 / 1.3, 1.3 / n, {"channel_l2": channel[op](1.3 / n)}, n)
            for n in CHANNEL])  # fmt: skip
    for op, name in VORTEX.items():
        records = []
        for k in (1.0, 1.5):
            for m in VORTEX_LEVELS:
                h = 1.0 / m
                records.append(_record("taylor_green", op, 1 / k, h, {
                    "velocity_l2": vortex[op](h, k), "decay_rate": 0.79 * (1 + decay_error),
                    "decay_rate_exact": 0.79, "decay_rate_error": decay_error,
                    "momentum_change": momentum if op != "corrected" else 1e-9},
                    round(k * m)))  # fmt: skip
        rows[name] = rows_from_records(records)
    return rows


def _verdicts(rows):
    _, claims = viscous_claims(rows)
    return {c.key: c.settle().verdict for c in claims}


# the corrected operator converges at second order, the pair sums stall at their lattice error
GOOD_CHANNEL = {"morris": lambda h: 5e-3 + 0.5 * h**2, "corrected": lambda h: 0.5 * h**2}
def _first_order(scale):
    """An error scale·h, halved at h = 1.5Δx."""
    return lambda h, k: scale * (0.5 if k == 1.5 else 1.0) * h


GOOD_VORTEX = {"morris": _first_order(2.0), "monaghan": _first_order(3.0),
               "corrected": _first_order(1.0)}


def test_a_better_corrected_operator_and_a_lower_error_with_more_neighbours_are_confirmed():
    verdicts = _verdicts(_campaigns(GOOD_CHANNEL, GOOD_VORTEX))
    assert verdicts == {"viscous_corrected_more_accurate": "confirmed",
                        "viscous_more_neighbours_lower_error": "confirmed",
                        "viscous_corrected_converges": "passed",
                        "viscous_morris_conserves_momentum": "passed"}


def test_a_worse_corrected_operator_everywhere_is_contradicted_and_a_mixed_one_inconclusive():
    worse = {"morris": lambda h: 0.5 * h**2, "corrected": lambda h: 2 * h**2}
    vortex_worse = GOOD_VORTEX | {"corrected": lambda h, k: 9.0 * h}
    verdicts = _verdicts(_campaigns(worse, vortex_worse))
    assert verdicts["viscous_corrected_more_accurate"] == "contradicted"
    # (better on the channel, worse on the vortex: the lines disagree)
    verdicts = _verdicts(_campaigns(GOOD_CHANNEL, vortex_worse))
    assert verdicts["viscous_corrected_more_accurate"] == "inconclusive"


def test_the_cavity_is_a_line_of_its_own_that_can_disagree_with_the_channel():
    # given a corrected operator better on the channel and the vortex, worse in the cavity
    worse = {"morris": lambda h: 0.5 * h**2, "corrected": lambda h: 1.3 * 0.5 * h**2}
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX, cavity=worse)
    _, claims = viscous_claims(rows)
    claim = next(c for c in claims if c.key == "viscous_corrected_more_accurate").settle()
    # then the cavity's line contradicts, the claim is inconclusive, and the evidence says
    # which line said what, in the cavity's metric (1.3 at each of its two levels)
    assert claim.verdict == "inconclusive"
    assert "decided by 4 of 4 lines" in claim.evidence
    assert "cavity Re = 100, h = 1.3Δx: corrected/Morris 1.3, 1.3" in claim.evidence
    assert claim.numbers["cavity Re = 100, h = 1.3Δx"]["verdict"] == "contradicted"
    # and where it agrees, the claim is confirmed on all four lines
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX)
    _, claims = viscous_claims(rows)
    assert claims[0].settle().verdict == "confirmed"


def test_a_cavity_of_one_level_decides_at_that_level_and_has_no_order(tmp_path):
    # given the quick report's cavity: one level per operator, corrected worse there
    worse = {"morris": lambda h: 0.5 * h**2, "corrected": lambda h: 1.3 * 0.5 * h**2}
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX, cavity=worse)
    for name in CAVITY.values():
        rows[name] = [r for r in rows[name] if r["geometry"]["n"] == CAVITY_LEVELS[0]]
    # when the section is built, then its line decides at that one level and its order is "—"
    section = study_viscous(rows, tmp_path, tmp_path)
    claim = next(c for c in section.claims if c.key == "viscous_corrected_more_accurate")
    assert claim.settle().numbers["cavity Re = 100, h = 1.3Δx"]["verdict"] == "contradicted"
    assert "| cavity Re = 100, h = 1.3Δx | corrected | — |" in "\n".join(section.body)


def test_a_vortex_that_decays_off_the_exact_rate_decides_nothing():
    # given every vortex run decaying 30% too fast (beyond the 20% guard)
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX, decay_error=0.3)
    _, claims = viscous_claims(rows)
    by_key = {c.key: c for c in claims}
    # then the vortex lines are untested: the operators' claim rests on the channel alone,
    # the neighbours' claim on nothing
    assert by_key["viscous_corrected_more_accurate"].settle().verdict == "confirmed"
    assert all(by_key["viscous_corrected_more_accurate"].numbers[b]["verdict"] == "untested"
               for b in ("vortex, h = Δx", "vortex, h = 1.5Δx"))  # fmt: skip
    assert "not the Taylor–Green flow" in by_key["viscous_corrected_more_accurate"].evidence
    assert by_key["viscous_more_neighbours_lower_error"].settle().verdict == "untested"


def test_a_corrected_channel_below_first_order_fails_and_a_drifting_momentum_fails():
    slow = GOOD_CHANNEL | {"corrected": lambda h: 0.01 * h**0.5}
    verdicts = _verdicts(_campaigns(slow, GOOD_VORTEX, momentum=1e-11))
    assert verdicts["viscous_corrected_converges"] == "failed"
    assert verdicts["viscous_morris_conserves_momentum"] == "failed"


@pytest.mark.parametrize("ratios, want", [
    ([0.5, 0.6, 0.7, 0.8, 0.9], rules.CONFIRMED),
    ([1.5, 1.2, 1.1, 1.05, 1.01], rules.CONTRADICTED),
    ([1.5, 1.2, 0.9, 0.8, 0.7], rules.INCONCLUSIVE),  # the finer half and the finest below,
    ([0.5, 0.6, 0.7, 0.8, 1.01], rules.INCONCLUSIVE),  # ... or all but the finest
    ([math.nan], rules.UNTESTED),
])  # fmt: skip
def test_the_family_decides_only_where_every_level_set_agrees(ratios, want):
    verdict, members = family_verdict(ratios)
    assert verdict == want
    if want != rules.UNTESTED:
        assert [m for m, _ in members] == ["finest level", "finer half", "every level"]


def test_lines_agree_or_the_claim_is_inconclusive():
    c, x, i, u = rules.CONFIRMED, rules.CONTRADICTED, rules.INCONCLUSIVE, rules.UNTESTED
    assert agreement([c, c, u]) == c and agreement([x, u, x]) == x
    assert agreement([c, x]) == i and agreement([c, i]) == i and agreement([u, u]) == u


def _with(rows, name, change, h_over_dx=None):
    """``rows`` with ``change(row)`` applied to the finest-h/λ row of campaign ``name`` (at
    one h/Δx where given)."""
    out = dict(rows)
    finest = min((r for r in rows[name] if h_over_dx is None
                  or abs(1 / r["dx_over_h"] - h_over_dx) < 1e-9),
                 key=lambda r: r["h_over_lambda"])  # fmt: skip
    out[name] = [dict(r) if r is not finest else change(dict(r)) for r in rows[name]]
    return out


def test_a_line_with_a_failed_run_or_unmatched_levels_decides_nothing_and_says_why():
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX)
    # given the corrected channel's finest run failed
    failed = _with(rows, POISEUILLE["corrected"], lambda r: r | {"status": "failed"})
    _, claims = viscous_claims(failed)
    by_key = {c.key: c.settle() for c in claims}
    # then the channel line is untested (the claim rests on the vortex and cavity lines), and
    # the convergence check too, each saying a run did not end ok
    claim = by_key["viscous_corrected_more_accurate"]
    assert claim.numbers["Poiseuille, h = 1.3Δx"]["verdict"] == "untested"
    assert "1 corrected run did not end ok" in claim.evidence
    assert claim.evidence.startswith("decided by 3 of 4 lines")
    assert by_key["viscous_corrected_converges"].verdict == "untested"
    # and a Morris line missing a level the corrected line has is not compared
    shifted = _with(rows, POISEUILLE["morris"], lambda r: r | {"h_over_lambda": 0.02})
    _, claims = viscous_claims(shifted)
    claim = {c.key: c for c in claims}["viscous_corrected_more_accurate"]
    assert claim.numbers["Poiseuille, h = 1.3Δx"]["verdict"] == "untested"
    assert "the lines' levels differ" in claim.evidence


def test_one_vortex_run_off_the_exact_decay_keeps_its_line_from_deciding():
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX)
    # given one run of the Morris vortex (its finest, h = 1.5Δx) decaying 30% too fast
    off = _with(rows, VORTEX["morris"], lambda r: r | {"metrics": r["metrics"] | {
        "decay_rate_error": 0.3}}, h_over_dx=1.5)
    _, claims = viscous_claims(off)
    by_key = {c.key: c for c in claims}
    # then that line decides nothing in either claim, and the others still do
    numbers = by_key["viscous_corrected_more_accurate"].numbers
    assert numbers["vortex, h = 1.5Δx"]["verdict"] == "untested"
    assert numbers["vortex, h = Δx"]["verdict"] == "confirmed"
    neighbours = by_key["viscous_more_neighbours_lower_error"].numbers
    assert neighbours["morris"]["verdict"] == "untested"
    assert neighbours["corrected"]["verdict"] == "confirmed"


def test_the_vortex_lines_read_the_jittered_start_and_ignore_the_lattice_start():
    rows = _campaigns(GOOD_CHANNEL, GOOD_VORTEX)
    # given beside each jittered vortex run its lattice-start twin (the transport campaigns
    # run both), the twin decaying 60% too fast with a corrected error ten times Morris's
    twins = {}
    for op, name in VORTEX.items():
        twins[name] = rows[name] + [r | {"sigma_over_dx": 0.0, "metrics": r["metrics"] | {
            "decay_rate_error": 0.6, "velocity_l2": r["metrics"]["velocity_l2"]
            * (10.0 if op == "corrected" else 1.0)}} for r in rows[name]]  # fmt: skip
    # then every claim reads as it does from the jittered runs alone
    assert _verdicts(rows | twins) == _verdicts(rows)
    assert _verdicts(rows)["viscous_corrected_more_accurate"] == "confirmed"
