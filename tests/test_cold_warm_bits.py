"""A result does not depend on whether its pass was just compiled (issue 33, finding 7).

The specialised general pass calls the estimators' finishing functions
(``sphstudy.core.finishing``).  Its object code holds its own (weak) copy of each, optimised
with the pass; the process that compiles the pass also holds the standalone functions (which
the compile needed) and calls those instead, while a process that loads the pass from the
cache has only the copies.  When numba gave the finishing step the pass's fast-math flags (a
callee inherits its caller's unless it sets its own), the two copies rounded differently: rk1
gradients came out 1 ulp apart between a cold and a warm run, though warm and resumed runs
matched.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

# one rk1 case of the demo campaign (Wendland C4, Δx/h 0.7, h/λ 0.2, σ/Δx 0.1, seed 0):
# 343 particles, of whose 1029 gradient components 444 differed by an ulp
_RK1_GRADIENTS = """
import sys
import numpy as np
from sphstudy.core.boxes import size_box
from sphstudy.particles.case import build_periodic_set, evaluate_set
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel

kernel = get_kernel("wendland_c4")
geom = size_box(3, 0.7, 0.2, kernel.kappa)
pset = build_periodic_set(geom, 0.1, 0, np.float64)
result = evaluate_set(pset, [kernel], PlaneWave(geom.wave_vector), ("rk1",), (), "nominal",
                      np.float64)
np.save(sys.argv[1], result["estimates"].gradients[kernel.label]["rk1"])
"""


@pytest.mark.slow
def test_a_cold_and_a_warm_run_give_the_same_bits(tmp_path):
    # given empty caches (numba's for the package and the passes, and the pass sources)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               SPHSTUDY_PASS_CACHE=str(tmp_path / "passes"),
               XDG_CACHE_HOME=str(tmp_path / "xdg"))  # fmt: skip
    # when one process computes rk1 gradients, compiling every function it calls, and a
    # second one computes them again, loading all of it from the caches the first wrote
    outputs = []
    for run in ("cold", "warm"):
        out = tmp_path / f"{run}.npy"
        proc = subprocess.run([sys.executable, "-c", _RK1_GRADIENTS, str(out)], env=env,
                              capture_output=True, text=True, timeout=600)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        outputs.append(np.load(out))
    cold, warm = outputs
    # then they agree bit for bit
    assert cold.shape == warm.shape == (343, 3)
    differ = int(np.count_nonzero(cold.view(np.uint64) != warm.view(np.uint64)))
    assert differ == 0, f"{differ} of {cold.size} components differ between cold and warm"
