"""Benchmarks of the passes and of whole runs, and the plain C yardstick.  Imports
campaign and the layers below.
"""
