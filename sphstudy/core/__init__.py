"""The numerics, with no MPI and no HDF5: kernels, estimators and their passes, fields,
metrics, neighbour search, lattices, smoothing lengths, exact theory and asymptotics.

Imports numpy, numba and scipy only (docs/architecture.md; `make lint` checks it).
"""
