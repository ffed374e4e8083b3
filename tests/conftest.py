"""Shared fixtures: every numerical test is seeded and small."""

import numpy as np
import pytest

from sphstudy.kernels import get_kernel

# Kernels the acceptance list names.  The Gaussian is truncated far out
# (exp(-5.3²) ~ 6e-13), at a radius no lattice vector of the tested Δx/h reaches
# exactly: a kernel that jumps at κ is ill-posed for neighbours at r = κh, where
# round-off alone decides whether they count.
ACCEPTANCE_KERNELS = ["cubic", "quintic", "wendland_c2", "poly5", "gaussian"]
ALL_KERNELS = ["cubic", "quintic", "wendland_c2", "wendland_c4", "wendland_c6", "poly5",
               "poly2", "gaussian"]  # fmt: skip


def kernel_by_name(name):
    return get_kernel(name, kappa=5.3) if name == "gaussian" else get_kernel(name)


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
