"""Particle sets on one rank (lattice, ghosts, cell list, passes, norms), their disorder
statistics and the snapshot readers.  Imports core and parallel.
"""
