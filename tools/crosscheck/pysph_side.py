r"""PySPH's own equations on the particle set of :mod:`sphstudy_side`.

Run by the cross-check's own environment (``.crosscheck-venv``, with PySPH from PyPI);
it reads the ``.npz`` the sphstudy side wrote and writes another with PySPH's four
gradients, in the same particle order::

    .crosscheck-venv/bin/python tools/crosscheck/pysph_side.py \
        results/crosscheck/sphstudy.npz -o results/crosscheck/pysph.npz

Volumes enter PySPH as :math:`V_b = m_b/\rho_b` with :math:`m_b = V_b`, :math:`\rho_b = 1`;
h is PySPH's ``h`` unchanged, because PySPH's ``CubicSpline`` is the same M4 spline as
sphstudy's ``cubic`` (support 2h, :math:`\sigma_3 = 1/(\pi h^3)`), which this script checks
first on a grid of r.  Periodicity is PySPH's :class:`DomainManager` (ghost copies in all
three axes); the pair terms are PySPH's ``DWIJ`` (:math:`\nabla_a W_{ab}`) and ``VIJ``
(:math:`\mathbf v_a - \mathbf v_b`).

Which equation gives which gradient (:math:`\nabla W_{ab}` as above):

``difference``
    PySPH's ``VelocityGradient3D`` (``pysph.sph.basic_equations``),
    :math:`\partial v^i/\partial x^j = \sum_b V_b (v^i_b - v^i_a)\,\partial_j W_{ab}`,
    with the velocity's x component :math:`u = A`: its first row ``v00 v01 v02``.
``corrected``
    The same ``VelocityGradient3D`` after PySPH's Bonet–Lok pair
    (``pysph.sph.wc.kernel_correction``): ``GradientCorrectionPreStep`` builds
    :math:`M_a = -\sum_b V_b \nabla W_{ab}\otimes\mathbf x_{ab}` in its own group and
    ``GradientCorrection``, first in the next group, replaces each ``DWIJ`` by
    :math:`M_a^{-1}\nabla W_{ab}` for the equations after it.  Its gate (keep the
    uncorrected ``DWIJ`` where :math:`|\,\|M^{-1}\nabla W\|_1 - \|\nabla W\|_1| /
    (\|\nabla W\|_1 + 10^{-4}h)` reaches ``tol``) is opened with ``tol = 1e300``, so no
    pair falls back (sphstudy's side checks that none of its particles did either).
``standard``
    :math:`\sum_b V_b A_b \nabla W_{ab}`: PySPH has no equation of exactly this form
    (its gradients are difference or symmetrised forms), so :class:`StandardGradient`
    below is a minimal ``Equation`` in PySPH's framework.
``shepard``
    :math:`\nabla(F_a/S_a) = (\nabla F_a - (F_a/S_a)\nabla S_a)/S_a` with
    :math:`F_a = \sum_b V_b A_b W_{ab}`, :math:`S_a = \sum_b V_b W_{ab}`.  :math:`S_a` is
    PySPH's ``KernelCorrection`` (Bonet & Lok's eq. 53 denominator, ``cwij``); the rest,
    which PySPH has no equation for, is :class:`ShepardGradient` below, in the same group.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pysph
from pysph.base.kernels import CubicSpline
from pysph.base.nnps import DomainManager
from pysph.base.utils import get_particle_array
from pysph.sph.basic_equations import VelocityGradient3D
from pysph.sph.equation import Equation, Group
from pysph.sph.wc.kernel_correction import (
    GradientCorrection,
    GradientCorrectionPreStep,
    KernelCorrection,
)
from pysph.tools.sph_evaluator import SPHEvaluator

# GradientCorrection corrects a pair only while its relative change is below tol; far above
# any change a regular M_a can make, so every pair is corrected (no fallback)
OPEN_GATE = 1e300


class StandardGradient(Equation):
    r"""The standard SPH gradient :math:`\sum_b V_b A_b \nabla W_{ab}`, :math:`V_b =
    m_b/\rho_b`, into ``gsx, gsy, gsz``."""

    def initialize(self, d_idx, d_gsx, d_gsy, d_gsz):
        d_gsx[d_idx] = 0.0
        d_gsy[d_idx] = 0.0
        d_gsz[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_m, s_rho, s_A, d_gsx, d_gsy, d_gsz, DWIJ):
        va = s_m[s_idx] / s_rho[s_idx] * s_A[s_idx]
        d_gsx[d_idx] += va * DWIJ[0]
        d_gsy[d_idx] += va * DWIJ[1]
        d_gsz[d_idx] += va * DWIJ[2]


class ShepardGradient(Equation):
    r"""The gradient of the Shepard interpolant :math:`F_a/S_a`, into ``gpx, gpy, gpz``.

    Accumulates :math:`F_a = \sum_b V_b A_b W_{ab}`, :math:`\nabla F_a = \sum_b V_b A_b
    \nabla W_{ab}` and :math:`\nabla S_a = \sum_b V_b \nabla W_{ab}`, and finishes with
    :math:`(\nabla F_a - (F_a/S_a)\nabla S_a)/S_a`, where :math:`S_a` is ``cwij`` from
    PySPH's ``KernelCorrection`` in the same group (a group's post-loops run after all of
    its loops, so ``cwij`` is complete there).
    """

    def initialize(self, d_idx, d_sf, d_gfx, d_gfy, d_gfz, d_gwx, d_gwy, d_gwz):
        d_sf[d_idx] = 0.0
        d_gfx[d_idx] = 0.0
        d_gfy[d_idx] = 0.0
        d_gfz[d_idx] = 0.0
        d_gwx[d_idx] = 0.0
        d_gwy[d_idx] = 0.0
        d_gwz[d_idx] = 0.0

    def loop(self, d_idx, s_idx, s_m, s_rho, s_A, d_sf, d_gfx, d_gfy, d_gfz, d_gwx, d_gwy,
             d_gwz, WIJ, DWIJ):
        vol = s_m[s_idx] / s_rho[s_idx]
        va = vol * s_A[s_idx]
        d_sf[d_idx] += va * WIJ
        d_gfx[d_idx] += va * DWIJ[0]
        d_gfy[d_idx] += va * DWIJ[1]
        d_gfz[d_idx] += va * DWIJ[2]
        d_gwx[d_idx] += vol * DWIJ[0]
        d_gwy[d_idx] += vol * DWIJ[1]
        d_gwz[d_idx] += vol * DWIJ[2]

    def post_loop(self, d_idx, d_cwij, d_sf, d_gfx, d_gfy, d_gfz, d_gwx, d_gwy, d_gwz, d_gpx,
                  d_gpy, d_gpz):
        s = d_cwij[d_idx]
        interp = d_sf[d_idx] / s
        d_gpx[d_idx] = (d_gfx[d_idx] - interp * d_gwx[d_idx]) / s
        d_gpy[d_idx] = (d_gfy[d_idx] - interp * d_gwy[d_idx]) / s
        d_gpz[d_idx] = (d_gfz[d_idx] - interp * d_gwz[d_idx]) / s


OUTPUTS = ("gsx", "gsy", "gsz", "sf", "gfx", "gfy", "gfz", "gwx", "gwy", "gwz", "gpx", "gpy",
           "gpz", "cwij") + tuple(f"v{i}{j}" for i in range(3) for j in range(3))  # fmt: skip


def fluid(data):
    """A fresh particle array of the set (PySPH appends its periodic ghosts to the array
    it is given, so each evaluator gets its own); ``pid`` is the row in the input."""
    x = data["positions"]
    n = len(x)
    pa = get_particle_array(name="fluid", x=x[:, 0], y=x[:, 1], z=x[:, 2],
                            m=data["volumes"], rho=np.ones(n), h=np.full(n, float(data["h"])),
                            u=data["values"], A=data["values"], pid=np.arange(n, dtype=float),
                            **{name: np.zeros(n) for name in OUTPUTS})  # fmt: skip
    pa.add_property("m_mat", stride=9)
    return pa


def evaluate(data, groups, box, periodic=True):
    """Run ``groups`` on a fresh array of the set in the periodic cube of side ``box``
    (``periodic=False``: without PySPH's DomainManager, an open box); returns the real
    particles' arrays, in the input's order."""
    pa = fluid(data)
    domain = DomainManager(xmin=0.0, xmax=box, ymin=0.0, ymax=box, zmin=0.0, zmax=box,
                           periodic_in_x=True, periodic_in_y=True, periodic_in_z=True
                           ) if periodic else None  # fmt: skip
    evaluator = SPHEvaluator([pa], groups, dim=3, kernel=CubicSpline(dim=3),
                             domain_manager=domain)  # fmt: skip
    evaluator.evaluate()
    real = pa.tag == 0  # pysph.base.particle_array's Local; the ghosts come after
    order = np.argsort(pa.pid[real])
    n = len(data["values"])
    if real.sum() != n or not np.array_equal(pa.pid[real][order], np.arange(n)):
        raise SystemExit("PySPH lost or duplicated real particles")
    return {name: pa.get(name)[real][order] for name in OUTPUTS}


def kernel_check(data):
    r"""PySPH's ``CubicSpline`` :math:`W(r, h)` and :math:`\partial W/\partial r` (from
    ``gradient`` along x) on sphstudy's grid of r; both as arrays."""
    kernel = CubicSpline(dim=3)
    h = float(data["h"])
    w, dwdr = [], []
    for r in data["kernel_r"]:
        grad = [0.0, 0.0, 0.0]
        kernel.gradient([r, 0.0, 0.0], r, h, grad)
        w.append(kernel.kernel([r, 0.0, 0.0], r, h))
        dwdr.append(grad[0])
    return np.array(w), np.array(dwdr)


def corrected_groups(tol):
    """PySPH's Bonet–Lok pair with gate ``tol``, then ``VelocityGradient3D``."""
    return [
        Group(equations=[GradientCorrectionPreStep(dest="fluid", sources=["fluid"], dim=3)]),
        Group(equations=[
            GradientCorrection(dest="fluid", sources=["fluid"], dim=3, tol=tol),
            VelocityGradient3D(dest="fluid", sources=["fluid"]),
        ]),
    ]  # fmt: skip


def row0(out):
    """``VelocityGradient3D``'s first row, the gradient of u = A, as (n, 3)."""
    return np.stack([out["v00"], out["v01"], out["v02"]], axis=1)


def controls(data, box):
    """Two runs that must disagree with sphstudy, to show the comparison can fail:
    ``corrected`` with PySPH's default gate (tol = 0.1, where pairs fall back to the
    uncorrected ∇W) and ``difference`` without periodicity."""
    return {
        "control_default_gate_corrected": row0(evaluate(data, corrected_groups(0.1), box)),
        "control_open_box_difference": row0(evaluate(data, [Group(equations=[
            VelocityGradient3D(dest="fluid", sources=["fluid"])])], box, periodic=False)),
    }  # fmt: skip


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("input", type=Path, help="the sphstudy side's .npz")
    parser.add_argument("-o", "--output", type=Path, required=True, help=".npz to write")
    parser.add_argument("--controls", action="store_true",
                        help="also the two runs that must disagree (see controls())")
    args = parser.parse_args(argv)
    data = dict(np.load(args.input))
    box = float(json.loads(str(data["set"]))["box"])

    uncorrected = evaluate(data, [Group(equations=[
        StandardGradient(dest="fluid", sources=["fluid"]),
        VelocityGradient3D(dest="fluid", sources=["fluid"]),
        KernelCorrection(dest="fluid", sources=["fluid"]),
        ShepardGradient(dest="fluid", sources=["fluid"]),
    ])], box)  # fmt: skip
    corrected = evaluate(data, corrected_groups(OPEN_GATE), box)
    w, dwdr = kernel_check(data)
    np.savez(args.output, pysph_version=pysph.__version__, kernel_w=w, kernel_dwdr=dwdr,
             grad_standard=np.stack([uncorrected[f"gs{c}"] for c in "xyz"], axis=1),
             grad_difference=row0(uncorrected),
             grad_shepard=np.stack([uncorrected[f"gp{c}"] for c in "xyz"], axis=1),
             grad_corrected=row0(corrected),
             **(controls(data, box) if args.controls else {}))  # fmt: skip
    print(f"PySPH {pysph.__version__}: {len(data['values'])} particles -> {args.output}")


if __name__ == "__main__":
    main()
