"""The command line as a user meets it: output, --help, and one-line errors."""

import json
import subprocess
import sys

import pytest

from sphstudy.cli import main


def test_theory_prints_ratio_and_errors(capsys):
    assert main(["theory", "--kernel", "cubic", "--dim", "3", "--dx-over-h", "0.5",
                 "--h-over-lambda", "0.05"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "estimate/exact" in out and "| standard |" in out and "| corrected |" in out
    assert "realised" in out


def test_theory_json_matches_the_python_api(capsys):
    import math

    from sphstudy.core.kernels import get_kernel
    from sphstudy.core.lattice import size_box
    from sphstudy.core.theory import predict

    # given the python API's prediction for a 1D quintic-spline lattice
    kernel = get_kernel("quintic")
    expected = predict(kernel, size_box(1, 0.8, 0.02, kernel.kappa))
    # when the same box is asked for on the command line as JSON
    assert main(["theory", "--kernel", "quintic", "--dim", "1", "--dx-over-h", "0.8",
                 "--h-over-lambda", "0.02", "--format", "json"]) == 0  # fmt: skip
    result = json.loads(capsys.readouterr().out)
    # then it holds every key of the API's answer with the same value (JSON writes a
    # float's repr, which reads back as the same double)
    assert result == expected
    assert result["method"] == "fourier" and result["dim"] == 1 and result["dx_over_h"] == 0.8
    # and the values are the mathematics', not only the API's: Ŵ of the quintic (M6)
    # spline in 1D is sinc⁶(kh/2) (Schoenberg 1946), and in 1D the error is along k, so
    # L2 = |ĝ·k/|k|² − 1| · rms cos(kx_a), the rms being √½ (measured to 4e-14 relative)
    kh = 2 * math.pi * result["h_over_lambda"]
    assert result["W_hat"] == pytest.approx((math.sin(kh / 2) / (kh / 2)) ** 6, rel=1e-14, abs=0)
    for name in ("standard", "shepard", "corrected"):
        assert result[f"l2_{name}"] == pytest.approx(
            abs(result[f"ratio_{name}"] - 1) * math.sqrt(0.5), rel=1e-12, abs=0), name


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--kernel", "cubik"], "unknown kernel 'cubik'; allowed: cubic"),
        (["--dx-over-h", "-0.5"], "dx_over_h must be a number in (0, 4]"),
        (["--dim", "4"], "dim must be one of (1, 2, 3)"),
        (["--h-over-lambda", "1e-5"], "exceeds the memory budget max_particles"),
    ],
)
def test_theory_bad_input_is_one_clear_line(args, message, capsys):
    assert main(["theory", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sphstudy: error: ") and message in err
    assert "Traceback" not in err


def test_console_script_help_explains_definitions():
    out = subprocess.run([sys.executable, "-m", "sphstudy.cli", "theory", "--help"],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    assert "Δx/h" in out and "h/λ" in out and "--method" in out


@pytest.mark.parametrize("command", ["reduce", "plot"])
def test_help_shows_a_single_per_cent_sign(command, capsys):
    # given the help of a command whose description speaks of 95% intervals
    with pytest.raises(SystemExit) as stop:
        main([command, "--help"])
    out = capsys.readouterr().out
    # then it reads "95%", as a person would write it, not the escaped "95%%"
    assert stop.value.code == 0
    assert "95%" in out and "%%" not in out


@pytest.mark.parametrize("command", ["reduce", "plot"])
@pytest.mark.parametrize("bounds", ["1:0", "0.05:0.05"])
def test_a_fit_range_that_holds_no_level_is_refused(command, bounds, capsys):
    # given a --fit-range whose low end is not below its high end
    with pytest.raises(SystemExit) as stop:
        main([command, "results.h5", "--fit-range", bounds])
    # then the command stops before reading anything, naming the option and the rule
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert "argument --fit-range" in err and "LO < HI" in err and repr(bounds) in err


def test_a_fit_range_open_at_either_end_is_accepted():
    from sphstudy.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["reduce", "r.h5", "--fit-range", "0.01:0.1"]).fit_range == (0.01, 0.1)
    assert parse(["plot", "r.h5", "--fit-range", ":0.1"]).fit_range == (float("-inf"), 0.1)
    assert parse(["plot", "r.h5", "--fit-range", "0.01:"]).fit_range == (0.01, float("inf"))
