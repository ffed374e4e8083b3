"""Hostile specs and submit options (issue 33, findings 4, 14 and 15): each is refused
before any work, in one line that names the key or option, the value and what is allowed.

Everything here parses in process (no MPI, no run); the batch scripts are only rendered.
"""

import subprocess
from pathlib import Path

import pytest

from sphstudy.campaign.spec import SpecError, load_spec, parse_spec
from sphstudy.campaign.submit import MAX_TIME_MIN, _resources, plan_jobs, sbatch_value
from sphstudy.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "campaigns" / "demo.toml"

GRID = "[grid]\nkernel = ['cubic']\nh_over_lambda = [0.1]\nsigma_over_dx = [0.0]\n"


def _spec(grid="dx_over_h = [0.5]\n", name="'hostile'", extra=""):
    return f"[campaign]\nname = {name}\n{GRID}{grid}{extra}"


def _one_line(message):
    assert "\n" not in message, message
    return message


# ------------------------------------------------------------------ finding 4: round-off
@pytest.mark.parametrize(("grid", "axis", "a", "b"), [
    ("dx_over_h = [0.7, 0.7000000000000001]\n", "grid.dx_over_h", "0.7", "0.7000000000000001"),
    ("dx_over_h = [0.5]\ngrading = [0.3, 0.30000000000000004]\n", "grid.grading", "0.3",
     "0.30000000000000004"),
    # 0 and 1e-13 are far apart relatively, but the tables key rows to 12 decimals
    ("dx_over_h = [0.5]\ngrading = [0.0, 1e-13]\n", "grid.grading", "0.0", "1e-13"),
])  # fmt: skip
def test_axis_values_equal_to_round_off_are_refused_naming_the_axis_and_both(grid, axis, a, b):
    # given a float axis listing two values that differ only by round-off
    # when the spec is parsed
    with pytest.raises(SpecError) as info:
        parse_spec(_spec(grid))
    # then one line names the axis, both values and what to do
    message = _one_line(str(info.value))
    assert message.startswith(f"{axis} holds {a} and {b}")
    assert "equal to round-off" in message and "keep one of them" in message


def test_zip_rows_equal_to_round_off_are_refused_naming_the_rows():
    # given a zip whose two rows differ only by round-off in dx_over_h
    text = (_spec("") + "[[zip]]\naxes = ['dx_over_h', 'seed']\n"
            "values = [[0.7, 1], [0.7000000000000001, 1], [0.7000000000000001, 2]]\n")
    # when it is parsed, then the zip, the axis and both rows are named
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    message = _one_line(str(info.value))
    assert "zip[0].values (dx_over_h" in message and "[0.7, 1]" in message
    assert "[0.7000000000000001, 1]" in message and "equal to round-off" in message


def test_values_a_study_steps_through_are_kept_apart():
    # given axis values one part in a billion apart (far above round-off) and a zip that
    # repeats a dx_over_h exactly with another seed
    spaced = _spec("dx_over_h = [0.7, 0.7000000007]\n")
    zipped = _spec("") + "[[zip]]\naxes = ['dx_over_h', 'seed']\nvalues = [[0.7, 1], [0.7, 2]]\n"
    # then both parse, each value its own case
    assert len(parse_spec(spaced).cases) == 2
    assert len(parse_spec(zipped).cases) == 2


def test_a_stored_spec_that_broke_the_newer_rules_still_loads():
    # given a spec stored in a result file before these rules existed (max_cases=None)
    text = _spec("dx_over_h = [0.7, 0.7000000000000001]\n", name="'café'",
                 extra="[scene.glass]\nmax_steps = 50\n")  # fmt: skip
    # then it loads (so the file can still be merged), and a new spec is refused
    assert len(parse_spec(text, max_cases=None).cases) == 2
    with pytest.raises(SpecError):
        parse_spec(text)


# ------------------------------------------------------------------ finding 14: encoding
def test_a_spec_file_that_is_not_utf8_is_refused_naming_the_file_and_the_byte(tmp_path):
    # given a spec saved as Latin-1, an é on its third line
    path = tmp_path / "latin1.toml"
    path.write_bytes(_spec().replace("[grid]", "# café\n[grid]").encode("latin-1"))
    # when it is loaded
    with pytest.raises(SpecError) as info:
        load_spec(path)
    # then one line names the file, the byte and where it is
    message = _one_line(str(info.value))
    assert str(path) in message and "not UTF-8" in message
    assert "byte 0xe9 at line 3, column 6" in message


def test_the_cli_says_so_in_one_line_with_status_2(tmp_path, capsys):
    # given the same file given to `sphstudy plan`
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"[campaign]\nname = 'caf\xe9'\n")
    # then it exits 2 with one error line naming the file
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sphstudy: error: campaign spec ")
    assert str(path) in err and "line 2, column 12" in err


# ------------------------------------------------------------------ finding 15: the spec
def test_a_scene_table_no_case_uses_is_refused_naming_it_and_the_scenes_used():
    # given [scene.glass] keys in a campaign of lattices and slabs
    grid = "dx_over_h = [0.5]\nscene = ['lattice', 'free_surface']\n"
    text = _spec(grid, extra="[scene.glass]\nmax_steps = 50\n")
    # when it is parsed, then the table and the scenes the grid uses are named
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    message = _one_line(str(info.value))
    assert message.startswith("[scene.glass] is given but no case uses scene 'glass'")
    assert "['free_surface', 'lattice']" in message and "add 'glass' to grid.scene" in message
    # and without a scene axis the default is named as such
    with pytest.raises(SpecError, match=r"scenes are \['lattice'\] \(the default"):
        parse_spec(_spec(extra="[scene.free_surface]\nthickness_over_h = 8.0\n"))


@pytest.mark.parametrize("name", ["'café'", "'a\"b'", "\"a'b\"", "'two words'", '"a\\nb"',
                                  "'../up'", "''"])  # fmt: skip
def test_a_campaign_name_keeps_to_letters_digits_dash_and_underscore(name):
    # given a name with a non-ASCII letter, a quote, a space, a newline or a path
    with pytest.raises(SpecError) as info:
        parse_spec(_spec(name=name))
    # then one line names the key and the allowed characters
    message = _one_line(str(info.value))
    assert message.startswith("campaign.name = ")
    assert "ASCII letters, digits, '-' and '_'" in message


def test_names_of_letters_digits_dash_and_underscore_are_accepted():
    assert parse_spec(_spec(name="'Demo-3d_v2'")).name == "Demo-3d_v2"


# ------------------------------------------------------------------ finding 15: submit
def _sbatch_words(line, legacy=False):
    """The words sbatch reads from an ``#SBATCH`` line.

    After Slurm's src/sbatch/opt.c, ``_get_argument``: whitespace ends a word unless
    quoted, a backslash escapes the next character, an unquoted ``#`` ends the line.
    ``legacy``: Slurm before 17.11, where only ``"`` quotes and any ``#`` ends the line.
    """
    rest, words = line[len("#SBATCH"):], []
    while rest := rest.lstrip():
        word, quote, escape, j = [], None, False, 0
        while j < len(rest) and (quote or not rest[j].isspace()):
            c, j = rest[j], j + 1
            if escape:
                escape = False
            elif c == "\\":
                escape = True
                continue
            elif c == "#" and (legacy or not quote):
                return words + ["".join(word)] if word else words
            elif quote and c == quote:
                quote = None
                continue
            elif not quote and c in ('"' if legacy else "\"'"):
                quote = c
                continue
            word.append(c)
        assert quote is None, f"unmatched quote in {line!r}"
        words.append("".join(word))
        rest = rest[j:]
    return words


@pytest.mark.parametrize("value", ["compute", "a b", 'say "hi"', "it's", "back\\slash",
                                   "hash#tag", "é ü"])  # fmt: skip
@pytest.mark.parametrize("legacy", [False, True])
def test_an_sbatch_value_reads_back_as_given(value, legacy):
    # given a value with spaces, quotes, a backslash or a #, written on an #SBATCH line
    line = f"#SBATCH --account={sbatch_value('account', value)}"
    # then sbatch (old and new) reads exactly one word, the option and the value
    assert _sbatch_words(line, legacy) == [f"--account={value}"]


def test_a_log_path_with_spaces_and_percent_is_quoted_and_escaped(tmp_path):
    # given a result file in a folder whose name has a space, a # and a %
    folder = tmp_path / "my runs #1 100%"
    # when its script is rendered
    (job,) = plan_jobs(DEMO, folder / "demo.h5")
    (line,) = [ln for ln in job.script.splitlines() if ln.startswith("#SBATCH --output=")]
    # then sbatch reads one word, the folder's % doubled (Slurm's %% is a %), the job id a %j
    (word,) = _sbatch_words(line)
    assert word == f"--output={str(folder).replace('%', '%%')}/demo.slurm/campaign-%j.out"
    # and the script is still valid bash
    assert subprocess.run(["bash", "-n"], input=job.script, text=True).returncode == 0


@pytest.mark.parametrize(("option", "value"), [
    ("partition", "comp\n#SBATCH --wrap=id"), ("account", "p1\r"), ("partition", "a\tb"),
    ("account", "x\x1b[2J"),
])  # fmt: skip
def test_a_control_character_in_an_sbatch_value_is_refused(tmp_path, option, value):
    # given a site option holding a newline (which would inject an #SBATCH line) or another
    # control character; when the jobs are planned
    with pytest.raises(ValueError) as info:
        plan_jobs(DEMO, tmp_path / "x.h5", **{option: value})
    # then one line names the option and the character, and nothing is written
    message = _one_line(str(info.value))
    assert message.startswith(f"#SBATCH --{option} value ") and "control character" in message
    assert not (tmp_path / "x.slurm").exists()


def test_an_output_path_with_a_newline_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"^#SBATCH --output value .*control character '\\n'"):
        plan_jobs(DEMO, tmp_path / "a\nb" / "x.h5")


def test_submit_partition_injection_exits_2_and_prints_no_script(tmp_path, capsys):
    # given the injection of the issue, on the command line
    code = main(["submit", str(DEMO), "-o", str(tmp_path / "d.h5"), "--dry-run",
                 "--partition", "comp\n#SBATCH --wrap=id"])  # fmt: skip
    # then it exits 2 with one error line, and no script is printed
    out, err = capsys.readouterr()
    assert code == 2 and "--wrap" not in out and "#!/bin/bash" not in out
    assert err.count("\n") == 1 and "#SBATCH --partition value" in err


@pytest.mark.parametrize("launch", ["srun --mpi=none", "srun --mpi none",
                                    "/usr/bin/srun -n $SLURM_NTASKS --mpi=none"])  # fmt: skip
def test_a_launcher_of_unconnected_ranks_is_refused(tmp_path, launch):
    # given the launcher `submit --help` says never to use
    with pytest.raises(ValueError) as info:
        plan_jobs(DEMO, tmp_path / "x.h5", launch=launch)
    # then one line names the option and the launchers to use instead
    message = _one_line(str(info.value))
    assert message.startswith(f"--launch {launch!r}") and "srun --mpi=pmi2" in message


@pytest.mark.parametrize("launch", ["srun --mpi=pmi2", "srun --mpi=pmix",
                                    "mpirun -np $SLURM_NTASKS"])  # fmt: skip
def test_a_launcher_of_connected_ranks_is_written_as_given(tmp_path, launch):
    (job,) = plan_jobs(DEMO, tmp_path / "x.h5", launch=launch)
    assert f'SPHSTUDY_LAUNCH="{launch}"' in job.script


def test_a_launcher_with_a_trailing_newline_is_refused(tmp_path):
    with pytest.raises(ValueError, match="may hold only"):
        plan_jobs(DEMO, tmp_path / "x.h5", launch="srun --mpi=pmi2\n")


@pytest.mark.parametrize(("kwargs", "option", "allowed"), [
    ({"time_factor": float("nan")}, "--time-factor", "at least 1 (a safety factor) and at most"),
    ({"time_factor": -2.0}, "--time-factor", "at most 100"),
    ({"time_factor": float("inf")}, "--time-factor", "at most 100"),
    ({"min_time_min": 100_000_000}, "--min-time", f"at most {MAX_TIME_MIN} minutes (a year)"),
    ({"min_time_min": float("nan")}, "--min-time", "at least 1 minute"),
    ({"memory_budget_gib": float("nan")}, "--memory-budget-gib", "in (0, 1048576]"),
    ({"memory_budget_gib": -1.0}, "--memory-budget-gib", "in (0, 1048576]"),
])  # fmt: skip
def test_an_absurd_number_is_refused_naming_the_option_and_the_range(tmp_path, kwargs, option,
                                                                      allowed):
    # given a nan, a negative or a limit beyond a year; when the jobs are planned
    with pytest.raises(ValueError) as info:
        plan_jobs(DEMO, tmp_path / "x.h5", **kwargs)
    # then one line names the option and the allowed range
    message = _one_line(str(info.value))
    assert message.startswith(f"{option} must be") and allowed in message


def test_an_estimate_that_makes_the_limit_over_a_year_is_refused():
    # given a group the cost model puts at ten years
    rows = [{"particles": 1000, "seconds": 10 * 365 * 86400.0, "memory_bytes": 1}]
    # then the limit is refused, naming --time-factor and the way out
    with pytest.raises(ValueError, match=r"over a year; lower --time-factor, or split .*--array"):
        _resources(rows, 1, 1.0, 10)


@pytest.mark.parametrize("value", ["nan", "-1", "0", "inf", "lots"])
@pytest.mark.parametrize("command", ["run", "plan", "submit"])
def test_a_memory_budget_that_is_not_a_positive_number_is_refused(command, value, capsys):
    from sphstudy.cli import build_parser

    # given `sphstudy run|plan|submit SPEC --memory-budget-gib nan` (or negative, zero, …);
    # parsed only, so that a regression never runs or submits anything
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args([command, str(DEMO), "--memory-budget-gib", value])
    # then argparse stops it before the spec is read, naming the option and the range
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert f"argument --memory-budget-gib: must be a number of GiB in (0, 1048576], got " \
           f"{value!r}" in err


def test_a_valid_memory_budget_is_the_number_given():
    from sphstudy.cli import build_parser

    assert build_parser().parse_args(["run", "s.toml", "--memory-budget-gib", "0.5"]) \
        .memory_budget_gib == 0.5
