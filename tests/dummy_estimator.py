"""A dummy gradient estimator, registered as a real one would be: its registry entry with
its own per-pair sum, and its finishing function (this module, named by the entry).

It is the difference form summed in one piece, :math:`\\sum_b V_b (A_b - A_a)\\nabla W_{ab}`
(Monaghan 1992, eq. 2.10), where ``difference`` is finished from two sums,
:math:`\\sum_b V_b A_b \\nabla W_{ab} - A_a \\sum_b V_b \\nabla W_{ab}`: the same estimate,
so ``difference`` is its independent truth to round-off, and it is exactly zero for a
constant field (each term has the factor A_b − A_a = 0).
"""

import numba as nb

from sphstudy.core import estimators

NAME = "dummy"


@nb.njit(cache=True, fastmath=False)
def finish(ak, off, a_val, grad_h, dim, cond_limit, work, out, cond):
    """The dummy's estimate is its own sum (``off``: G, G1, then its sum D)."""
    for a in range(dim):
        out[a] = ak[off[2] + a]
    return 0


def register():
    """Add the dummy to the registry (before anything else of the package is imported)."""
    estimators.register(estimators.Estimator(
        NAME, ("basic",), "tests.dummy_estimator:finish",
        sums=(estimators.Sum("D", "i", "v * sc * dab * x[i]",
                             meaning=r"\sum V_b (A_b - A_a) \nabla W_{ab}"),),
        reproduces=0, reference="tests/dummy_estimator.py"))  # fmt: skip
