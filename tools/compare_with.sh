#!/usr/bin/env bash
# Time this checkout against another commit in one run, alternated, so machine noise hits
# both alike (README, "Speed"): the demo campaign's wall time under mpiexec -n 1, three
# times each, then `sphstudy bench --n 64 --repeat 3` twice each.
#   tools/compare_with.sh ca18f69            (needs `make install` done here)
set -euo pipefail
base=${1:?usage: tools/compare_with.sh COMMIT}
here=$(cd "$(dirname "$0")/.." && pwd)
py="$here/.venv/bin/python"
tree=$(mktemp -d)/base
out=$(mktemp -d)
git -C "$here" worktree add -q --detach "$tree" "$base"
trap 'git -C "$here" worktree remove --force "$tree"' EXIT
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1
demo() {  # $1 tree, $2 output: prints the wall seconds
  (cd "$1" && PYTHONPATH="$1" /usr/bin/time -f %e "$here/.venv/bin/mpiexec" -n 1 "$py" -m \
     sphstudy.cli run campaigns/demo.toml -o "$2" --quiet 2>&1 >/dev/null | tail -1)
}
bench() {  # $1 tree, $2 json
  (cd "$1" && PYTHONPATH="$1" "$py" -m sphstudy.cli bench --n 64 --repeat 3 --json "$2" >/dev/null)
}
demo "$tree" "$out/warm_base.h5" >/dev/null; demo "$here" "$out/warm_here.h5" >/dev/null
for i in 1 2 3; do
  echo "demo wall s: $base $(demo "$tree" "$out/base$i.h5")  this $(demo "$here" "$out/here$i.h5")"
done
for i in 1 2; do bench "$tree" "$out/bench_base$i.json"; bench "$here" "$out/bench_here$i.json"; done
"$py" - "$out" <<'PY'
import glob, json, sys
rows = {}
for path in sorted(glob.glob(f"{sys.argv[1]}/bench_*.json")):
    side = "base" if "bench_base" in path else "here"
    for r in json.load(open(path))["estimators"]:
        rows.setdefault(r["estimator"], {}).setdefault(side, []).append(r["seconds"])
print("| estimator | base s (best) | this s (best) | this / base |\n|---|---:|---:|---:|")
for name, v in rows.items():
    print(f"| {name} | {min(v['base']):.3f} | {min(v['here']):.3f} | "
          f"{min(v['here']) / min(v['base']):.3f} |")
PY
echo "results in $out (the demo's disorder statistics: timings.disorder of each record)"
