"""What the disorder statistics cost: one n³ standard case (cubic, Δx/h = 0.5), warm, one rank.

Each variant — σ/Δx = 0.1 with every statistic, with none, with the nearest distance alone,
with the two sums alone, and a perfect lattice (measured on one particle) — is a one-case
campaign run as a whole ``sphstudy run`` process. The variants alternate for three rounds,
the first of which fills the compile caches; printed per variant: the best wall time from
outside, the record's estimator pass (where the two sums ride) and its disorder step (the
nearest distance and the histograms), in seconds.

    .venv/bin/python tools/disorder_cost.py [N]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sphstudy.campaign.store import read_cases

VARIANTS = (("σ/Δx = 0.1, all (the default)", 0.1, None), ("σ/Δx = 0.1, none", 0.1, []),
            ("σ/Δx = 0.1, nearest", 0.1, ["nearest"]),
            ("σ/Δx = 0.1, the two sums", 0.1, ["zeroth_moment", "matrix_deviation"]),
            ("σ/Δx = 0, all (one particle)", 0.0, None))  # fmt: skip


def _spec(n: int, sigma: float, statistics) -> str:
    setting = "" if statistics is None else f"disorder_statistics = {json.dumps(statistics)}\n"
    return (f'[campaign]\nname = "cost"\ntiming = "fused"\n{setting}[grid]\nkernel = ["cubic"]\n'
            f"dx_over_h = [0.5]\nh_over_lambda = [{1.0 / (n * 0.5)!r}]\n"
            f'sigma_over_dx = [{sigma}]\nestimator = ["standard"]\n')  # fmt: skip


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 96
    best: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(3):
            for i, (label, sigma, statistics) in enumerate(VARIANTS):
                spec = Path(tmp) / f"r{round_}_v{i}.toml"
                spec.write_text(_spec(n, sigma, statistics))
                out = spec.with_suffix(".h5")
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "sphstudy.cli", "run", str(spec), "-o",
                                str(out), "--quiet"], check=True, capture_output=True)  # fmt: skip
                wall = time.perf_counter() - t0
                if round_:  # the first round fills the compile caches
                    timings = next(iter(read_cases(out).values()))["timings"]
                    row = (wall, timings["estimators"], float(timings.get("disorder", 0.0)))
                    old = best.get(label, row)
                    best[label] = [min(a, b) for a, b in zip(old, row, strict=True)]
    print(f"# tools/disorder_cost.py {n}: best of 2 warm runs, seconds")
    print("| variant | wall from outside | estimator pass | disorder step |\n|---|---:|---:|---:|")
    for label, (wall, estimators, disorder) in best.items():
        print(f"| {label} | {wall:.2f} | {estimators:.2f} | {disorder:.3f} |")


if __name__ == "__main__":
    main()
