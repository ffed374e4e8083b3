"""Make (or load) one glass under mpiexec and dump its rows and record.

Usage: ``mpiexec -n N python -m tests.glass_driver SETTINGS.toml OUT.npz`` (see
:func:`tests.scene_driver.launch`): the settings give the cache directory, kernel, n,
Δx/h, seed and any rule keys; rank 0 writes every row by gid and the record.
"""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics.relaxation import GlassRule, load_or_relax


def main(settings_path, out_path):
    comm = MPI.COMM_WORLD
    with open(settings_path, "rb") as f:
        s = tomllib.load(f)
    rule = GlassRule(**s.get("rule", {}))
    rows, gids, info = load_or_relax(comm, 3, get_kernel(s["kernel"]), s["n"], s["dx_over_h"],
                                     s["seed"], rule, Path(s["cache"]))  # fmt: skip
    parts = comm.gather((gids, rows), root=0)
    if comm.Get_rank() == 0:
        ids = np.concatenate([p[0] for p in parts])
        order = np.argsort(ids)
        np.savez(out_path, gids=ids[order], positions=np.concatenate([p[1] for p in parts])[order],
                 info=json.dumps(info))  # fmt: skip


if __name__ == "__main__":
    main(*sys.argv[1:3])
