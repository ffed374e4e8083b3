"""Adding a gradient estimator is its registry entry (with its sums) and its finishing
function, nothing else: shown end to end with the dummy of ``tests/dummy_estimator.py``,
which is registered in a fresh process before the rest of the package is imported (the
names derived from the registry are module constants), then summed by every generated
pass, run by a campaign, stored, reduced, tabled and estimated through the API.

The dummy is the difference form summed in one piece, so its truth is ``difference`` to
round-off: both add the same terms, V_b A_b ∇W − A_a V_b ∇W against V_b (A_b − A_a) ∇W,
so they differ by the rounding of sums of about N terms of size |A|·|Σ V ∇W|, a few
hundred ε of the largest gradient here (N ≲ 40 neighbours; the bound below is 1e-12).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_extending import SPEC as METRIC_SPEC

ROOT = Path(__file__).resolve().parents[1]
ROUND_OFF = 1e-12
# the dummy metric's campaign, with the dummy beside its truth
SPEC = METRIC_SPEC.replace('estimator = ["standard", "corrected"]',
                           'estimator = ["difference", "dummy"]')
assert SPEC != METRIC_SPEC

_SCRIPT = r'''
import json, sys
import numpy as np
from tests.dummy_estimator import NAME, register

register()  # before anything else of the package

from mpi4py import MPI
import sphstudy
from sphstudy.analysis.reduce import load_rows, reduce
from sphstudy.analysis.tables import render_reduction
from sphstudy.campaign.runner import run_campaign
from sphstudy.campaign.spec import parse_spec
from sphstudy.campaign.store import load, read_cases
from sphstudy.core.estimators import H_FORMS
from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from sphstudy.core.passes import _LOADED

rng = np.random.default_rng(3)
n, n_targets, dim = 300, 80, 2
positions = rng.random((n, dim))
volumes = np.full(n, 1.0 / n)
field = np.sin(3.0 * positions[:, 0] + 1.0) + np.cos(2.0 * positions[:, 1])
kernel = get_kernel("cubic")
h = 0.15
h_varied = h * (1.0 + 0.2 * rng.random(n))
out = {}


def gap(hh, gradients, values=field, **kw):
    g = evaluate(positions, n_targets, volumes, values, [kernel], hh, gradients, **kw)
    g = g.gradients[kernel.label]
    if "difference" not in gradients:
        return float(np.max(np.abs(g[NAME])))
    return float(np.max(np.abs(g[NAME] - g["difference"])) / np.max(np.abs(g["difference"])))


def loaded():
    return sorted({p.py_func.__name__ for p in _LOADED.values()})


out["one_h"] = gap(h, ("difference", NAME))
out["one_h_passes"] = loaded()
out["pair_symmetric"] = {f: gap(h_varied, ("difference", NAME), h_form=f) for f in H_FORMS}
out["pair_symmetric_passes"] = loaded()
out["general"] = gap(h_varied, ("shepard", "difference", NAME))
out["general_passes"] = loaded()
ones = np.ones(n)
out["constant"] = [gap(h, (NAME,), ones), gap(h_varied, (NAME,), ones),
                   gap(h_varied, ("shepard", NAME), ones)]

spec = parse_spec(sys.argv[2])
path = sys.argv[1]
run_campaign(spec, path, MPI.COMM_WORLD, quiet=True)
records = read_cases(path)
l2 = {}
for rec in records.values():
    key = (rec["geometry"]["h_over_lambda"], rec["params"]["seed"])
    l2.setdefault(key, {})[rec["params"]["estimator"]] = rec["metrics"]["l2"]
out["campaign_l2"] = [[v["difference"], v[NAME]] for v in l2.values()]
frame = load(path)
out["table_estimators"] = sorted(set(frame["estimator"]))
red = reduce(load_rows(path), along="h_over_lambda", metric="l2")
out["reduced_estimators"] = sorted({b.key["estimator"] for b in red.blocks})
out["rendered"] = render_reduction(red, "md")
api = sphstudy.estimate(positions, h, field, box=1.0, gradients=("difference", NAME))
out["api"] = float(np.max(np.abs(api.gradients[NAME] - api.gradients["difference"]))
                   / np.max(np.abs(api.gradients["difference"])))
print(json.dumps(out))
'''


# the dummy's registry is a new one, so every pass it takes is compiled afresh (~40 s)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dummy_run(tmp_path_factory):
    # given the dummy registered in a fresh process (its sums and finishing function only),
    # when that process evaluates it through every pass, runs a campaign and reads it back
    tmp = tmp_path_factory.mktemp("dummy")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(tmp / "dummy.h5"), SPEC], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=900)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_generated_pass_sums_a_registered_estimator(dummy_run):
    # then at one h (the specialised pass), with an h per particle in every form (the
    # pair-symmetric pass) and beside a sum that pass cannot take (the general pass), the
    # dummy is the difference form to round-off
    assert dummy_run["one_h"] <= ROUND_OFF
    assert "full_pass" in dummy_run["one_h_passes"]
    assert all(gap <= ROUND_OFF for gap in dummy_run["pair_symmetric"].values())
    assert "pair_symmetric_pass" in dummy_run["pair_symmetric_passes"]
    assert dummy_run["general"] <= ROUND_OFF
    assert "general_pass" in dummy_run["general_passes"]
    # and it differentiates a constant exactly, in each pass (its declared consistency)
    assert dummy_run["constant"] == [0.0, 0.0, 0.0]


def test_a_registered_estimator_reaches_the_store_the_reducer_the_tables_and_the_api(dummy_run):
    # then every campaign case of the dummy has the l2 error of its difference twin (the
    # same particles and field) to round-off, and the file, the reduction, its table and
    # sphstudy.estimate all carry it by name
    assert len(dummy_run["campaign_l2"]) == 3
    for difference, dummy in dummy_run["campaign_l2"]:
        assert abs(dummy - difference) <= ROUND_OFF * difference
    assert dummy_run["table_estimators"] == ["difference", "dummy"]
    assert dummy_run["reduced_estimators"] == ["difference", "dummy"]
    assert "dummy" in dummy_run["rendered"]
    assert dummy_run["api"] <= ROUND_OFF
