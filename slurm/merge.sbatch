#!/usr/bin/env bash
# The merge after an array of shards: `miac merge ARGS` after reproduce.sbatch, `miac sweep
# SWEEP.toml --merge ARGS` after sweep.sbatch. It checks that every (cell, solver, seed) has its
# per-seed file, lists each missing one and fails if any is; otherwise it writes the tables,
# plots and summaries, byte-identical to a run on one machine.
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID [OPTIONS] slurm/merge.sbatch MIAC merge [ARGS...]
#
# MIAC must be the executable the shards ran. slurm/submit.sh submits this job for you.
#SBATCH --job-name=miac-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=00:30:00
set -euo pipefail
miac=${1:?usage: sbatch slurm/merge.sbatch MIAC merge|sweep [ARGS...]}
shift
exec "$miac" "$@"
