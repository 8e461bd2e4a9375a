#!/usr/bin/env bash
# Submits a sharded `miac reproduce` or `miac sweep` to Slurm in one command: an array job whose
# tasks each run one shard (slurm/reproduce.sbatch, slurm/sweep.sbatch), then the merge
# (slurm/merge.sbatch) as a job that depends on the whole array with --dependency=afterok and is
# cancelled if any task fails.
#
#   slurm/submit.sh [--wait] [SBATCH_OPTION=VALUE...] reproduce [miac reproduce ARGS...]
#   slurm/submit.sh [--wait] [SBATCH_OPTION=VALUE...] sweep SWEEP.toml [miac sweep ARGS...]
#
# e.g. slurm/submit.sh --array=1-32 --partition=cpu reproduce --seeds 150 --out results
# (reproduce --suite shards the benchmark suite, and its merge gets --suite too)
#
# Options before the command are sbatch's, in their --name=value form, and override the #SBATCH
# defaults of the array's script (--array, --cpus-per-task, --time, ...). Those that say where a
# job may run (--partition, --account, --qos, --clusters, --reservation) go to the merge as well;
# the merge keeps its own size (one CPU, 30 minutes). --wait returns when the merge has ended:
# 0 if it completed, 2 if it failed or was cancelled because a task failed.
#
# Run it from the folder the paths in ARGS are relative to (the workspace root for the defaults);
# every job runs there, on a file system all nodes share. All tasks and the merge must run one
# build of miac, since per-seed files are trusted only from the executable that wrote them: the
# script copies MIAC (default: the release build, $CARGO_TARGET_DIR/release/miac or
# target/release/miac) to $MIAC_SLURM_DIR/bin/miac-<its sha256> and every job runs that copy, so
# a rebuild while the jobs wait in the queue changes nothing. MIAC_SLURM_DIR (default
# results/slurm) also holds the jobs' logs, <job name>-<job id>_<task>.out.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
usage="usage: slurm/submit.sh [--wait] [SBATCH_OPTION=VALUE...] reproduce|sweep SWEEP.toml [ARGS]"
die() {
    echo "error: $*" >&2
    exit 2
}

wait=0
array_options=()
merge_options=()
while (($#)) && [[ $1 == -* ]]; do
    case $1 in
    --wait) wait=1 ;;
    --partition=* | -p?* | --account=* | -A?* | --qos=* | -q?* | --clusters=* | -M?* | \
        --reservation=*)
        array_options+=("$1")
        merge_options+=("$1")
        ;;
    --*=* | -[!-]?*) array_options+=("$1") ;;
    *)
        # A flag (--exclusive) stands alone; an option's value must not be the next word.
        if (($# > 1)) && [[ $2 != -* && $2 != reproduce && $2 != sweep ]]; then
            die "sbatch option $1 is followed by ${2@Q}, not by an option or the command:" \
                "write an option's value in the same word (--time=10, -pcpu); $usage"
        fi
        array_options+=("$1")
        ;;
    esac
    shift
done
(($#)) || die "$usage"
command=$1
shift
task_args=("$@")
case $command in
reproduce) merge_command=(merge) ;;
sweep)
    (($#)) || die "sweep needs a sweep file; $usage"
    [[ -f $1 ]] || die "sweep file $1 does not exist"
    merge_command=(sweep "$1" --merge)
    shift
    ;;
*) die "the command is reproduce or sweep, not ${command@Q}; $usage" ;;
esac

# The merge takes what says which units there are and where their files are; the tasks take
# every argument (threads, recordings).
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    arg=${args[i]}
    case $arg in
    --shard | --shard=*)
        die "--shard: each task of the array runs its own shard; size the array with --array="
        ;;
    --merge) die "--merge: the merge is submitted as its own job after the array" ;;
    --seeds | --out | --experiments) merge_command+=("$arg" "${args[i + 1]:-}") ;;
    --seeds=* | --out=* | --experiments=*) merge_command+=("$arg") ;;
    --suite) merge_command+=("$arg") ;;
    esac
done

miac=${MIAC:-${CARGO_TARGET_DIR:-$here/../target}/release/miac}
[[ -x $miac ]] || die "MIAC=$miac is not an executable; build it with" \
    "\`cargo build --release -p harness --bin miac\`, or set MIAC"
jobs_dir=${MIAC_SLURM_DIR:-results/slurm}
mkdir -p "$jobs_dir/bin"
jobs_dir=$(cd "$jobs_dir" && pwd)
sum=$(sha256sum "$miac")
bin=$jobs_dir/bin/miac-${sum:0:16}
if [[ ! -x $bin ]]; then
    cp "$miac" "$bin.$$.tmp"
    mv -f "$bin.$$.tmp" "$bin"
fi

array_job=$(sbatch --parsable --chdir="$PWD" --output="$jobs_dir/%x-%A_%a.out" \
    "${array_options[@]}" "$here/$command.sbatch" "$bin" "${task_args[@]}")
array_job=${array_job%%;*}
echo "array job $array_job: the shards of miac $command ${task_args[*]}; logs in $jobs_dir/"
merge=(sbatch --chdir="$PWD" --output="$jobs_dir/%x-%j.out" --job-name="miac-$command-merge"
    --dependency="afterok:$array_job" --kill-on-invalid-dep=yes "${merge_options[@]}")
merge_script=("$here/merge.sbatch" "$bin" "${merge_command[@]}")
echo "merge job, once every task of $array_job has succeeded: miac ${merge_command[*]}"
merge_job=$("${merge[@]}" --parsable "${merge_script[@]}") ||
    die "array job $array_job is submitted, but its merge is not: submit it with" \
        "${merge[*]} ${merge_script[*]}"
merge_job=${merge_job%%;*}
echo "merge job $merge_job submitted"
((wait)) || exit 0

# `sbatch --wait` cannot serve here: a merge cancelled because a task failed never ran, so its
# exit code is 0 and `sbatch --wait` returns 0. The job's own state says whether it completed; it
# is polled more rarely as the wait grows (a tenth of it, up to 30 s and to half of MinJobAge, the
# time a finished job's record is kept).
keep=$(scontrol show config | awk '$1 == "MinJobAge" { print $3 + 0 }') || keep=4
waited=0
while :; do
    read -r state exit_code < <(scontrol -o show job "$merge_job" 2>/dev/null |
        sed -n 's/.* JobState=\([A-Z_]*\) .* ExitCode=\([0-9:]*\) .*/\1 \2/p') || true
    case ${state:-} in
    '') die "merge job $merge_job is gone from the controller before it was seen to end" ;;
    PENDING | RUNNING | CONFIGURING | COMPLETING | SUSPENDED | REQUEUED* | RESIZING | SIGNALING | \
        STAGE_OUT) ;;
    COMPLETED)
        [[ $exit_code == 0:0 ]] || die "merge job $merge_job completed with exit code $exit_code"
        echo "merge job $merge_job completed; results in the --out folder"
        exit 0
        ;;
    *)
        task='.* ArrayTaskId=\([0-9]*\) .* JobState=\([A-Z_]*\) .* ExitCode=\([0-9:]*\) .*'
        failed=$(scontrol -o show job "$array_job" 2>/dev/null | grep -v 'JobState=COMPLETED' |
            sed -n "s/$task/  task \\1: \\2, exit code \\3/p") || true
        if [[ -n $failed ]]; then
            echo "merge job $merge_job ended $state; the tasks that did not complete:" >&2
            echo "$failed" >&2
        else
            echo "merge job $merge_job ended $state (exit code $exit_code) after every task" \
                "had completed; its log is $jobs_dir/miac-$command-merge-$merge_job.out" >&2
        fi
        die "the merge did not run to completion; the jobs' logs are in $jobs_dir/"
        ;;
    esac
    pause=$((waited / 10))
    ((pause <= 30)) || pause=30
    ((pause <= ${keep:-4} / 2)) || pause=$((${keep:-4} / 2))
    ((pause >= 1)) || pause=1
    sleep "$pause"
    waited=$((waited + pause))
done
