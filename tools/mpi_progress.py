"""Why the scheduler is request/grant with rank 0 (docs/decisions.md, issue 21):

    .venv/bin/mpiexec -n 2 .venv/bin/python tools/mpi_progress.py
    MPIR_CVAR_ASYNC_PROGRESS=1 .venv/bin/mpiexec -n 2 .venv/bin/python tools/mpi_progress.py

Rank 0 is busy in Python for 2 s while rank 1 takes a one-sided fetch-and-add from
it (passive target, as a shared work counter would); then both ranks run the same
pure-Python loop, so the cost of MPICH's asynchronous progress thread shows.
"""

import time

import numpy as np
from mpi4py import MPI

comm = MPI.COMM_WORLD
rank = comm.Get_rank()
win = MPI.Win.Allocate(8 if rank == 0 else 0, 8, comm=comm)
comm.Barrier()
t0 = time.perf_counter()
if rank == 0:
    while time.perf_counter() - t0 < 2.0:  # busy, no MPI call
        pass
else:
    one, got = np.ones(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    win.Lock(0, MPI.LOCK_SHARED)
    win.Fetch_and_op(one, got, 0, op=MPI.SUM)
    win.Unlock(0)
    print(f"fetch-and-add from a busy rank 0 took {time.perf_counter() - t0:.3f} s", flush=True)
comm.Barrier()
win.Free()
t0 = time.perf_counter()
total = 0
for i in range(30_000_000):
    total += i
print(f"rank {rank}: compute loop {time.perf_counter() - t0:.2f} s", flush=True)
