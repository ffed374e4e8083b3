#!/bin/bash
# A Slurm job array over the shards of a sphstudy campaign: array task I runs
# `sphstudy run SPEC --shard I/N` into its own file, OUTPUT's stem + .shard-I-of-N.h5.
# Shards are whole geometry groups balanced by the cost model (`sphstudy plan`), the
# same split on every run, so a rerun of a shard redoes only its unfinished cases.
# slurm/merge.sbatch (submitted with --dependency=afterok:<this array's job id>) joins
# the shard files into OUTPUT.
#
# `sphstudy submit SPEC --array N` fills this in and submits both.  By hand:
#
#   export SPHSTUDY_SPEC=$PWD/campaigns/demo.toml SPHSTUDY_OUTPUT=$PWD/results/demo.h5 SPHSTUDY_SHARDS=4
#   array=$(sbatch --parsable --array=0-3 slurm/array.sbatch)
#   sbatch --dependency=afterok:$array slurm/merge.sbatch
#
# After a time-out or a crash, resubmit the array (or only the failed shards:
# sbatch --array=2 ...) and a new merge job: finished cases are skipped.
#SBATCH --job-name=sphstudy-shard
#SBATCH --array=0-3
#SBATCH --ntasks=1
#SBATCH --time=01:00:00
#SBATCH --mem-per-cpu=1024M
#SBATCH --output=sphstudy-shard-%A_%a.out
# Site settings: uncomment and edit (or pass --partition/--account to sphstudy submit).
##SBATCH --partition=compute
##SBATCH --account=myproject

set -euo pipefail

# --- what to run: filled in by `sphstudy submit`, else given with sbatch --export ---
SPHSTUDY_SPEC=${SPHSTUDY_SPEC:?set SPHSTUDY_SPEC to the campaign TOML (absolute path)}
SPHSTUDY_OUTPUT=${SPHSTUDY_OUTPUT:?set SPHSTUDY_OUTPUT to the merged result file (absolute path)}
# N, the number of shards: the array's 0-(N-1).  Not SLURM_ARRAY_TASK_COUNT, which is 1
# when only one shard is resubmitted.
SPHSTUDY_SHARDS=${SPHSTUDY_SHARDS:?set SPHSTUDY_SHARDS to the number of shards N}
SPHSTUDY_BIN=${SPHSTUDY_BIN:-sphstudy}
SPHSTUDY_LAUNCH=${SPHSTUDY_LAUNCH:-mpiexec -n $SLURM_NTASKS}

# --- site environment (slurm/README.md), e.g.:
# module load gcc openmpi python
# source "$HOME/sphstudy/.venv/bin/activate"

export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1

shard=${SLURM_ARRAY_TASK_ID:?this script runs as a job array (sbatch --array=0-N-1)}
shard_output="${SPHSTUDY_OUTPUT%.h5}.shard-${shard}-of-${SPHSTUDY_SHARDS}.h5"
echo "sphstudy shard $shard/$SPHSTUDY_SHARDS, job ${SLURM_ARRAY_JOB_ID}_$shard on $SLURM_NTASKS tasks: $shard_output"
# The launcher must start connected MPI ranks (never srun --mpi=none; see campaign.sbatch).
# shellcheck disable=SC2086 # the launcher is a command with its arguments
$SPHSTUDY_LAUNCH "$SPHSTUDY_BIN" run "$SPHSTUDY_SPEC" --shard "$shard/$SPHSTUDY_SHARDS" \
    -o "$shard_output"
