r"""Compare sphstudy's gradients with PySPH's, particle by particle; write the JSON report.

::

    .venv/bin/python tools/crosscheck/compare.py results/crosscheck/sphstudy.npz \
        results/crosscheck/pysph.npz --json report/crosscheck.json

Per estimator, over all particles a and components i, with :math:`\hat g` sphstudy's and
:math:`g^{\rm P}` PySPH's gradient:

* ``max_abs_diff`` :math:`= \max_{a,i} |\hat g_{a,i} - g^{\rm P}_{a,i}|`;
* ``max_rel_diff`` :math:`=` ``max_abs_diff`` :math:`/ \max_{a,i}|\hat g_{a,i}|` — the
  difference on the scale of the estimate, the number the tolerance applies to.

The kernels are compared first, as :math:`\max_r|W^{\rm s} - W^{\rm P}| / \max_r W^{\rm s}`
and the same for :math:`\partial W/\partial r`: if the two codes' cubic splines differed
(another h convention or normalisation) every gradient would differ for that reason alone.

Exits 1 when any relative difference exceeds ``TOLERANCE``, or when a control run of
``pysph_side.py --controls`` (PySPH's default correction gate; no periodicity), which must
disagree, does not.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ESTIMATORS = ("standard", "difference", "shepard", "corrected")
# Both codes sum the same ~75 float64 pair terms per particle in different orders (and
# invert M_a differently: sphstudy once per particle, PySPH's gj_solve once per pair), so
# they agree to a few ulps of the estimate's scale.  Measured on this set: ≤ 1.3e-15
# relative for the four estimators and ≤ 7e-16 for the kernel (report/crosscheck.json).
# 1e-13 leaves a ~80x margin for other compilers and summation orders and still fails at
# anything a real discrepancy would produce (a wrong term, volume, h or periodic image):
# PySPH's own default gate (tol = 0.1) alone moves `corrected` by far more (README).
TOLERANCE = 1e-13


def relative(a, b):
    """max |a − b| over max |a|, and max |a − b|."""
    diff = float(np.max(np.abs(a - b)))
    return diff / float(np.max(np.abs(a))), diff


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sphstudy", type=Path, help="the sphstudy side's .npz")
    parser.add_argument("pysph", type=Path, help="the PySPH side's .npz")
    parser.add_argument("--json", type=Path, required=True, help="report to write")
    args = parser.parse_args(argv)
    ours, theirs = np.load(args.sphstudy), np.load(args.pysph)

    kernel = {}
    for name in ("w", "dwdr"):
        rel, diff = relative(ours[f"kernel_{name}"], theirs[f"kernel_{name}"])
        kernel[name] = {"max_abs_diff": diff, "max_rel_diff": rel}
    estimators = {}
    for name in ESTIMATORS:
        g_ours, g_theirs = ours[f"grad_{name}"], theirs[f"grad_{name}"]
        rel, diff = relative(g_ours, g_theirs)
        worst = int(np.unravel_index(np.argmax(np.abs(g_ours - g_theirs)), g_ours.shape)[0])
        estimators[name] = {
            "max_abs_diff": diff,
            "max_rel_diff": rel,
            "max_abs_gradient": float(np.max(np.abs(g_ours))),
            "worst_particle": worst,
            # how far each is from the exact gradient: the scale a real bug would show at
            "max_abs_error_vs_exact": float(np.max(np.abs(g_ours - ours["exact"]))),
            "passed": rel <= TOLERANCE,
        }
    # pysph_side.py --controls: runs that must disagree, to show that this comparison can
    # fail (PySPH's default gate on `corrected`; `difference` without periodicity)
    controls = {}
    for key in (k for k in theirs.files if k.startswith("control_")):
        name = key.rsplit("_", 1)[1]
        rel_per_particle = (np.max(np.abs(ours[f"grad_{name}"] - theirs[key]), axis=1)
                            / np.max(np.abs(ours[f"grad_{name}"])))  # fmt: skip
        controls[key.removeprefix("control_")] = {
            "max_rel_diff": float(rel_per_particle.max()),
            "particles_beyond_tolerance": int(np.count_nonzero(rel_per_particle > TOLERANCE)),
        }
    checks = [e["max_rel_diff"] for e in estimators.values()]
    checks += [k["max_rel_diff"] for k in kernel.values()]
    report = {
        "what": "sphstudy.estimate against PySPH's own equations, particle by particle",
        "particles": int(len(ours["values"])),
        "set": json.loads(str(ours["set"])),
        "h": float(ours["h"]),
        "mean_neighbours": float(np.mean(ours["neighbours"])),
        "sphstudy_version": str(ours["sphstudy_version"]),
        "pysph_version": str(theirs["pysph_version"]),
        "tolerance_rel": TOLERANCE,
        "kernel": kernel,
        "estimators": estimators,
        "passed": all(c <= TOLERANCE for c in checks)
        and all(c["particles_beyond_tolerance"] > 0 for c in controls.values()),
    }
    if controls:
        report["controls"] = controls
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")

    print(f"{report['particles']} particles, sphstudy {report['sphstudy_version']} vs PySPH "
          f"{report['pysph_version']}, tolerance {TOLERANCE:.0e} (max|Δ| / max|ĝ|)")
    print(f"{'':12s} {'max|Δ|':>10s} {'max|Δ|/max|ĝ|':>14s} {'max|ĝ−g|':>10s}")
    for name, k in kernel.items():
        print(f"{'kernel ' + name:12s} {k['max_abs_diff']:10.2e} {k['max_rel_diff']:14.2e}")
    for name, e in estimators.items():
        print(f"{name:12s} {e['max_abs_diff']:10.2e} {e['max_rel_diff']:14.2e} "
              f"{e['max_abs_error_vs_exact']:10.2e}  {'ok' if e['passed'] else 'DISAGREES'}")
    for name, c in controls.items():
        print(f"control {name}: {c['particles_beyond_tolerance']} particles beyond the "
              f"tolerance, max {c['max_rel_diff']:.2e}  "
              f"{'ok (disagrees, as it must)' if c['particles_beyond_tolerance'] else 'AGREES'}")
    print(f"-> {args.json}")
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
