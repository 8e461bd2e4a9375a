# What CI's Slurm tests share (slurm/ci-test.sh on one loopback node, slurm/ci-test-nodes.sh on
# two nodes in network namespaces): installing Debian's Slurm and MUNGE, the configuration both
# clusters have in common, starting munged and slurmctld as root without systemd, stopping every
# daemon by its process id, submitting through slurm/submit.sh and comparing a merged folder with
# a local run. Sourced, not run; the sourcing script sets `dir` (its folder, wiped), `ctld_port`,
# `slurmd_port`, SLURM_CONF and `munge_socket` first, and may set `extra_auth_info` and
# `extra_scheduler_parameters` (",key=value..." appended to AuthInfo and SchedulerParameters).

name_of_test=$(basename "$0")
export MIAC_SLURM_CI_STARTED=${MIAC_SLURM_CI_STARTED:-$(date +%s.%N)}
seconds_since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
say() { echo "slurm/$name_of_test: $*" >&2; }
fail() {
    say "FAILED: $*"
    exit 1
}
skip() {
    say "SKIPPED, not passed: $*"
    [[ ${MIAC_SLURM_REQUIRED:-0} == 1 ]] && fail "MIAC_SLURM_REQUIRED=1 and the test could not run"
    exit 77
}

installed() {
    local program
    for program in munged mungekey slurmctld slurmd sbatch scontrol sinfo; do
        command -v "$program" >/dev/null || return 1
    done
}

# apt_install LOG PACKAGES...: Debian's packages, with `apt-get update` first only if the install
# fails without it; skips the test if they do not install.
apt_install() {
    local log=$1 made_policy=0 t0 status=0
    shift
    command -v apt-get >/dev/null || skip "$* are not installed and there is no apt-get"
    t0=$(date +%s.%N)
    # Package scripts must not start the system's munge and Slurm services.
    if [[ ! -e /usr/sbin/policy-rc.d ]]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        made_policy=1
    fi
    export DEBIAN_FRONTEND=noninteractive
    {
        apt-get install -y --no-install-recommends "$@" ||
            { apt-get update && apt-get install -y --no-install-recommends "$@"; }
    } >"$log" 2>&1 || status=$?
    ((made_policy)) && rm -f /usr/sbin/policy-rc.d
    if ((status)); then
        tail -n 5 "$log" >&2
        skip "apt-get could not install $* (exit $status, log $log)"
    fi
    say "installed $* in $(seconds_since "$t0") s"
}

install_slurm() {
    installed && return 0
    apt_install "$1" slurmctld slurmd slurm-client munge
    installed || skip "apt-get installed Slurm and MUNGE, but not all of munged, mungekey," \
        "slurmctld, slurmd, sbatch, scontrol and sinfo are on PATH ($PATH)"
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

# The folders, the MUNGE key and the part of slurm.conf that does not depend on the nodes; the
# caller appends its hosts, nodes and partition.
write_common_configuration() {
    rm -rf "$dir"
    mkdir -p "$dir"/{etc,state,spool,pids,logs,jobs}
    install -d -m 0755 "$dir/munge"
    install -d -m 0700 "$dir/munge-key"
    mungekey --create --keyfile="$dir/munge-key/munge.key" --force
    cat >"$SLURM_CONF" <<EOF
ClusterName=miac-ci
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$munge_socket${extra_auth_info:-}
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmctldPidFile=$dir/pids/slurmctld.pid
SlurmctldLogFile=$dir/logs/slurmctld.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerParameters=batch_sched_delay=0${extra_scheduler_parameters:-}
SlurmdParameters=config_overrides
EOF
}

# munged, then slurmctld, each in the foreground of a background job so that $! is the daemon.
start_munged_and_controller() {
    munged --foreground --key-file="$dir/munge-key/munge.key" --socket="$munge_socket" \
        --pid-file="$dir/pids/munged.pid" --log-file="$dir/logs/munged.log" \
        --seed-file="$dir/munge-key/munged.seed" </dev/null >"$dir/logs/munged.out" 2>&1 &
    daemons+=("munged $!")
    echo $! >"$dir/pids/munged.pid"
    until_ready 15 munged sh -c "munge -n -S '$munge_socket' | unmunge -S '$munge_socket'"
    # -D: in the foreground; -c: from a clean state.
    slurmctld -D -c -f "$SLURM_CONF" </dev/null >"$dir/logs/slurmctld.out" 2>&1 &
    daemons+=("slurmctld $!")
    until_ready 30 slurmctld sh -c 'scontrol ping | grep -q UP'
}

# submit NAME SHARDS SUBMIT_ARGS...: slurm/submit.sh --wait with SUBMIT_ARGS, then checks that
# NAME's task logs name shards 1/SHARDS … SHARDS/SHARDS, once each (a requeued task appends a
# second run to its log; each shard counts once).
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
    shards=$(grep -ho '(shard [0-9]*/[0-9]*)' "${logs[@]}" | sort -uV | tr '\n' ' ') || true
    expected=$(for ((i = 1; i <= count; i++)); do printf '(shard %d/%d) ' "$i" "$count"; done)
    [[ ${#logs[@]} == "$count" && $shards == "$expected" ]] ||
        fail "$name: expected $count task logs with shards 1/$count … $count/$count," \
            "found ${#logs[@]}: $shards"
}

# run_locally COMMAND ARGS...: `miac COMMAND ARGS` on this machine, without Slurm.
run_locally() {
    local command=$1 t0
    t0=$(date +%s.%N)
    "$dir/miac" "$@" >/dev/null 2>"$dir/logs/local-$command.err" ||
        fail "the local $command failed: $(tail -n 1 "$dir/logs/local-$command.err")"
    say "local miac $* in $(seconds_since "$t0") s"
}

# same_files LOCAL MERGED: every file but timings.json (wall times) byte for byte, and no
# temporary file left in MERGED; prints the count.
same_files() {
    local local=$1 merged=$2 timings differing temporaries
    timings=$(find "$local" -name timings.json | wc -l)
    ((timings > 0)) || fail "the local run into $local wrote no timings.json"
    [[ $(find "$merged" -name timings.json | wc -l) == "$timings" ]] ||
        fail "$merged lacks timings.json files"
    differing=$(diff -rq --exclude=timings.json "$local" "$merged") || true
    [[ -z $differing ]] || fail "$merged differs from the local run:"$'\n'"$differing"
    temporaries=$(find "$merged" -name '.*.tmp') || true
    [[ -z $temporaries ]] || fail "$merged holds half-written files:"$'\n'"$temporaries"
    find "$local" -type f ! -name timings.json | wc -l
}
