"""sphstudy: MPI-parallel convergence studies of SPH derivative estimates."""

from sphstudy.core.version import __version__


def __getattr__(name):
    # the public API on demand, so `import sphstudy` stays light (no numba, h5py, pandas)
    if name == "load":
        from sphstudy.campaign.store import load

        return load
    if name in ("estimate", "ParticleEstimates"):
        from sphstudy import api

        return getattr(api, name)
    raise AttributeError(f"module 'sphstudy' has no attribute {name!r}")


__all__ = ["__version__", "load", "estimate", "ParticleEstimates"]
