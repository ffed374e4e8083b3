r"""The particle set of ``make crosscheck`` and sphstudy's four gradients on it.

Run by the project's own environment (``.venv``); it writes one ``.npz`` that the PySPH
side (:mod:`pysph_side`, run by ``.crosscheck-venv``) reads, so neither environment needs
the other's packages::

    .venv/bin/python tools/crosscheck/sphstudy_side.py -o results/crosscheck/sphstudy.npz

The set: an :math:`n^3` lattice of spacing :math:`\Delta x = L/n` in the periodic cube
:math:`[0, L)^3`, every particle moved by a Gaussian jitter of standard deviation
:math:`\sigma` per axis (fixed seed) and wrapped back into the box; smoothing length
:math:`h = 1.3\,\Delta x` (sphstudy's convention: the cubic spline's support is
:math:`2h`); volumes :math:`V_b = \Delta x^3` passed explicitly, so that both codes use
the same :math:`V_b` (PySPH as :math:`m_b/\rho_b` with :math:`\rho_b = 1`).  The field
is :math:`A = \sin(\mathbf k\cdot\mathbf x)` with :math:`\mathbf k = 2\pi\,\mathbf m/L`
for an oblique integer :math:`\mathbf m`, so it is periodic in the box.

The gradients, in :mod:`sphstudy.core.operators`' notation (:math:`\nabla W_{ab} = \nabla_a
W(\mathbf x_a - \mathbf x_b, h)`):

* ``standard``   :math:`\sum_b V_b A_b \nabla W_{ab}`
* ``difference`` :math:`\sum_b V_b (A_b - A_a) \nabla W_{ab}`
* ``shepard``    :math:`\nabla(\sum_b V_b A_b W_{ab} / \sum_c V_c W_{ac})`
* ``corrected``  :math:`M_a^{-1}\sum_b V_b (A_b - A_a)\nabla W_{ab}`,
  :math:`M_a = \sum_b V_b \nabla W_{ab}\otimes(\mathbf x_b - \mathbf x_a)`

The file also carries sphstudy's cubic kernel :math:`W(r, h)` and :math:`\partial W/\partial
r` on a grid of r across the support and beyond, so the PySPH side can check that its
``CubicSpline`` is the same function of the same h before any gradient is compared.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import sphstudy
from sphstudy.core.kernels import get_kernel

ESTIMATORS = ("standard", "difference", "shepard", "corrected")
# the set's parameters; the JSON report repeats them
SET = {
    "n_side": 16,
    "box": 1.0,
    "sigma_over_dx": 0.15,
    "h_over_dx": 1.3,
    "seed": 20261215,
    "wave_numbers": [1, 1, 2],  # k = 2π m / L: oblique, and periodic in the box
    "kernel": "cubic",
}


def particle_set(n_side, box, sigma_over_dx, h_over_dx, seed, wave_numbers):
    r"""Jittered periodic lattice, its h, volumes, field and exact gradient.

    Returns
    -------
    positions : (n, 3) array
        :math:`\mathbf x_a` in :math:`[0, L)^3`.
    h : float
        ``h_over_dx`` × Δx (1.3 Δx in ``SET``).
    volumes : (n,) array
        :math:`\Delta x^3` for every particle.
    values : (n,) array
        :math:`A_a = \sin(\mathbf k\cdot\mathbf x_a)`.
    exact : (n, 3) array
        :math:`\nabla A_a = \mathbf k\cos(\mathbf k\cdot\mathbf x_a)`.
    """
    dx = box / n_side
    grid = (np.arange(n_side) + 0.5) * dx
    lattice = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    positions = np.mod(lattice + rng.normal(0.0, sigma_over_dx * dx, lattice.shape), box)
    # np.mod can round a tiny negative coordinate up to exactly L, which is outside [0, L)
    positions[positions >= box] = 0.0
    k = 2.0 * np.pi * np.asarray(wave_numbers, dtype=float) / box
    phase = positions @ k
    return (positions, h_over_dx * dx, np.full(len(positions), dx**3), np.sin(phase),
            np.outer(np.cos(phase), k))  # fmt: skip


def kernel_samples(kernel_name, h):
    r"""sphstudy's :math:`W(r, h)` and :math:`\partial W/\partial r = h^{-4} w_3'(r/h)` on a
    grid of r from 0 to 1.1 κh (past the support, where both must vanish)."""
    kernel = get_kernel(kernel_name)
    r = np.linspace(0.0, 1.1 * kernel.kappa * h, 221)
    return r, kernel.W(r, h, 3), kernel.dw_dq(r / h, 3) / h**4


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, required=True, help=".npz to write")
    args = parser.parse_args(argv)

    positions, h, volumes, values, exact = particle_set(
        **{k: v for k, v in SET.items() if k != "kernel"})
    est = sphstudy.estimate(positions, h, values, box=SET["box"], periodic=True,
                            volumes=volumes, kernel=SET["kernel"], gradients=ESTIMATORS)
    # an open gate on PySPH's side must meet a sphstudy that did not fall back either
    if est.fallbacks.get("corrected", 0):
        raise SystemExit(f"sphstudy fell back on {est.fallbacks['corrected']} particles")
    r, w, dwdr = kernel_samples(SET["kernel"], h)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.output, positions=positions, h=h, volumes=volumes, values=values,
             exact=exact, neighbours=est.neighbours, kernel_r=r, kernel_w=w,
             kernel_dwdr=dwdr, set=json.dumps(SET), sphstudy_version=sphstudy.__version__,
             **{f"grad_{name}": est.gradients[name] for name in ESTIMATORS})  # fmt: skip
    print(f"sphstudy {sphstudy.__version__}: {len(positions)} particles, h = {h:.6g}, "
          f"mean neighbours {est.neighbours.mean():.1f} -> {args.output}")


if __name__ == "__main__":
    main()
