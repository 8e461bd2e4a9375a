#!/usr/bin/env bash
# CI's Slurm test: a one-node Slurm cluster on 127.0.0.1 runs `miac reproduce --seeds 4` as an
# 8-task array through slurm/submit.sh, with the dependent merge job, then a sweep of three points
# as a 3-task array whose task 2 fails once (submit.sh --wait must say so), submitted again as one
# task. Each merged folder must hold the bytes of a local run, every file but the timings.json
# files, which hold wall times (harness/tests/reproduce.rs leaves out the same). Bad arguments to
# submit.sh must be refused first.
#
# It installs Debian's Slurm and MUNGE (slurmctld slurmd slurm-client munge) if they are missing,
# then starts munged, slurmctld and slurmd as root without systemd, each with its configuration,
# key, state, sockets and logs under $MIAC_SLURM_CI_DIR, and stops them by their process ids at
# the end, however the test ends. Where it cannot run (not root, no apt-get, the packages do not
# install) it says why and exits 77 (skipped), never 0; with MIAC_SLURM_REQUIRED=1 it fails then.
#
#   slurm/ci-test.sh
#
# MIAC (default $CARGO_TARGET_DIR/debug/miac, what `cargo test --workspace` builds),
# MIAC_SLURM_CI_DIR (default ${TMPDIR:-/tmp}/miac-slurm-ci, wiped), MIAC_SLURM_PORTS (the
# controller's and the node daemon's TCP ports, default "26817 26818").
#
# What a loopback Slurm needs (Debian 12: Slurm 22.05, MUNGE 0.5.15):
#  * SLURM_CONF set before any Slurm command: without a configuration file each client looks the
#    controller up in DNS (configless mode);
#  * munged wants its socket folder a+x and its key folder private, so they are two folders;
#  * NoInAddrAny keeps slurmd on 127.0.0.1 but not slurmctld, which needs NoCtldInAddrAny and then
#    binds what the host name resolves to; where that is not a loopback address the test runs in
#    a private UTS namespace named localhost;
#  * the scheduler's default batch_sched_delay starts array tasks in pairs every 3 s; it is 0 here;
#  * `sbatch --wait` returns 0 for a job cancelled before it ran (a merge whose array failed), so
#    slurm/submit.sh --wait polls the merge's state instead.
set -euo pipefail
self=$(readlink -f "${BASH_SOURCE[0]}")
cd "$(dirname "$self")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/miac-bench/target}"
miac=${MIAC:-$CARGO_TARGET_DIR/debug/miac}
dir=${MIAC_SLURM_CI_DIR:-${TMPDIR:-/tmp}/miac-slurm-ci}
read -r ctld_port slurmd_port <<<"${MIAC_SLURM_PORTS:-26817 26818}"
export SLURM_CONF=$dir/etc/slurm.conf
munge_socket=$dir/munge/munge.socket.2
seeds=4
# An array numbered from 10 in steps of 2: each task's shard is (id − min)/step + 1.
array=10-24:2

# shellcheck source=slurm/ci-lib.sh
source slurm/ci-lib.sh

[[ -x $miac ]] || fail "MIAC=$miac is not an executable (cargo test --workspace builds it)"
[[ $(id -u) == 0 ]] ||
    skip "it starts munged, slurmctld and slurmd as root, and runs as uid $(id -u)"

write_configuration() {
    write_common_configuration
    cat >>"$SLURM_CONF" <<EOF
SlurmctldHost=localhost(127.0.0.1)
ReturnToService=2
SlurmdSpoolDir=$dir/spool
SlurmdPidFile=$dir/pids/slurmd.pid
SlurmdLogFile=$dir/logs/slurmd.log
JobCompType=jobcomp/none
NodeName=localhost NodeAddr=127.0.0.1 NodeHostname=localhost CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
}

start_daemons() {
    local t0
    t0=$(date +%s.%N)
    start_munged_and_controller
    slurmd -D -N localhost -f "$SLURM_CONF" </dev/null >"$dir/logs/slurmd.out" 2>&1 &
    daemons+=("slurmd $!")
    until_ready 30 "the node" sh -c 'sinfo -h -n localhost -o %T | grep -qx idle'
    say "munged, slurmctld and slurmd up in $(seconds_since "$t0") s ($(sinfo --version))"
    local listening ports=":($ctld_port|$slurmd_port)\$"
    if command -v ss >/dev/null; then
        listening=$(ss -ltnH | awk -v port="$ports" '$4 ~ port { print $4 }') || true
        [[ -n $listening ]] || fail "nothing listens on ports $ctld_port and $slurmd_port"
        if grep -qv '^127\.' <<<"$listening"; then
            fail "a Slurm daemon listens beyond 127.0.0.1: $(tr '\n' ' ' <<<"$listening")"
        fi
    fi
}

# refuses WORD ARGS...: `slurm/submit.sh ARGS` must stop with one `error:` line that names WORD,
# and exit 2.
refuses() {
    local word=$1 output status=0
    shift
    output=$(MIAC=$dir/miac MIAC_SLURM_DIR=$dir/jobs slurm/submit.sh "$@" 2>&1) || status=$?
    [[ $status == 2 && $output == "error: "*"$word"* && $output != *$'\n'* ]] ||
        fail "slurm/submit.sh $* exited $status with: $output"
}

run_test() {
    trap stop_daemons EXIT
    trap 'exit 130' INT TERM
    local host address
    host=$(hostname)
    address=$(getent ahostsv4 "$host" | awk 'NR == 1 { print $1 }') || true
    [[ $address == 127.* ]] || fail "host name $host resolves to ${address:-nothing}, not 127.x"
    stop_leftovers
    write_configuration
    # One copy of the executable for the jobs and the local runs: the per-seed files hold a hash
    # of it, and a rebuild of $miac during the test must change nothing.
    cp "$miac" "$dir/miac"
    # The same for the experiment files, which an edit of the work tree must not change halfway.
    cp -r harness/experiments "$dir/experiments"
    # Bad arguments, before any daemon runs, so that nothing could be submitted.
    refuses --time --time 10 reproduce --seeds 4
    refuses --shard reproduce --seeds 4 --shard 1/2
    refuses frobnicate frobnicate
    refuses nope.toml sweep "$dir/nope.toml"
    start_daemons

    local args=(--seeds "$seeds" --experiments "$dir/experiments") reproduced swept
    submit reproduce 8 --array="$array" reproduce "${args[@]}" --out "$dir/slurm-reproduce"
    grep -q '^| ' "$dir"/jobs/miac-reproduce-merge-*.out || fail "the merge printed no table"
    run_locally reproduce "${args[@]}" --out "$dir/local-reproduce"
    reproduced=$(same_files "$dir/local-reproduce" "$dir/slurm-reproduce")
    ((reproduced > 100)) || fail "only $reproduced files of reproduce compared"

    # A sweep of three points on slurm/sweep.sbatch, a 3-task array.
    cat >"$dir/ci-sweep.toml" <<EOF
name = "ci"
base = "experiments/table1/cartpole-full.toml"
solvers = ["bilqr", "random+ekf"]
seeds = 3
[grid]
"cost.lambda_theta" = [0.1, 1, 10]
EOF
    # Its task 2 fails, once: submit.sh --wait must report the cancelled merge (`sbatch --wait`
    # would return 0), and one task submitted again must compute only what is missing.
    cat >"$dir/miac-failing-once" <<EOF
#!/bin/sh
if [ "\${SLURM_ARRAY_TASK_ID:-}" = 2 ] && mkdir "$dir/failed-once" 2>/dev/null; then
    echo "task 2 fails on purpose" >&2
    exit 3
fi
exec "$dir/miac" "\$@"
EOF
    chmod +x "$dir/miac-failing-once"
    local status=0 sweep=(sweep "$dir/ci-sweep.toml" --out "$dir/slurm-sweep") t0
    local failing=$dir/logs/submit-sweep-failing.out
    t0=$(date +%s.%N)
    MIAC=$dir/miac-failing-once MIAC_SLURM_DIR=$dir/jobs slurm/submit.sh --wait --array=1-3 \
        --cpus-per-task=1 "${sweep[@]}" >"$failing" 2>&1 || status=$?
    if [[ $status != 2 ]] || ! grep -q '^  task 2: FAILED' "$failing"; then
        fail "a failed task did not fail the sweep's submission (exit $status): $(cat "$failing")"
    fi
    say "sweep: array of 3 shards, task 2 failing, the merge cancelled in $(seconds_since "$t0") s"
    mkdir "$dir/jobs/failing"
    mv "$dir"/jobs/miac-sweep-* "$dir/jobs/failing/"
    submit sweep 1 --array=1 "${sweep[@]}"
    local again rollouts resumed
    again=$(grep -h '(shard 1/1)' "$dir"/jobs/miac-sweep-*_1.out) || true
    read -r rollouts resumed < <(sed -n 's/.*, \([0-9]*\) rollouts (\([0-9]*\) resumed.*/\1 \2/p' \
        <<<"$again") || true
    ((${resumed:-0} > 0 && ${resumed:-0} < ${rollouts:-0})) ||
        fail "the task submitted again should resume all but the failed task's rollouts: $again"
    run_locally sweep "$dir/ci-sweep.toml" --out "$dir/local-sweep"
    swept=$(same_files "$dir/local-sweep" "$dir/slurm-sweep")
    [[ -s $dir/slurm-sweep/sweep.csv ]] || fail "the sweep's merge wrote no sweep.csv"

    stop_daemons
    say "passed in $(seconds_since "$MIAC_SLURM_CI_STARTED") s: the merged folders hold the" \
        "bytes of local runs, $reproduced files of reproduce and $swept of the sweep" \
        "(timings.json, wall times, not compared); daemons stopped"
}

if [[ ${1:-} == --in-namespace ]]; then
    hostname localhost
    run_test
    exit
fi
install_slurm "${TMPDIR:-/tmp}/miac-slurm-ci-apt.log"
address=$(getent ahostsv4 "$(hostname)" | awk 'NR == 1 { print $1 }') || true
if [[ $address == 127.* ]]; then
    run_test
else
    # slurmctld binds the address the host name resolves to: a private host name, localhost.
    exec unshare --uts -- "$self" --in-namespace
fi
