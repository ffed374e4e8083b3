#!/bin/bash
# Joins the shard files of a job array (slurm/array.sbatch) into one campaign file and
# prints its convergence tables.  Submit it with --dependency=afterok:<array job id>, so
# it runs only once every shard succeeded; `sphstudy submit SPEC --array N` does that.
# A shard file that is missing is an error (sphstudy merge names it).
#SBATCH --job-name=sphstudy-merge
#SBATCH --ntasks=1
#SBATCH --time=00:10:00
#SBATCH --mem-per-cpu=1024M
#SBATCH --output=sphstudy-merge-%j.out
# Site settings: uncomment and edit (or pass --partition/--account to sphstudy submit).
##SBATCH --partition=compute
##SBATCH --account=myproject

set -euo pipefail

# --- filled in by `sphstudy submit`, else given with sbatch --export (as for the array) ---
SPHSTUDY_SPEC=${SPHSTUDY_SPEC:?set SPHSTUDY_SPEC to the campaign TOML (absolute path)}
SPHSTUDY_OUTPUT=${SPHSTUDY_OUTPUT:?set SPHSTUDY_OUTPUT to the merged result file (absolute path)}
SPHSTUDY_SHARDS=${SPHSTUDY_SHARDS:?set SPHSTUDY_SHARDS to the number of shards N}
SPHSTUDY_BIN=${SPHSTUDY_BIN:-sphstudy}

# --- site environment (slurm/README.md), e.g.:
# module load python
# source "$HOME/sphstudy/.venv/bin/activate"

inputs=()
for ((i = 0; i < SPHSTUDY_SHARDS; i++)); do
    inputs+=("${SPHSTUDY_OUTPUT%.h5}.shard-${i}-of-${SPHSTUDY_SHARDS}.h5")
done
"$SPHSTUDY_BIN" merge "${inputs[@]}" -o "$SPHSTUDY_OUTPUT"
"$SPHSTUDY_BIN" reduce "$SPHSTUDY_OUTPUT"
