#!/usr/bin/env bash
# One shard of `miac reproduce` per task of a Slurm array: without --shard, miac takes the task's
# shard from SLURM_ARRAY_TASK_ID, _COUNT, _MIN and _STEP, and writes only that shard's per-seed
# files into the shared --out folder. `miac merge` then writes the tables (slurm/submit.sh submits
# it as a job that starts once every task has succeeded).
#
#   sbatch [OPTIONS] slurm/reproduce.sbatch MIAC [miac reproduce ARGS...]
#
# MIAC is the path of the one miac executable every task and the merge run: per-seed files are
# trusted only from the build that wrote them. Each task runs on the CPUs Slurm gives it
# (--threads SLURM_CPUS_PER_TASK, unless ARGS name --threads). Options on the command line
# override the defaults below.
#SBATCH --job-name=miac-reproduce
#SBATCH --array=1-8
#SBATCH --cpus-per-task=2
#SBATCH --time=00:30:00
set -euo pipefail
miac=${1:?usage: sbatch slurm/reproduce.sbatch MIAC [miac reproduce ARGS...]}
shift
threads=(--threads "${SLURM_CPUS_PER_TASK:-1}")
for arg in "$@"; do
    case $arg in --threads | --threads=*) threads=() ;; esac
done
exec "$miac" reproduce "${threads[@]}" "$@"
