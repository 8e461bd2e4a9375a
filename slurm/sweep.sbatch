#!/usr/bin/env bash
# One shard of `miac sweep` per task of a Slurm array: without --shard, miac takes the task's
# shard from SLURM_ARRAY_TASK_ID, _COUNT, _MIN and _STEP, and writes only that shard's per-seed
# files into the sweep's output folder. `miac sweep SWEEP.toml --merge` then writes the sweep's
# tables and plots (slurm/submit.sh submits it as a job that starts once every task has succeeded).
#
#   sbatch [OPTIONS] slurm/sweep.sbatch MIAC SWEEP.toml [miac sweep ARGS...]
#
# MIAC is the path of the one miac executable every task and the merge run: per-seed files are
# trusted only from the build that wrote them. Each task runs on the CPUs Slurm gives it
# (--threads SLURM_CPUS_PER_TASK, unless ARGS name --threads). Options on the command line
# override the defaults below.
#SBATCH --job-name=miac-sweep
#SBATCH --array=1-16
#SBATCH --cpus-per-task=2
#SBATCH --time=02:00:00
set -euo pipefail
miac=${1:?usage: sbatch slurm/sweep.sbatch MIAC SWEEP.toml [miac sweep ARGS...]}
shift
threads=(--threads "${SLURM_CPUS_PER_TASK:-1}")
for arg in "$@"; do
    case $arg in --threads | --threads=*) threads=() ;; esac
done
exec "$miac" sweep "${threads[@]}" "$@"
