"""sphstudy: MPI-parallel convergence studies of SPH derivative estimates."""

import time as _time

__version__ = "0.1.0"
IMPORTED = _time.perf_counter()  # for start-up times where /proc is not there


def __getattr__(name):
    # the public API on demand, so `import sphstudy` stays light (no numba, h5py, pandas)
    if name == "load":
        from .store import load

        return load
    if name in ("estimate", "ParticleEstimates"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'sphstudy' has no attribute {name!r}")


__all__ = ["__version__", "load", "estimate", "ParticleEstimates"]
