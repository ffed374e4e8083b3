"""The Taylor–Green vortex as a campaign scene (issue 36): spec, refusals, run, record.

As for the shock tube (tests/test_tube_scene.py), the campaign machinery must carry a run
unchanged: a case's stored errors are those of the same run made directly, recomputed here
from its final state with the exact field (same machine, same code path: bit identity is a
real promise), the Morris operator conserves momentum to round-off in the periodic box,
and a resumed campaign computes nothing again.
"""

import math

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
    taylor_green,
    taylor_green_exact,
)
from sphstudy.parallel.domain import Domain
from sphstudy.scenes.vortex import decay_rate

H_OVER_DX = 1.3
SPEC = """[campaign]
name = "vortex-test"
dim = {dim}

[grid]
scene = ["taylor_green"]
kernel = ["quintic"]
dx_over_h = [{dx_over_h}]
h_over_lambda = {levels}
sigma_over_dx = [0.0]
estimator = {estimators}

[scene.taylor_green]
t_end = 0.02
fit_from = 0.0
{extra}
"""


def _spec(dim=2, levels=f"[{H_OVER_DX / 12}]", estimators='["symmetric"]', extra=""):
    return SPEC.format(dim=dim, dx_over_h=1 / H_OVER_DX, levels=levels,
                       estimators=estimators, extra=extra)  # fmt: skip


@pytest.mark.parametrize("kwargs, says", [
    ({"estimators": '["standard"]'}, "estimator = 'symmetric'"),
    ({"dim": 1}, "2D or 3D"),
    ({"levels": "[0.11]"}, "whole number of at least 8"),
    ({"extra": "fit_from = 0.5"}, "must be below t_end"),
    ({"extra": 'operator = "brookshaw"'}, "scene.taylor_green.operator"),
])  # fmt: skip
def test_a_vortex_that_cannot_run_is_refused_before_any_work_naming_what_is_wrong(kwargs, says):
    text = _spec(**kwargs)
    if "fit_from" in kwargs.get("extra", ""):
        text = text.replace("fit_from = 0.0\n", "")
    with pytest.raises(SpecError, match=says):
        parse_spec(text)


def test_a_vortex_case_stores_the_errors_of_its_run_and_conserves_momentum(tmp_path, capsys):
    # given a 12² vortex at h = 1.3Δx, Morris's operator, to t = 0.02, run as a campaign
    spec = parse_spec(_spec())
    out = tmp_path / "vortex.h5"
    run_campaign(spec, out, MPI.COMM_SELF, quiet=True)
    (case,) = read_cases(out).values()
    stored = case["metrics"]
    # when the same run is made directly and its error recomputed from the exact field
    domain = Domain(MPI.COMM_SELF, 2, 12, 1.0)
    state, law = taylor_green(domain, 12, get_kernel("quintic"), 100.0, "morris",
                              1 / H_OVER_DX)  # fmt: skip
    while state.time < 0.02 * (1 - 1e-12):
        fluid_step(state, law, min(fluid_time_step(state, law), 0.02 - state.time))
    error = state.velocities - taylor_green_exact(state.positions, state.time, law.nu)
    amplitude = math.exp(-8 * math.pi**2 * law.nu * state.time)
    domain.free()
    # then the stored velocity error is that run's, bit for bit, after as many steps
    assert stored["steps"] == state.steps
    # (the same sum: Σ over particles and components, over the count)
    assert stored["velocity_l2"] == math.sqrt(float((error**2).sum()) / len(error)) / (
        amplitude / math.sqrt(2))  # fmt: skip
    # and the pair-antisymmetric Morris form keeps the zero total momentum to round-off
    assert stored["momentum_change"] < 1e-13
    # and the kinetic energy series has a value at every step
    assert len(stored["kinetic_energy"]) == len(stored["times"]) == state.steps + 1
    # and the reducer's default metric for the file is the velocity error
    assert default_metric(load_rows(out)) == "velocity_l2"
    # when the campaign is run again, then nothing is computed again
    capsys.readouterr()
    run_campaign(spec, out, MPI.COMM_SELF)
    assert "1 already done, 0 to run" in capsys.readouterr().err


def test_a_jittered_vortex_with_the_transport_velocity_records_the_change_of_its_momentum(
        tmp_path):  # fmt: skip
    # given the 12² vortex from a jittered start (its total momentum not zero at t = 0) with
    # the transport velocity, run as a campaign
    spec = parse_spec(_spec(extra="transport = 1.0\nbackground = 0.0").replace(
        "sigma_over_dx = [0.0]", "sigma_over_dx = [0.1]"))  # fmt: skip
    out = tmp_path / "vortex.h5"
    run_campaign(spec, out, MPI.COMM_SELF, quiet=True)
    (case,) = read_cases(out).values()
    # when the same run is made directly
    domain = Domain(MPI.COMM_SELF, 2, 12, 1.0)
    state, law = taylor_green(domain, 12, get_kernel("quintic"), 100.0, "morris",
                              1 / H_OVER_DX, sigma_over_dx=0.1, seed=0, background=0.0,
                              transport=1.0)  # fmt: skip
    start = law.mass * state.velocities.sum(axis=0)
    while state.time < 0.02 * (1 - 1e-12):
        fluid_step(state, law, min(fluid_time_step(state, law), 0.02 - state.time))
    domain.free()
    scale = law.mass * float(((state.velocities**2).sum(axis=1) ** 0.5).sum())
    # then its momentum at the start is far from round-off, and the stored change from it is
    # round-off: the transport velocity's stress is pair-antisymmetric like the "+" force
    assert math.hypot(*start) > 1e-6 * scale
    assert case["metrics"]["momentum_change"] < 1e-13
    assert case["metrics"]["steps"] == state.steps


def test_the_decay_rate_is_the_slope_of_the_rms_speed_inside_its_window_only():
    # given kinetic energies of an RMS speed decaying at 0.8 up to t = 1 and at 3.0 after
    times = [0.05 * i for i in range(41)]
    speed = [math.exp(-0.8 * t) if t <= 1.0 else math.exp(-0.8 - 3.0 * (t - 1.0)) for t in times]
    energies = [0.5 * 2.0 * u * u for u in speed]  # E = ½ M u², M = 2
    # then inside [0.2, 1] the rate is 0.8 to round-off, whatever the mass's scale, and the
    # window's end keeps the faster decay out; past it the rate is 3.0
    assert decay_rate(times, energies, 2.0, 0.2, 1.0) == pytest.approx(0.8, rel=1e-12)
    assert decay_rate(times, energies, 7.0, 0.2, 1.0) == pytest.approx(0.8, rel=1e-12)
    assert decay_rate(times, energies, 2.0, 1.0) == pytest.approx(3.0, rel=1e-12)
    # and with fewer than two samples there is no rate
    assert math.isnan(decay_rate(times, energies, 2.0, 1.96, 1.99))
