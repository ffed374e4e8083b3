"""The decomposition of a box over MPI ranks (``Domain``) and the scheduler of geometry
groups over rank groups.  Imports core and mpi4py.
"""
