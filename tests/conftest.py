"""Shared fixtures: every numerical test is seeded and small."""

import numpy as np
import pytest

from sphstudy.core.kernels import get_kernel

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


# Files whose tests hold computed numbers to stored, literal or independently computed values
# at round-off level (stored results, the lattice theory, exact polynomial reproduction,
# float32, the kernels' published constants).  `make test-all` runs them a second time with
# numba compiling for two other CPUs (the Makefile's OTHER_CPUS), so a tolerance that
# only holds for one vector width or one FMA contraction fails here rather than elsewhere.
# (Files of numpy and scipy code alone, as test_metrics and test_kernel_literature, would run
# the same machine code.)
NUMERICS_FILES = {
    "test_asymptotics", "test_conditioning", "test_disorder", "test_estimators",
    "test_h_forms", "test_kernels", "test_lattice", "test_neighbours", "test_operators",
    "test_passes", "test_roundoff", "test_sampling", "test_scenes", "test_theory",
    "test_variable_h", "test_graded", "test_smoothing",
}  # fmt: skip


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.stem in NUMERICS_FILES:
            item.add_marker(pytest.mark.numerics)
        # a test that launches mpiexec runs its ranks on both cores: pytest-xdist's
        # loadgroup sends all of them to one worker, so two launches never share the cores
        if item.get_closest_marker("mpi"):
            item.add_marker(pytest.mark.xdist_group("mpi"))

