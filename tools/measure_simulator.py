"""The scheduling simulator against real runs: measured and predicted running time.

    .venv/bin/python tools/measure_simulator.py                     # the report's campaigns
    .venv/bin/python tools/measure_simulator.py --ranks 2,4 campaigns/seed2_h_1d.toml

Each campaign runs once on one rank (``mpiexec -n 1 sphstudy run``), whose groups'
measured times feed ``sphstudy plan --simulate --times-from``, and once on each of
``--ranks``; the figure compared is the running time, first case to last journalled case
(the last progress line's ``elapsed``), which start-up and the final file and tables do
not enter.  The one-rank row is the simulator replaying its own input (books, rewrites
and the untimed share are its model); the others are predictions.  ``--cores`` is
passed on, so ranks beyond this machine's cores are replayed sharing them.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from sphstudy.campaign.spec import load_spec

REPO = Path(__file__).resolve().parents[1]
REPORT_CAMPAIGNS = ["seed1_dx_1d", "seed2_h_1d", "seed3_disorder_1d", "seed5_coupled_p050",
                    "seed1_dx_3d", "seed3_disorder_3d", "seed5_coupled_3d_p050",
                    "seed6_laplacian_3d", "seed7_conservation_3d"]  # fmt: skip


def _running_seconds(stderr: str) -> float:
    return float(re.findall(r"elapsed ([0-9.]+) s", stderr)[-1])


def _run(spec: Path, out: Path, ranks: int) -> float:
    mpiexec = Path(sys.executable).parent / "mpiexec"
    proc = subprocess.run([str(mpiexec), "-n", str(ranks), sys.executable, "-m", "sphstudy.cli",
                           "run", str(spec), "-o", str(out)],
                          capture_output=True, text=True, check=False)  # fmt: skip
    if proc.returncode:
        raise SystemExit(f"{spec} on {ranks} ranks failed:\n{proc.stderr[-2000:]}")
    return _running_seconds(proc.stderr)


def _predicted(spec: Path, times: Path, ranks: list[int], cores: int) -> dict[int, float]:
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "plan", str(spec), "--simulate",
                           "--ranks", ",".join(map(str, ranks)), "--times-from", str(times),
                           "--cores", str(cores)], capture_output=True, text=True,
                          check=True)  # fmt: skip
    out = {}
    for line in proc.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].isdigit():
            out[int(cells[0])] = float(cells[5])  # the dynamic policy's seconds
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaigns", nargs="*", help="campaign files (default: the report's)")
    parser.add_argument("--ranks", default="2", help="comma list of rank counts beside 1")
    parser.add_argument("--cores", type=int, default=len(os.sched_getaffinity(0)))
    args = parser.parse_args(argv)
    specs = [Path(c) for c in args.campaigns] or [REPO / "campaigns" / f"{c}.toml"
                                                  for c in REPORT_CAMPAIGNS]  # fmt: skip
    ranks = [int(r) for r in args.ranks.split(",")]
    print(f"# tools/measure_simulator.py {' '.join(argv if argv is not None else sys.argv[1:])}"
          f" ({args.cores} cores)")
    print("| campaign | cases | ranks | measured running s | simulated s | difference |")
    print("|---|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for spec in specs:
            one = Path(tmp) / f"{spec.stem}.r1.h5"
            measured = {1: _run(spec, one, 1)}
            for r in ranks:
                measured[r] = _run(spec, Path(tmp) / f"{spec.stem}.r{r}.h5", r)
            predicted = _predicted(spec, one, [1, *ranks], args.cores)
            cases = len(load_spec(spec).cases)
            for r in [1, *ranks]:
                print(f"| {spec.stem} | {cases} | {r} | {measured[r]:.2f} | {predicted[r]:.2f} | "
                      f"{predicted[r] / measured[r] - 1:+.0%} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
