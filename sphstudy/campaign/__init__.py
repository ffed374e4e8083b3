"""Campaigns: spec, the schema of axes and metrics, case records as rows, the runner, the
HDF5 store, output paths, Slurm scripts and the shipped files.  Imports scenes and the
layers below, and h5py.
"""
