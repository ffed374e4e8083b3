"""Plane Poiseuille flow as a campaign scene (issue 36): spec, refusals, run, record.

As for the vortex (tests/test_vortex_scene.py): a case's stored errors are those of the same
run made directly, recomputed from its final state with Morris's exact series (same machine,
same code path: bit identity is a real promise), the time series has a value at every step,
and a resumed campaign computes nothing again.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.analysis.reduce import default_metric, load_rows
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import SpecError, parse_spec
from sphstudy.campaign.store import read_cases
from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.viscous import (
    fluid_step,
    fluid_time_step,
    poiseuille,
    poiseuille_domain,
    poiseuille_exact,
    wall_layers,
)
from sphstudy.scenes.poiseuille import exact_flow_rate

H_OVER_DX = 1.3
SPEC = """[campaign]
name = "channel-test"
dim = {dim}

[grid]
scene = ["poiseuille"]
kernel = ["quintic"]
dx_over_h = [{dx_over_h}]
h_over_lambda = {levels}
sigma_over_dx = [{sigma}]
estimator = {estimators}

[scene.poiseuille]
viscous_time = 0.05
{extra}
"""


def _spec(dim=2, levels=f"[{H_OVER_DX / 10}]", estimators='["symmetric"]', extra="", sigma=0.0):
    return SPEC.format(dim=dim, dx_over_h=1 / H_OVER_DX, levels=levels, sigma=sigma,
                       estimators=estimators, extra=extra)  # fmt: skip


@pytest.mark.parametrize("kwargs, says", [
    ({"estimators": '["standard"]'}, "estimator = 'symmetric'"),
    ({"dim": 1}, "2D or 3D"),
    ({"levels": "[0.11]"}, "scene poiseuille: .* whole number of at least 8"),
    ({"sigma": 0.1}, "starts on its lattice: sigma_over_dx must be 0"),
    ({"extra": 'operator = "brookshaw"'}, "scene.poiseuille.operator"),
    ({"extra": "viscous_time = 0.0"}, "scene.poiseuille.viscous_time"),
])  # fmt: skip
def test_a_channel_that_cannot_run_is_refused_before_any_work_naming_what_is_wrong(kwargs, says):
    text = _spec(**kwargs)
    if "viscous_time" in kwargs.get("extra", ""):
        text = text.replace("viscous_time = 0.05\n", "")
    with pytest.raises(SpecError, match=says):
        parse_spec(text)


def test_the_exact_flow_rate_is_the_mean_of_the_exact_profile():
    # given the exact profile at three times, its mean over y by the midpoint rule on 20000
    # cells (error O(δ²) ~ 1e-9 of the peak)
    y = (np.arange(20000) + 0.5) / 20000
    for t in (0.0, 1e-4, 2e-3):
        # then the closed-form mean is that mean
        assert exact_flow_rate(t, 80.0, 640.0) == pytest.approx(
            poiseuille_exact(y, t, 80.0, 640.0).mean(), abs=1e-8)


def test_a_channel_case_stores_the_errors_of_its_run(tmp_path, capsys):
    # given a 10² channel at h = 1.3Δx, Morris's operator, to 0.05 L²/ν, run as a campaign
    spec = parse_spec(_spec())
    out = tmp_path / "channel.h5"
    run_campaign(spec, out, MPI.COMM_SELF, quiet=True)
    (case,) = read_cases(out).values()
    stored = case["metrics"]
    # when the same run is made directly and its error recomputed from the exact series
    kernel = get_kernel("quintic")
    layers = wall_layers(kernel, 1 / H_OVER_DX)
    domain = poiseuille_domain(MPI.COMM_SELF, 2, 10, layers)
    state, law, _ = poiseuille(domain, 10, kernel, dx_over_h=1 / H_OVER_DX)
    t_end = 0.05 / law.nu
    while state.time < t_end * (1 - 1e-12):
        fluid_step(state, law, min(fluid_time_step(state, law), t_end - state.time))
    fluid = ~state.wall
    error = state.velocities[fluid].copy()
    error[:, 0] -= poiseuille_exact(state.positions[fluid, 1] - layers / 10, state.time, law.nu,
                                    law.body_force[0])  # fmt: skip
    domain.free()
    # then the stored error is that run's, bit for bit, after as many steps
    assert stored["steps"] == state.steps
    assert stored["channel_l2"] == math.sqrt(float((error**2).sum()) / len(error))
    # and the flow-rate series has a value at every step, starting from rest
    assert len(stored["flow_rate"]) == len(stored["times"]) == state.steps + 1
    assert stored["flow_rate"][0] == 0.0
    assert abs(stored["flow_rate_error"]) < 0.05
    # and the reducer's default metric for the file is the channel's velocity error
    assert default_metric(load_rows(out)) == "channel_l2"
    # when the campaign is run again, then nothing is computed again
    capsys.readouterr()
    run_campaign(spec, out, MPI.COMM_SELF)
    assert "1 already done, 0 to run" in capsys.readouterr().err


def test_a_long_run_says_where_it_is_unless_quiet(tmp_path, monkeypatch):
    import io

    from sphstudy.scenes import runs

    # given a run's progress due at every step (the interval is a minute of wall time)
    monkeypatch.setattr(runs, "HEARTBEAT_S", 0.0)
    spec = parse_spec(_spec())
    # when the channel runs as a campaign with a log, and again quietly into another file
    log = io.StringIO()
    run_campaign(spec, tmp_path / "a.h5", MPI.COMM_SELF, log=log)
    quiet = io.StringIO()
    run_campaign(spec, tmp_path / "b.h5", MPI.COMM_SELF, quiet=True, log=quiet)
    # then the first says, once a step, which run it is, its time and its steps
    (case,) = read_cases(tmp_path / "a.h5").values()
    lines = [s for s in log.getvalue().splitlines() if s.startswith("sphstudy: poiseuille n")]
    assert len(lines) == case["metrics"]["steps"]
    assert lines[0].startswith("sphstudy: poiseuille n = 10, morris: t = ")
    assert lines[-1].split(", ")[-2] == f"{case['metrics']['steps']:,} steps"
    # and the quiet run says nothing at all, nor does a run outside a campaign
    assert quiet.getvalue() == ""
    beat = runs.heartbeat("outside", MPI.COMM_SELF, every=0.0)
    beat(lambda: pytest.fail("where() called with nowhere to say it"))
