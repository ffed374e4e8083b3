"""Campaign specs: every shipped example parses; every mistake is one clear line."""

from pathlib import Path

import pytest

from sphstudy.campaign.spec import SpecError, load_spec, parse_spec

CAMPAIGNS = sorted((Path(__file__).resolve().parents[1] / "campaigns").glob("*.toml"))
MINIMAL = """
[campaign]
name = "m"
[grid]
kernel = ["cubic", "quintic"]
dx_over_h = [0.5, 0.7]
h_over_lambda = [0.1]
sigma_over_dx = [0.0, 0.2]
"""


@pytest.mark.parametrize("path", CAMPAIGNS, ids=lambda p: p.name)
def test_every_shipped_campaign_parses(path):
    campaign = load_spec(path)
    assert campaign.cases and campaign.name


def test_minimal_grid_is_a_complete_campaign_with_the_defaults():
    campaign = parse_spec(MINIMAL)
    assert len(campaign.cases) == 2 * 2 * 1 * 2
    p = campaign.cases[0].params
    assert (p["dim"], p["test_function"], p["direction"], p["amplitude"]) == (3, "sine",
                                                                             [1, 0, 0], 1.0)
    assert (p["estimator"], p["volume"], p["seed"], p["precision"]) == ("standard", "nominal",
                                                                       0, "float64")


def test_case_identity_is_stable_and_names_are_readable():
    a, b = parse_spec(MINIMAL), parse_spec(MINIMAL.replace('"m"', '"other"'))
    assert [c.case_id for c in a.cases] == [c.case_id for c in b.cases]
    assert len({c.case_id for c in a.cases}) == len(a.cases)
    assert a.cases[0].name == "cubic_dxh0.5_hl0.1_sig0_standard_nominal_seed0"


def test_zipped_axes_move_together():
    spec = MINIMAL.replace("dx_over_h = [0.5, 0.7]\nh_over_lambda = [0.1]\n", "") + """
[[zip]]
axes = ["dx_over_h", "h_over_lambda"]
values = [[0.9, 0.1], [0.7, 0.05]]
"""
    pairs = {(c.params["dx_over_h"], c.params["h_over_lambda"]) for c in parse_spec(spec).cases}
    assert pairs == {(0.9, 0.1), (0.7, 0.05)}


def test_power_law_coupling_gives_the_seed_path():
    # Δx/h ∝ (h/λ)^(1/10), the seed's "tuning Δx/h and h/λ together"
    spec = MINIMAL.replace("dx_over_h = [0.5, 0.7]\n", "").replace(
        "h_over_lambda = [0.1]", "h_over_lambda = [0.1, 0.01]") + """
[[couple]]
axis = "dx_over_h"
of = "h_over_lambda"
rule = "power"
coefficient = 0.9
reference = 0.1
exponent = 0.1
"""
    values = {c.params["h_over_lambda"]: c.params["dx_over_h"] for c in parse_spec(spec).cases}
    assert values[0.1] == pytest.approx(0.9)
    assert values[0.01] == pytest.approx(0.9 * 0.1**0.1)


def test_exclusions_drop_combinations():
    spec = MINIMAL + '\n[[exclude]]\nkernel = "quintic"\nsigma_over_dx = 0.2\n'
    cases = parse_spec(spec).cases
    assert len(cases) == 6
    assert not any(c.params["kernel"] == "quintic" and c.params["sigma_over_dx"] == 0.2
                   for c in cases)  # fmt: skip


MALFORMED = [
    ("[campaign\nname='x'", "not valid TOML"),
    ("[grid]\nkernel=['cubic']", "missing table [campaign]"),
    ("[campaign]\ndim=3", "campaign.name is required"),
    ("[campaign]\nname='x'\ncolour='red'", "unknown key campaign.colour; allowed:"),
    ("[campaign]\nname='x'\ndim=4", "campaign.dim = 4 is not allowed; expected one of [1, 2, 3]"),
    ("[campaign]\nname='x'\ndim='three'", "campaign.dim: expected int, got 'three'"),
    ("[campaign]\nname='../up'", "campaign.name = '../up' is not allowed"),
    ("[campaign]\nname='x'\nprecision='float16'", "campaign.precision = 'float16'"),
    ("[campaign]\nname='x'\n[grid]\nkernel=['cubik']", "grid.kernel[0] = 'cubik' is not allowed"),
    ("[campaign]\nname='x'\n[grid]\ndx_over_h=[-0.5]", "grid.dx_over_h[0] = -0.5 is not allowed"),
    ("[campaign]\nname='x'\n[grid]\nsigma_over_dx=[-1.0]", "grid.sigma_over_dx[0] = -1.0"),
    ("[campaign]\nname='x'\n[grid]\nkernel=[]", "grid.kernel: an axis is a non-empty list"),
    ("[campaign]\nname='x'\n[grid]\nsmoothing=[1]", "unknown axis grid.smoothing; allowed:"),
    ("[campaign]\nname='x'\n[grid]\nkernel=['cubic']\ndx_over_h=[0.5]\nh_over_lambda=[0.1]",
     "axis 'sigma_over_dx' is not given"),
    ("[campaign]\nname='x'\n[grid]\nkernel=['cubic','cubic']", "lists a value twice"),
    ("[campaign]\nname='x'\n[results]\na=1", "unknown table [results]"),
    ("[campaign]\nname='x'\n[grid]\nestimator=['bonet']", "grid.estimator[0] = 'bonet'"),
    ("[campaign]\nname='x'\ndirection=[1,0]", "must have dim = 3 entries"),
]
COMPLETE = "\n[grid]\nkernel=['cubic']\ndx_over_h=[0.5]\nh_over_lambda=[0.1]\nsigma_over_dx=[0.0]\n"
MALFORMED_BLOCKS = [  # (block, message, axis the block takes over from the grid)
    ("[[couple]]\naxis='dx_over_h'\nof='h_over_lambda'\nrule='power'\nexponent='1/10'",
     "couple[0].exponent: expected float", "dx_over_h"),  # expressions are never evaluated
    ("[[couple]]\naxis='dx_over_h'\nof='h_over_lambda'\nrule='exp'\nexponent=1.0",
     "couple[0].rule = 'exp'; allowed: ['power']", "dx_over_h"),
    ("[[couple]]\naxis='sigma_over_dx'\nof='h_over_lambda'\nrule='power'\nexponent=1.0",
     "is set by the rule; remove it", None),
    ("[[zip]]\naxes=['seed', 'volume']\nvalues=[[0]]", "zip[0].values[0] must have 2 entries",
     None),
    ("[[exclude]]\nkernel='nope'", "exclude[0].kernel = 'nope' is not allowed", None),
    ("[[exclude]]\nkernel='cubic'", "the campaign has no cases", None),
    # a repeated zip row is a duplicate, whatever axes other scenes read (grading)
    ("[[zip]]\naxes=['dx_over_h', 'seed']\nvalues=[[0.8, 1], [0.8, 1]]", "duplicate case",
     "dx_over_h"),
]


@pytest.mark.parametrize(("text", "message"), MALFORMED)
def test_malformed_spec_gives_one_clear_line(text, message):
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("block", "message", "taken"), MALFORMED_BLOCKS)
def test_malformed_blocks_give_one_clear_line(block, message, taken):
    grid = COMPLETE.replace(f"{taken}=[0.5]\n", "") if taken else COMPLETE
    with pytest.raises(SpecError) as info:
        parse_spec("[campaign]\nname='x'" + grid + block)
    assert message in str(info.value)


def test_impossible_case_is_refused_with_the_case_named():
    spec = MINIMAL.replace("h_over_lambda = [0.1]", "h_over_lambda = [0.0005]")
    with pytest.raises(SpecError, match=r"case cubic_dxh0.5_hl0.0005.* cannot be built: .*budget"):
        parse_spec(spec)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(SpecError, match="cannot read campaign spec"):
        load_spec(tmp_path / "nope.toml")


def test_the_spec_layer_loads_no_numerics():
    import subprocess
    import sys

    # given a fresh interpreter that parses and expands a shipped spec of two scenes
    code = ("import sys; from sphstudy.campaign.spec import load_spec; "
            "load_spec('campaigns/scenes.toml');"
            "print(sorted(m for m in ('numba', 'scipy', 'mpi4py', 'sphstudy.core.operators') "
            "if m in sys.modules))")  # fmt: skip
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=root, timeout=120)  # fmt: skip
    # then neither numba, scipy, MPI nor the estimator passes were imported
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("targets, refused", [(1, False), (32768, True), (10**6, True)])
def test_targets_that_cover_the_box_keep_it_within_the_particle_budget(targets, refused):
    # given a 32³ box (32,768 particles) over a 20,000-particle budget, and some targets
    spec = ('[campaign]\nname = "t"\ndim = 3\nmax_particles = 20000\n'
            f'targets = {targets}\n[grid]\nkernel = ["cubic"]\ndx_over_h = [0.5]\n'
            'h_over_lambda = [0.0625]\nsigma_over_dx = [0.0]\n')  # fmt: skip
    if not refused:
        # then fewer targets than particles are sampled: the box is never built, so it may
        # exceed the budget
        assert parse_spec(spec).cases
        return
    # then as many targets as particles or more evaluate the whole box, which is refused
    # naming both settings
    with pytest.raises(SpecError, match=r"campaign\.targets.*campaign\.max_particles"):
        parse_spec(spec)


@pytest.mark.parametrize("value", ['["bogus"]', '["nearest", "nearest"]', "[1]", "[{a = 1}]",
                                   '"nearest"'])
def test_a_disorder_statistics_setting_outside_its_names_is_refused_naming_them(value):
    # given a campaign whose disorder_statistics names no statistic, one twice, or no list
    spec = MINIMAL.replace('name = "m"', f'name = "m"\ndisorder_statistics = {value}')
    # then parsing stops with one line naming the key and what it may be
    with pytest.raises(SpecError) as err:
        parse_spec(spec)
    message = str(err.value)
    assert "campaign.disorder_statistics" in message and "\n" not in message
    if value.startswith("["):
        assert "['zeroth_moment', 'matrix_deviation', 'nearest']" in message


def test_disorder_statistics_default_to_all_and_may_be_none():
    # given the minimal campaign, and the same asking for no statistics
    default = parse_spec(MINIMAL).settings["disorder_statistics"]
    none = parse_spec(MINIMAL.replace('name = "m"', 'name = "m"\ndisorder_statistics = []'))
    # then all three are measured by default (as before the setting existed), none when asked
    assert default == ["zeroth_moment", "matrix_deviation", "nearest"]
    assert none.settings["disorder_statistics"] == []
    # and it is a setting a result file must agree on
    assert "disorder_statistics" in none.fixed_settings
