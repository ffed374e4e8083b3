"""The lid-driven cavity as a campaign scene (issue 36): spec, refusals, the steady rule, record.

The stored deviations must be those of the stored, window-averaged centrelines against the
shipped tables of Ghia, Ghia & Shin (1982) (recomputed here from the record), the steady-state
rule must hold exactly where its statement says, and a resumed campaign computes nothing
again.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.analysis.reduce import load_rows
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import SpecError, parse_spec
from sphstudy.campaign.store import read_cases
from sphstudy.dynamics.ghia import GHIA_U, GHIA_V
from sphstudy.scenes.cavity import kept_samples, steady_at, steady_time

H_OVER_DX = 1.3
SPEC = """[campaign]
name = "cavity-test"
dim = {dim}

[grid]
scene = ["cavity"]
kernel = ["quintic"]
dx_over_h = [{dx_over_h}]
h_over_lambda = {levels}
sigma_over_dx = [{sigma}]
estimator = ["symmetric"]

[scene.cavity]
t_end = 1.0
average_over = 0.25
{extra}
"""


def _spec(dim=2, levels=f"[{H_OVER_DX / 20}]", extra="", sigma=0.0):
    return SPEC.format(dim=dim, dx_over_h=1 / H_OVER_DX, levels=levels, sigma=sigma,
                       extra=extra)  # fmt: skip


@pytest.mark.parametrize("kwargs, says", [
    ({"dim": 3}, "scene cavity is 2D"),
    ({"extra": "reynolds = 400.0"}, "scene.cavity.reynolds.*100 or 1000"),
    ({"extra": "reynolds = 1000.0"}, r"L/sqrt\(Re\) = 0.0316 spans 0.63 particle spacings at "
                                     r"n = 20; it needs at least 2: n >= 64"),
    ({"sigma": 0.1}, "starts on its lattice"),
    ({"extra": "sample_every = 0.1"}, "at most a quarter of average_over"),
    ({"levels": "[0.11]"}, "scene cavity: .* whole number"),
])  # fmt: skip
def test_a_cavity_that_cannot_run_is_refused_before_any_work_naming_what_is_wrong(kwargs, says):
    with pytest.raises(SpecError, match=says):
        parse_spec(_spec(**kwargs))
    # and two windows must fit in the run
    with pytest.raises(SpecError, match="two windows must fit in t_end"):
        parse_spec(_spec(extra="").replace("average_over = 0.25", "average_over = 0.6"))


def test_the_steady_rule_holds_first_where_two_windows_means_agree_to_the_tolerance():
    # given samples every 0.1 of e(t) = 1 − exp(−t) (window W = 1, tolerance 1%)
    t = np.round(np.arange(1, 201) * 0.1, 12)
    e = 1 - np.exp(-t)
    found = steady_time(t, e, 1.0, 0.01)
    # then at the time found the two windows' means differ by less than 1% of the earlier one
    # and at the sample before they did not
    def gap(at):
        last = e[(t > at - 1) & (t <= at)].mean()
        before = e[(t > at - 2) & (t <= at - 1)].mean()
        return abs(last - before) / before

    assert gap(found) < 0.01 <= gap(round(found - 0.1, 12))
    # and a constant series is steady as soon as two windows exist; a linear growth, whose
    # windows' means differ by W/(t − 1.5W) ≥ 5% up to t = 20, never is
    assert steady_time(t, np.ones_like(t), 1.0, 0.01) == 2.0
    assert math.isnan(steady_time(t, t, 1.0, 0.01))


def test_a_cavity_case_stores_its_averaged_centrelines_and_their_deviations(tmp_path, capsys):
    # given a 20² cavity at Re = 100, Morris's operator, to t = 1 (not steady yet)
    spec = parse_spec(_spec())
    out = tmp_path / "cavity.h5"
    run_campaign(spec, out, MPI.COMM_SELF, quiet=True)
    (case,) = read_cases(out).values()
    m = case["metrics"]
    # then the stored deviations are those of the stored averaged centrelines from Ghia's
    # tables at their 15 interior points each
    du = np.array(m["u_centreline"][1:16]) - GHIA_U[100][1:16]
    dv = np.array(m["v_centreline"][1:16]) - GHIA_V[100][1:16]
    assert m["ghia_u_max"] == float(np.abs(du).max())
    assert m["ghia_v_max"] == float(np.abs(dv).max())
    assert m["ghia_rms"] == pytest.approx(np.sqrt((np.concatenate([du, dv]) ** 2).mean()),
                                          rel=1e-15)  # fmt: skip
    # and the run sampled its energy every 0.05 to t = 1, growing from rest under the lid
    assert len(m["times"]) == len(m["kinetic_energy"]) == 20
    assert m["times"][-1] == pytest.approx(1.0) and m["kinetic_energy"][0] > 0
    assert m["kinetic_energy"][-1] > m["kinetic_energy"][0]
    # and the steady rule did not hold in so short a run (1 = 4 windows, still growing)
    assert m["steady"] == 0.0 and math.isnan(m["steady_time"])
    assert case["status"] == "ok" and load_rows(out)[0]["metrics"]["ghia_u_max"] == m["ghia_u_max"]
    # when the campaign is run again, then nothing is computed again
    capsys.readouterr()
    run_campaign(spec, out, MPI.COMM_SELF)
    assert "1 already done, 0 to run" in capsys.readouterr().err


def test_the_rule_at_the_last_sample_needs_only_the_last_two_windows():
    # given a series that settles (e = 1 − exp(−t), samples every 0.1, W = 1)
    t = np.round(np.arange(1, 201) * 0.1, 12)
    e = 1 - np.exp(-t)
    first = steady_time(t, e, 1.0, 0.01)
    i = int(np.flatnonzero(t == first)[0])
    # then judged on the last samples a run keeps alone it holds at the same sample and not
    # at the one before
    keep = kept_samples(1.0, 0.1)
    assert steady_at(t[i + 1 - keep:i + 1], e[i + 1 - keep:i + 1], keep - 1, 1.0, 0.01)
    assert not steady_at(t[i - keep:i], e[i - keep:i], keep - 1, 1.0, 0.01)
    # and a tail shorter than the rule's two windows cuts the earlier one short and would
    # stop the run a sample early (so the count kept is what makes the tail the rule)
    short = keep - 3
    assert steady_at(t[i - short:i], e[i - short:i], short - 1, 1.0, 0.01)
