"""Property-based robustness: every spec or parameter set gets a plan or one clear error.

Hypothesis draws campaign specs mixing valid and invalid keys, types and values
(and raw TOML damage); each must either parse into cases whose plan can be
computed, or raise :class:`SpecError` (or the plan's ValueError) with a
one-line message that names what is wrong.  Any other exception is a bug.
"""

import json
import math
import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphstudy.campaign.runner import plan_campaign
from sphstudy.campaign.spec import AXES, CAMPAIGN_KEYS, SpecError, parse_spec
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import size_box


# ------------------------------------------------------------------ a small TOML writer
def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)  # fmt: skip
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string for printable text
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _toml(doc) -> str:
    lines = []
    for table, body in doc.items():
        if isinstance(body, list):  # array of tables
            for block in body:
                lines.append(f"[[{table}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in block.items()]
        else:
            lines.append(f"[{table}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ strategies
_scalars = st.one_of(
    st.booleans(), st.integers(-5, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["cubic", "wendland_c4", "gaussian", "poly5", "nope", "", "float32",
                     "standard", "corrected", "summation", "sine", "gradient"]),
)  # fmt: skip
_valid = {
    "kernel": st.sampled_from(["cubic", "quintic", "wendland_c2", "wendland_c4", "poly3"]),
    "dx_over_h": st.floats(0.3, 1.5),
    "h_over_lambda": st.floats(0.02, 0.5),
    "sigma_over_dx": st.floats(0.0, 1.0),
    "estimator": st.sampled_from(["standard", "difference", "shepard", "corrected", "rk1"]),
    "volume": st.sampled_from(["nominal", "summation"]),
    "seed": st.integers(0, 3),
}
_wild = {  # plausible-looking values, some out of range or misspelt
    "kernel": st.sampled_from(["cubic", "gaussian", "poly99", "bogus", ""]),
    "dx_over_h": st.floats(allow_nan=True, allow_infinity=True),
    "h_over_lambda": st.floats(-1e-3, 2.0) | st.floats(1e-300, 1e-5),
    "sigma_over_dx": st.floats(-0.5, 3.0),
    "estimator": st.sampled_from(["standard", "corected", "laplacian"]),
    "volume": st.sampled_from(["nominal", "exact"]),
    "seed": st.integers(-(2**70), 2**70),
}
_key_names = st.sampled_from(sorted(CAMPAIGN_KEYS) + ["nmae", "grid"])
_axis_names = st.sampled_from(sorted(AXES) + ["kernal", "precision"])


def _mutations():
    return st.sampled_from(["campaign_value", "junk_key", "axis_values", "drop_axis",
                            "exclude", "couple", "name", "damage"])


@st.composite
def specs(draw):
    """A valid spec, then zero to two mutations of the kinds users make."""
    campaign = {"name": "prop", "dim": draw(st.sampled_from([1, 2, 3])),
                "max_particles": 20_000}  # plans stay small; larger boxes must be refused
    grid = {axis: draw(st.lists(_valid[axis], min_size=1, max_size=2, unique=True))
            for axis in ("kernel", "dx_over_h", "h_over_lambda", "sigma_over_dx")}
    for axis in draw(st.lists(st.sampled_from(["estimator", "volume", "seed"]), unique=True)):
        grid[axis] = draw(st.lists(_valid[axis], min_size=1, max_size=2, unique=True))
    doc = {"campaign": campaign, "grid": grid}
    damage = False
    for kind in draw(st.lists(_mutations(), max_size=2)):
        if kind == "campaign_value":
            campaign[draw(_key_names)] = draw(_scalars | st.lists(_scalars, max_size=3))
        elif kind == "junk_key":
            campaign[draw(st.sampled_from(["nmae", "ranks", "Dim"]))] = draw(_scalars)
        elif kind == "axis_values":
            axis = draw(_axis_names)
            grid[axis] = draw(st.lists(_wild.get(axis, _scalars) | _scalars, max_size=2))
        elif kind == "drop_axis":
            grid.pop(draw(st.sampled_from(sorted(grid))), None)
        elif kind == "exclude":
            doc["exclude"] = [{draw(_axis_names): draw(_scalars)}]
        elif kind == "couple":
            doc["couple"] = [{"axis": draw(st.sampled_from(["dx_over_h", "seed"])),
                              "of": "h_over_lambda", "rule": draw(st.sampled_from(["power", "x"])),
                              "exponent": draw(st.floats(-2, 2)),
                              "coefficient": draw(st.floats(0.1, 2))}]
            grid.pop(doc["couple"][0]["axis"], None) if draw(st.booleans()) else None
        elif kind == "name":
            campaign["name"] = draw(st.sampled_from(["a/b", "", "..", "x" * 300]))
        else:
            damage = True
    text = _toml(doc)
    if damage:
        cut = draw(st.integers(0, len(text)))
        text = text[:cut] + draw(st.sampled_from(["=", "[", "\"", "]]", "\n[grid]\n"])) + text[cut:]
    return text


def _one_clear_line(message: str):
    assert message and "\n" not in message.strip(), message
    assert "Traceback" not in message


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs())
def test_every_spec_gets_a_plan_or_one_clear_error(text):
    # given any spec text, when it is parsed and planned
    try:
        campaign = parse_spec(text, "prop.toml")
    except SpecError as exc:
        # then a refusal is one line that names a key, an axis or the TOML position
        _one_clear_line(str(exc))
        assert re.search(r"campaign|grid|zip|couple|exclude|axis|case|TOML|table|key", str(exc))
        return
    assert campaign.cases
    try:
        rows = plan_campaign(campaign, 1 * 2**30)
    except ValueError as exc:  # over the memory budget: refused before anything runs
        _one_clear_line(str(exc))
        assert "memory" in str(exc) or "budget" in str(exc)
        return
    # and an accepted spec has a plan covering every case, within the particle budget (a
    # sampled box, fewer targets than particles, is never built, so it may exceed it)
    assert sum(r["cases"] for r in rows) == len(campaign.cases)
    targets = campaign.settings.get("targets", 0)
    assert all(r["particles"] <= campaign.settings["max_particles"]
               or 0 < targets < r["particles"] for r in rows)  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(dim=st.integers(-1, 4), dx_over_h=st.floats(allow_nan=True, allow_infinity=True),
       h_over_lambda=st.floats(allow_nan=True, allow_infinity=True),
       kernel=st.sampled_from(["cubic", "quintic", "wendland_c6", "poly7"]))
def test_every_box_parameter_set_gets_a_box_or_a_named_refusal(dim, dx_over_h, h_over_lambda,
                                                              kernel):
    # given any box parameters, when the box is sized
    kappa = get_kernel(kernel).kappa
    try:
        geom = size_box(dim, dx_over_h, h_over_lambda, kappa, max_particles=10**6)
    except ValueError as exc:
        # then a refusal names the parameter at fault
        _one_clear_line(str(exc))
        assert re.search(r"dim|dx_over_h|h_over_lambda|support|particles|box", str(exc)), exc
        return
    # and a box holds the support, respects the budget and realises h/λ within one particle
    assert geom.n_particles <= 10**6
    assert geom.box_length > 2 * geom.support_radius
    assert abs(geom.h_over_lambda / h_over_lambda - 1) <= 1.0 / geom.n + 1e-12
