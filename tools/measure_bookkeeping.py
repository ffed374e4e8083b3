"""Figures quoted for issues 19 and 21 (docs/decisions.md), reproducible:

    .venv/bin/python tools/measure_bookkeeping.py

1. rank 0's books per group of the 200-case campaign of `sphstudy bench
   --campaign-scaling` (journal lines, fsync, progress; HDF5 rewrites apart) — the
   scheduler's SERVE_SECONDS;
2. rewriting that campaign's HDF5 file whole against extending it by 10 cases;
3. a narrow kernel's own neighbour count against the pass it shares (cubic beside
   quintic, 64³ lattice, Δx/h = 0.5).
"""

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

import sphstudy.campaign.runner as runner
import sphstudy.campaign.store as store
from sphstudy.bench.measure import CAMPAIGN_SCALING_SPEC
from sphstudy.campaign.spec import SETTING_DEFAULTS, parse_spec
from sphstudy.core.boxes import size_box
from sphstudy.core.kernels import get_kernel
from sphstudy.core.neighbours import build_cell_list, support_counts
from sphstudy.core.operators import evaluate
from sphstudy.particles.case import build_periodic_set


def timed(spent, function):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            spent.append(time.perf_counter() - t0)

    return wrapper


def main():
    tmp = Path(tempfile.mkdtemp())
    campaign = parse_spec(CAMPAIGN_SCALING_SPEC)
    out = tmp / "c200.h5"
    books, writes = [], []
    store.Journal.add = timed(books, store.Journal.add)
    runner._Progress.update = timed(books, runner._Progress.update)
    store.write_hdf5 = timed(writes, store.write_hdf5)
    runner.run_campaign(campaign, out, MPI.COMM_WORLD, log=open("/dev/null", "w"))  # noqa: SIM115
    print(f"1. books per group: {sum(books) / len(campaign.cases) * 1e3:.2f} ms "
          f"({len(campaign.cases)} groups; HDF5 writes apart: {len(writes)}, {sum(writes):.2f} s)")

    lines = Path(f"{out}.journal").read_bytes().splitlines(keepends=True)
    grown = tmp / "grown.h5"
    Path(f"{grown}.journal").write_bytes(b"".join(lines[:-10]))
    journal = store.Journal(grown, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    t0 = time.perf_counter()
    store.write_hdf5(grown, campaign, journal, 1)
    whole = time.perf_counter() - t0
    with open(f"{grown}.journal", "ab") as fh:
        fh.write(b"".join(lines[-10:]))
    journal = store.Journal(grown, campaign.fixed_settings, SETTING_DEFAULTS, campaign.name)
    t0 = time.perf_counter()
    store.write_hdf5(grown, campaign, journal, 1)
    print(f"2. HDF5 rewrite: {len(lines) - 11} cases whole {whole:.3f} s; "
          f"extended by 10: {time.perf_counter() - t0:.3f} s")

    geom = size_box(3, 0.5, 0.05, 3.0)
    pset = build_periodic_set(geom, 0.0, 0)
    kernels = [get_kernel("cubic"), get_kernel("quintic")]
    cells = build_cell_list(pset.positions, 3.0 * geom.h)
    volumes = np.full(pset.positions.shape[0], geom.dx**3)
    values = np.sin(pset.positions[:, 0])
    for _ in range(2):  # the first compiles or loads
        t0 = time.perf_counter()
        evaluate(pset.positions, pset.n_targets, volumes, values, kernels, geom.h,
                 ("standard", "corrected"), (), cells)  # fmt: skip
        pass_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        support_counts(pset.positions, pset.n_targets, 2.0 * geom.h, cells)
        count_s = time.perf_counter() - t0
    print(f"3. {geom.n_particles:,} particles: the pass {pass_s:.2f} s, cubic's own count "
          f"{count_s:.2f} s ({count_s / pass_s:.0%})")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
