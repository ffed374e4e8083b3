"""What compiling the generated passes costs: each request's first evaluate() from empty caches.

One process per mode, each with a pass cache and a numba cache of its own (fresh
directories), times the first evaluate() of a few requests on a 300-particle 3D box: the
compile of their passes (the first also compiles the package's own functions).  Mode
``packaged`` is the package as it is (a pass's finishing inlined into it at numba's IR level
unless an estimator it serves inverts a matrix); ``call`` generates the same passes with
their finishing called instead.

    .venv/bin/python tools/compile_cost.py [packaged call]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

_ONE_MODE = r'''
import functools, sys, time
import numpy as np
from sphstudy.core import passes

if sys.argv[1] == "call":
    passes._with_finishing = functools.partial(passes._with_finishing, inline=False)

from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate

rng = np.random.default_rng(0)
positions = rng.random((300, 3))
volumes = np.full(300, 1 / 300)
kernels = [get_kernel("cubic")]
for gradients, laplacians in ((("standard",), ()), (("corrected",), ()),
                              (("rk1",), ("brookshaw", "corrected"))):
    t0 = time.perf_counter()
    evaluate(positions, 50, volumes, positions[:, 0], kernels, 0.3, gradients, laplacians)
    print(f"{sys.argv[1]:>6} {'+'.join(gradients + laplacians):>28}: "
          f"{time.perf_counter() - t0:6.1f} s")
'''


def main() -> None:
    for mode in sys.argv[1:] or ["packaged", "call"]:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, SPHSTUDY_PASS_CACHE=f"{tmp}/passes",
                       NUMBA_CACHE_DIR=f"{tmp}/numba")  # fmt: skip
            subprocess.run([sys.executable, "-c", _ONE_MODE, mode], env=env, check=True)


if __name__ == "__main__":
    main()
