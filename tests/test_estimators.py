"""The estimator registry: its facts hold for the pass, so a new entry is tested by being added."""

import numpy as np
import pytest

from sphstudy.core.estimators import (
    CONDITIONED,
    FALLBACK_BITS,
    GRADIENTS,
    LAPLACIANS,
    NEEDS_ADAPTIVE,
)
from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from tests.test_operators import _random_box

KERNELS = [get_kernel("cubic"), get_kernel("wendland_c4")]


@pytest.mark.parametrize("name", list(GRADIENTS))
@pytest.mark.parametrize("varied_h", [False, True])
def test_each_gradient_reproduces_the_degree_the_registry_states(name, varied_h, rng):
    # given a disordered open box (targets with whole supports), h constant or varied ±20%
    positions, n_targets, volumes, h = _random_box(3, rng)
    hs = h * rng.uniform(0.85, 1.15, positions.shape[0]) if varied_h else h
    slope = np.array([0.9, -0.4, 1.6])
    fields = {0: np.full(positions.shape[0], 2.0), 1: 2.0 + positions @ slope}
    # (an estimator of the adaptive h gets its ∇h; zero here, the degree does not depend on it)
    grad_h = np.zeros((n_targets, 3)) if name in NEEDS_ADAPTIVE else None
    for degree, values in fields.items():
        est = evaluate(positions, n_targets, volumes, values, KERNELS, hs, (name,),
                       grad_h=grad_h)  # fmt: skip
        exact = np.zeros(3) if degree == 0 else slope
        for kernel in KERNELS:
            err = np.abs(est.gradients[kernel.label][name] - exact).max()
            # then it is exact to round-off up to its stated degree, and not beyond
            if degree <= GRADIENTS[name].reproduces:
                assert err <= 1e-11, (name, degree, kernel.label)
            else:
                assert err > 1e-6, (name, degree, kernel.label)


def test_the_registry_is_consistent():
    names = set(GRADIENTS)
    for entry in GRADIENTS.values():
        assert entry.fallback is None or entry.fallback in names
        assert set(entry.inverts) <= set(CONDITIONED)
        assert set(entry.records) <= set(CONDITIONED) | {"shepard"}
        assert bool(entry.inverts) == (entry.fallback is not None)
    for entry in LAPLACIANS.values():
        assert entry.fallback is None or entry.fallback in LAPLACIANS
    bits = list(FALLBACK_BITS.values())
    assert len(set(bits)) == len(bits) and all(b & (b - 1) == 0 for b in bits)
