#!/bin/bash
# One Slurm job running a whole sphstudy campaign on its allocation.
#
# `sphstudy submit SPEC` fills in the #SBATCH values (tasks, a time limit from the cost
# model, memory) and the SPHSTUDY_* variables, writes the filled script beside the
# results (OUTPUT's stem + .slurm/campaign.sbatch) and submits it.  By hand:
#
#   sbatch --ntasks=8 --time=01:00:00 \
#       --export=ALL,SPHSTUDY_SPEC=$PWD/campaigns/demo.toml,SPHSTUDY_OUTPUT=$PWD/results/demo.h5 \
#       slurm/campaign.sbatch
#
# Resubmitting the same script after a time-out, a crash or scancel resumes: every case
# already in OUTPUT.journal is skipped.  Adapting it to a site: slurm/README.md.
#SBATCH --job-name=sphstudy
#SBATCH --ntasks=4
#SBATCH --time=01:00:00
#SBATCH --mem-per-cpu=1024M
#SBATCH --output=sphstudy-%j.out
# Site settings: uncomment and edit (or pass --partition/--account to sphstudy submit).
##SBATCH --partition=compute
##SBATCH --account=myproject

set -euo pipefail

# --- what to run: filled in by `sphstudy submit`, else given with sbatch --export ---
SPHSTUDY_SPEC=${SPHSTUDY_SPEC:?set SPHSTUDY_SPEC to the campaign TOML (absolute path)}
SPHSTUDY_OUTPUT=${SPHSTUDY_OUTPUT:?set SPHSTUDY_OUTPUT to the result file (absolute path)}
SPHSTUDY_BIN=${SPHSTUDY_BIN:-sphstudy}
SPHSTUDY_LAUNCH=${SPHSTUDY_LAUNCH:-mpiexec -n $SLURM_NTASKS}

# --- site environment (slurm/README.md), e.g.:
# module load gcc openmpi python
# source "$HOME/sphstudy/.venv/bin/activate"

# One thread per rank: Slurm gives each task one CPU.
export OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1

# The launcher must start *connected* MPI ranks: `mpiexec -n $SLURM_NTASKS` (the MPICH
# wheel's mpiexec, or the site MPI's) or `srun --mpi=pmi2` (`--mpi=pmix` for a site
# MPI built with PMIx).  `srun --mpi=none` starts independent one-rank programs that
# would each compute the whole campaign; sphstudy refuses that with an error.
echo "sphstudy job $SLURM_JOB_ID on $SLURM_NTASKS tasks ($SLURM_JOB_NODELIST): $SPHSTUDY_LAUNCH"
# shellcheck disable=SC2086 # the launcher is a command with its arguments
$SPHSTUDY_LAUNCH "$SPHSTUDY_BIN" run "$SPHSTUDY_SPEC" -o "$SPHSTUDY_OUTPUT"
