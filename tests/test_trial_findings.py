"""Inputs of the repeated hostile trial (tools/hostile_trial.py) that were not clean: each is
now refused in one line naming the option or key (issue 33)."""

import pytest

from sphstudy import cli
from sphstudy.campaign.spec import SpecError, parse_spec


@pytest.mark.parametrize("argv, named", [
    (["case", "--dump", ""], "--dump needs a file name"),
    (["plot", "missing.h5", "--kind", "pie", "-o", "figs"], "--kind: 'pie' is not one of"),
    (["theory", "--direction", "x"], "--direction: expected comma-separated integers"),
])  # fmt: skip
def test_a_bad_option_value_is_one_line_naming_the_option(argv, named, capsys, tmp_path,
                                                          monkeypatch):  # fmt: skip
    # given a command line with one malformed option value
    monkeypatch.chdir(tmp_path)
    # when run, then the status is 2 and stderr is one line naming the option
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err, err
    assert not (tmp_path / "figs").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "0.5,-inf"])
def test_case_numbers_must_be_finite_and_the_option_is_named(value, capsys):
    # given a non-finite Δx/h for `sphstudy case`, then argparse refuses it naming the option
    with pytest.raises(SystemExit) as stop:
        cli.main(["case", "--dx-over-h", value])
    assert stop.value.code == 2
    assert "--dx-over-h: expected finite numbers" in capsys.readouterr().err


def test_plan_simulate_refuses_a_world_of_no_ranks(tmp_path, capsys):
    # given a valid spec and --simulate with a world size of 0
    spec = tmp_path / "s.toml"
    spec.write_text('[campaign]\nname = "s"\n[grid]\nkernel = ["cubic"]\ndx_over_h = [0.7]\n'
                    'h_over_lambda = [0.1]\nsigma_over_dx = [0.0]\n')  # fmt: skip
    # when planned, then --ranks is named with what it must be
    assert cli.main(["plan", str(spec), "--simulate", "--ranks", "0"]) == 2
    assert "--ranks: every world size must be ≥ 1" in capsys.readouterr().err


GRID = 'kernel = ["cubic"]\ndx_over_h = [0.7]\nh_over_lambda = [0.1]\nsigma_over_dx = [0.0]\n'


def test_an_axis_no_scene_reads_is_refused_not_dropped():
    # given grading values in a campaign of lattices only (no graded scene reads them)
    text = f'[campaign]\nname = "g"\n[grid]\n{GRID}grading = [0.3, 0.6]\n'
    # then the spec is refused naming the axis and the scenes that read it, instead of
    # planning fewer cases than its grid says
    with pytest.raises(SpecError, match=r"grid axis 'grading' = \[0.3, 0.6\] is read by no "
                                        r"scene of this campaign.*\['graded'\]"):  # fmt: skip
        parse_spec(text)
    # and its default written out is harmless
    parse_spec(f'[campaign]\nname = "g"\n[grid]\n{GRID}grading = [0.0]\n')


def test_a_campaign_name_longer_than_a_file_name_allows_is_refused():
    # given a name of 101 letters (it becomes <name>.slurm and job names)
    with pytest.raises(SpecError, match="at most 100 ASCII letters"):
        parse_spec(f'[campaign]\nname = "{"a" * 101}"\n[grid]\n{GRID}')
    parse_spec(f'[campaign]\nname = "{"a" * 100}"\n[grid]\n{GRID}')


def test_reduce_of_a_directory_is_one_line(tmp_path, capsys):
    # given a directory where a result file is expected
    (tmp_path / "res.h5").mkdir()
    # when reduced, then one line says what it is and what to give
    assert cli.main(["reduce", str(tmp_path / "res.h5")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "it is a directory" in err, err
