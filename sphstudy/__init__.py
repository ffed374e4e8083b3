"""sphstudy: MPI-parallel convergence studies of SPH derivative estimates."""

__version__ = "0.1.0"
