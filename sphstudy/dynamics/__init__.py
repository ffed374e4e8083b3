"""Particles that move: the pressure force and its integrator, lattice stability, glass
relaxation.  Imports particles and the layers below.
"""
