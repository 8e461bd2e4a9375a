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

export MIAC_SLURM_CI_STARTED=${MIAC_SLURM_CI_STARTED:-$(date +%s.%N)}
seconds_since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
say() { echo "slurm/ci-test.sh: $*" >&2; }
fail() {
    say "FAILED: $*"
    exit 1
}
skip() {
    say "SKIPPED, not passed: $*"
    [[ ${MIAC_SLURM_REQUIRED:-0} == 1 ]] && fail "MIAC_SLURM_REQUIRED=1 and the test could not run"
    exit 77
}

[[ -x $miac ]] || fail "MIAC=$miac is not an executable (cargo test --workspace builds it)"
[[ $(id -u) == 0 ]] ||
    skip "it starts munged, slurmctld and slurmd as root, and runs as uid $(id -u)"

installed() {
    local program
    for program in munged mungekey slurmctld slurmd sbatch scontrol sinfo; do
        command -v "$program" >/dev/null || return 1
    done
}

install_slurm() {
    local log=$1 made_policy=0 t0
    if installed; then
        return 0
    fi
    command -v apt-get >/dev/null || skip "Slurm is not installed and there is no apt-get"
    t0=$(date +%s.%N)
    # Package scripts must not start the system's munge and Slurm services.
    if [[ ! -e /usr/sbin/policy-rc.d ]]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        made_policy=1
    fi
    local packages=(slurmctld slurmd slurm-client munge) status=0
    export DEBIAN_FRONTEND=noninteractive
    {
        apt-get install -y --no-install-recommends "${packages[@]}" ||
            { apt-get update && apt-get install -y --no-install-recommends "${packages[@]}"; }
    } >"$log" 2>&1 || status=$?
    ((made_policy)) && rm -f /usr/sbin/policy-rc.d
    if ((status)); then
        tail -n 5 "$log" >&2
        skip "apt-get could not install ${packages[*]} (exit $status, log $log)"
    fi
    installed || skip "apt-get installed ${packages[*]}, but not all of munged, mungekey," \
        "slurmctld, slurmd, sbatch, scontrol and sinfo are on PATH ($PATH)"
    say "installed ${packages[*]} in $(seconds_since "$t0") s"
}

# A pid is one of this test's daemons only while its command line names this test's folder.
ours() { { tr "\0" " " <"/proc/$1/cmdline"; } 2>/dev/null | grep -qF "$dir/"; }

stop() { # stop NAME PID: SIGTERM, then SIGKILL after 15 s
    local name=$1 pid=$2 i
    ours "$pid" || return 0
    kill -TERM "$pid" 2>/dev/null || return 0
    for ((i = 0; i < 150; i++)); do
        ours "$pid" || return 0
        sleep 0.1
    done
    say "$name (pid $pid) ignored SIGTERM for 15 s; SIGKILL"
    kill -KILL "$pid" 2>/dev/null || true
}

daemons=() # "name pid", in the order they started
stop_daemons() {
    local i entry
    if ((${#daemons[@]} > 1)); then
        timeout 10 scontrol shutdown >/dev/null 2>&1 || true
    fi
    for ((i = ${#daemons[@]} - 1; i >= 0; i--)); do
        entry=${daemons[i]}
        stop "${entry% *}" "${entry#* }"
    done
    daemons=()
}

# A daemon a killed earlier run left behind, found by its pid file.
stop_leftovers() {
    local file
    for file in "$dir"/pids/*.pid; do
        [[ -r $file ]] && stop "leftover $(basename "$file" .pid)" "$(<"$file")"
    done
    return 0
}

until_ready() { # until_ready SECONDS WHAT COMMAND...
    local seconds=$1 what=$2 deadline=$(($(date +%s) + $1))
    shift 2
    until timeout 5 "$@" >/dev/null 2>&1; do
        (($(date +%s) < deadline)) || fail "$what not ready after $seconds s; logs in $dir/logs/"
        sleep 0.1
    done
}

write_configuration() {
    rm -rf "$dir"
    mkdir -p "$dir"/{etc,state,spool,pids,logs,jobs}
    install -d -m 0755 "$dir/munge"
    install -d -m 0700 "$dir/munge-key"
    mungekey --create --keyfile="$dir/munge-key/munge.key" --force
    cat >"$SLURM_CONF" <<EOF
ClusterName=miac-ci
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$munge_socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/pids/slurmctld.pid
SlurmdPidFile=$dir/pids/slurmd.pid
SlurmctldLogFile=$dir/logs/slurmctld.log
SlurmdLogFile=$dir/logs/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerParameters=batch_sched_delay=0
ReturnToService=2
SlurmdParameters=config_overrides
NodeName=localhost NodeAddr=127.0.0.1 NodeHostname=localhost CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
}

start_daemons() {
    local t0
    t0=$(date +%s.%N)
    munged --foreground --key-file="$dir/munge-key/munge.key" --socket="$munge_socket" \
        --pid-file="$dir/pids/munged.pid" --log-file="$dir/logs/munged.log" \
        --seed-file="$dir/munge-key/munged.seed" </dev/null >"$dir/logs/munged.out" 2>&1 &
    daemons+=("munged $!")
    echo $! >"$dir/pids/munged.pid"
    until_ready 15 munged sh -c "munge -n -S '$munge_socket' | unmunge -S '$munge_socket'"
    # -D: in the foreground, so that $! is the daemon; -c: from a clean state.
    slurmctld -D -c -f "$SLURM_CONF" </dev/null >"$dir/logs/slurmctld.out" 2>&1 &
    daemons+=("slurmctld $!")
    until_ready 30 slurmctld sh -c 'scontrol ping | grep -q UP'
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

# submit NAME SHARDS SUBMIT_ARGS...: slurm/submit.sh --wait with SUBMIT_ARGS, then checks that
# NAME's SHARDS task logs name shards 1/SHARDS … SHARDS/SHARDS, once each.
submit() {
    local name=$1 count=$2 t0 logs shards expected
    shift 2
    t0=$(date +%s.%N)
    MIAC=$dir/miac MIAC_SLURM_DIR=$dir/jobs slurm/submit.sh --wait --cpus-per-task=1 \
        --time=00:10:00 "$@" >"$dir/logs/submit-$name.out" 2>&1 || {
        cat "$dir/logs/submit-$name.out" >&2
        tail -n 3 "$dir"/jobs/miac-"$name"-*.out >&2 || true
        fail "the $name array or its merge job failed; job logs in $dir/jobs/"
    }
    say "$name: array of $count shards and the merge job in $(seconds_since "$t0") s"
    logs=("$dir"/jobs/miac-"$name"-*_*.out)
    shards=$(grep -ho '(shard [0-9]*/[0-9]*)' "${logs[@]}" | sort -V | tr '\n' ' ') || true
    expected=$(for ((i = 1; i <= count; i++)); do printf '(shard %d/%d) ' "$i" "$count"; done)
    [[ ${#logs[@]} == "$count" && $shards == "$expected" ]] ||
        fail "$name: expected $count task logs with shards 1/$count … $count/$count," \
            "found ${#logs[@]}: $shards"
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

# run_locally COMMAND ARGS...: `miac COMMAND ARGS` on this machine, without Slurm.
run_locally() {
    local command=$1 t0
    t0=$(date +%s.%N)
    "$dir/miac" "$@" >/dev/null 2>"$dir/logs/local-$command.err" ||
        fail "the local $command failed: $(tail -n 1 "$dir/logs/local-$command.err")"
    say "local miac $* in $(seconds_since "$t0") s"
}

# same_files LOCAL MERGED: every file but timings.json (wall times) byte for byte; prints the count.
same_files() {
    local local=$1 merged=$2 timings differing
    timings=$(find "$local" -name timings.json | wc -l)
    ((timings > 0)) || fail "the local run into $local wrote no timings.json"
    [[ $(find "$merged" -name timings.json | wc -l) == "$timings" ]] ||
        fail "$merged lacks timings.json files"
    differing=$(diff -rq --exclude=timings.json "$local" "$merged") || true
    [[ -z $differing ]] || fail "$merged differs from the local run:"$'\n'"$differing"
    find "$local" -type f ! -name timings.json | wc -l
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
