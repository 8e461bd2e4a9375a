#!/usr/bin/env bash
# CI's two-node Slurm test (issue 34): a cluster of two compute nodes, node1 and node2, each a
# slurmd in a network and UTS namespace of its own (its host name, its address on a veth link to
# a bridge), with munged and slurmctld in the test's own namespaces (host name ctl), all on one
# file system: the results folder and the staged miac are shared as they would be on NFS.
#
#  1. `miac reproduce --seeds 4` as a 4-task array (one CPU a node, so the tasks land on both):
#     Slurm's job completion records must name both hosts, and the merge must hold the bytes of a
#     local run.
#  2. The same array again into a fresh folder, and node2 dies while its task runs: every process
#     in node2's namespace is killed (slurmd, slurmstepd, the task's process group) and the node
#     is marked DOWN, as a health check would. The task must be requeued on node1, the dead
#     task's writer registration taken over with exactly one `warning:` line, no half-written
#     (temporary) file left, and the merge must again hold the bytes of the local run.
#  3. node2 restarted and the array again; node2's task is stopped (a node that hangs), its slurmd
#     killed and the node marked DOWN; once Slurm's requeued copy runs on node1, the first copy
#     goes on. Both must end well, the later one saying so in one warning, and the merge must
#     hold the bytes of the local run: a task that runs twice at once is harmless.
#
# The test's own network namespace has only loopback and the bridge 10.81.0.1/24; each node's has
# loopback and its veth end (node1 10.81.0.11, node2 10.81.0.12). /etc/hosts is a private bind
# mount in a mount namespace of the test's. Nothing can reach beyond those links. At the end,
# however the test ends, a submission still waiting is ended, the daemons are stopped by their
# process ids, every process left in a node's namespace is killed, the veths and the bridge are
# deleted and the mounts undone; the namespaces go with their last process.
#
# Where it cannot run (not root, no packages, namespaces not allowed) it says why and exits 77
# (skipped), never 0; with MIAC_SLURM_REQUIRED=1 it fails then.
#
#   slurm/ci-test-nodes.sh
#
# MIAC (default $CARGO_TARGET_DIR/debug/miac), MIAC_SLURM_NODES_DIR (default
# ${TMPDIR:-/tmp}/miac-slurm-nodes, wiped), MIAC_SLURM_PORTS (default "26827 26828").
#
# Beyond what slurm/ci-test.sh lists for a loopback Slurm 22.05:
#  * a requeued job waits AuthInfo's cred_expire (120 s by default) before it starts again, 10 s
#    here, and then for a scheduler's pass (sched_interval, 60 s by default; bf_interval, 30 s),
#    1 s here;
#  * with ReturnToService=2 a node the test set DOWN comes back as soon as anything on it (a
#    slurmstepd) reports, and gets tasks its dead slurmd never starts; ReturnToService=1 keeps it
#    DOWN until `scontrol update State=RESUME`;
#  * without accounting (slurmdbd) there is no sacct; jobcomp/filetxt writes one record per
#    ended job with the node it ran on, which serves instead.
set -euo pipefail
self=$(readlink -f "${BASH_SOURCE[0]}")
cd "$(dirname "$self")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/miac-bench/target}"
miac=${MIAC:-$CARGO_TARGET_DIR/debug/miac}
dir=${MIAC_SLURM_NODES_DIR:-${TMPDIR:-/tmp}/miac-slurm-nodes}
read -r ctld_port slurmd_port <<<"${MIAC_SLURM_PORTS:-26827 26828}"
export SLURM_CONF=$dir/etc/slurm.conf
munge_socket=$dir/munge/munge.socket.2
subnet=10.81.0
bridge=miac-br
nodes=(node1 node2)
seeds=4
shards=4
# A requeued job waits for its begin time, then for a pass of a scheduler: the main one's, every
# sched_interval seconds (60 by default), or the backfill's, every bf_interval (30).
extra_scheduler_parameters=,sched_interval=1,bf_interval=1
# The begin time of a requeued job is cred_expire seconds on (120 by default).
extra_auth_info=,cred_expire=10

# shellcheck source=slurm/ci-lib.sh
source slurm/ci-lib.sh

address_of() { # address_of node2 → 10.81.0.12
    echo "$subnet.$((10 + ${1#node}))"
}

# Inside a node's fresh namespaces (started by start_node): its host name and address, then slurmd
# in place of this shell, so that the pid start_node saw is the daemon's.
if [[ ${1:-} == --node ]]; then
    node=$2
    hostname "$node"
    ip link set lo up
    for ((i = 0; i < 100; i++)); do
        ip link show eth0 >/dev/null 2>&1 && break
        sleep 0.05
    done
    # replace: a node restarted in its old namespace has its address already.
    ip addr replace "$(address_of "$node")/24" dev eth0
    ip link set eth0 up
    exec slurmd -D -N "$node" -f "$SLURM_CONF"
fi

links=() # the links this test created, deleted at the end
submitter="" # the pid (and process group) of a submission running in the background
node_pids=() # "node pid" of every slurmd started, a restarted node's latest last
# $dir/netns/NODE: a bind mount of each node's network namespace, which keeps it (and its veth)
# until the end, however its processes end, and names it for `-ef`.

# Every process in NODE's network namespace, SIGKILL: a node that dies. Prints their count.
kill_namespace() {
    local space=$dir/netns/$1 proc pids=()
    for proc in /proc/[0-9]*; do
        [[ $proc/ns/net -ef $space ]] && pids+=("${proc#/proc/}")
    done
    ((${#pids[@]} == 0)) || kill -KILL "${pids[@]}" 2>/dev/null || true
    echo "${#pids[@]}"
}

cleaned=0
cleanup() {
    ((cleaned)) && return
    cleaned=1
    set +e
    local entry link
    [[ -n $submitter ]] && kill -TERM -- "-$submitter" 2>/dev/null
    stop_daemons
    for entry in "${node_pids[@]}"; do
        kill_namespace "${entry% *}" >/dev/null
        umount "$dir/netns/${entry% *}" 2>/dev/null
    done
    for link in "${links[@]}"; do
        ip link del "$link" 2>/dev/null
    done
    umount /etc/hosts 2>/dev/null
}

write_configuration() {
    write_common_configuration
    local node
    cat >>"$SLURM_CONF" <<EOF
SlurmctldHost=ctl($subnet.1)
ReturnToService=1
SlurmdTimeout=20
SlurmdSpoolDir=$dir/spool/%n
SlurmdPidFile=$dir/pids/slurmd-%n.pid
SlurmdLogFile=$dir/logs/slurmd-%n.log
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/logs/jobcomp.txt
EOF
    printf '127.0.0.1 localhost\n%s.1 ctl\n' "$subnet" >"$dir/etc/hosts"
    for node in "${nodes[@]}"; do
        echo "NodeName=$node NodeAddr=$(address_of "$node") CPUs=1 State=UNKNOWN" >>"$SLURM_CONF"
        echo "$(address_of "$node") $node" >>"$dir/etc/hosts"
    done
    echo "PartitionName=ci Nodes=$(
        IFS=,
        echo "${nodes[*]}"
    ) Default=YES MaxTime=INFINITE State=UP" >>"$SLURM_CONF"
    # The cluster's host names for every process of the test, and for nothing outside it.
    mount --bind "$dir/etc/hosts" /etc/hosts
}

# start_node NODE: its namespaces, its end of a veth pair on the bridge, its slurmd.
start_node() {
    local node=$1 pid i own
    unshare --net --uts -- "$self" --node "$node" </dev/null >"$dir/logs/$node.out" 2>&1 &
    pid=$!
    # Not a job of this shell's any more: no "Killed" line when the test kills the node.
    disown "$pid"
    own=$(readlink /proc/self/ns/net)
    for ((i = 0; i < 100; i++)); do
        [[ $(readlink "/proc/$pid/ns/net" 2>/dev/null) != "$own" ]] && break
        sleep 0.05
    done
    node_pids+=("$node $pid")
    mkdir -p "$dir/netns"
    touch "$dir/netns/$node"
    mount --bind "/proc/$pid/ns/net" "$dir/netns/$node"
    daemons+=("slurmd-$node $pid")
    ip link add "veth-$node" type veth peer name eth0 netns "$pid"
    links+=("veth-$node")
    ip link set "veth-$node" master "$bridge" up
}

pid_of() { # pid_of NODE: its slurmd's pid, the latest if it was restarted
    local entry pid=""
    for entry in "${node_pids[@]}"; do
        [[ ${entry% *} == "$1" ]] && pid=${entry#* }
    done
    echo "$pid"
}

# restart_node NODE: a new slurmd in NODE's namespace (kept by its bind mount, with its veth),
# then the node back in service.
restart_node() {
    local node=$1
    nsenter --net="$dir/netns/$node" unshare --uts -- "$self" --node "$node" </dev/null \
        >>"$dir/logs/$node.out" 2>&1 &
    node_pids+=("$node $!")
    daemons+=("slurmd-$node $!")
    disown "$!"
    scontrol update NodeName="$node" State=RESUME >/dev/null 2>&1 || true
    until_ready 30 "$node, restarted," sh -c "sinfo -h -n $node -o %T | grep -qx idle"
}

start_cluster() {
    local t0 node
    t0=$(date +%s.%N)
    hostname ctl
    ip link set lo up
    ip link add "$bridge" type bridge
    links+=("$bridge")
    ip addr add "$subnet.1/24" dev "$bridge"
    ip link set "$bridge" up
    start_munged_and_controller
    for node in "${nodes[@]}"; do
        start_node "$node"
    done
    for node in "${nodes[@]}"; do
        until_ready 30 "$node" sh -c "sinfo -h -n $node -o %T | grep -qx idle"
    done
    say "munged, slurmctld and the slurmd of ${nodes[*]} up in $(seconds_since "$t0") s" \
        "($(sinfo --version))"
    # Nothing but loopback and the test's links in any of the namespaces, and each daemon on
    # its link's address.
    local links_here listening
    links_here=$(ip -br link | awk '{ sub(/@.*/, "", $1); print $1 }' | sort | tr '\n' ' ')
    [[ $links_here == "lo $bridge $(printf 'veth-%s ' "${nodes[@]}")" ]] ||
        fail "the test's namespace has links beyond its own: $links_here"
    for node in "${nodes[@]}"; do
        links_here=$(nsenter --net="/proc/$(pid_of "$node")/ns/net" ip -br link |
            awk '{ sub(/@.*/, "", $1); print $1 }' | sort | tr '\n' ' ')
        [[ $links_here == "eth0 lo " ]] || fail "$node's namespace has links $links_here"
        listening=$(nsenter --net="/proc/$(pid_of "$node")/ns/net" ss -ltnH |
            awk '{ print $4 }' | tr '\n' ' ')
        [[ $listening == "$(address_of "$node"):$slurmd_port " ]] ||
            fail "$node's slurmd listens on $listening, not $(address_of "$node"):$slurmd_port"
    done
    listening=$(ss -ltnH | awk -v port=":$ctld_port\$" '$4 ~ port { print $4 }')
    [[ $listening == "$subnet.1:$ctld_port" ]] ||
        fail "slurmctld listens on ${listening:-nothing}, not $subnet.1:$ctld_port"
    say "links: ctl has lo, $bridge ($subnet.1) and the veths; each node lo and eth0" \
        "($(for node in "${nodes[@]}"; do printf '%s %s ' "$node" "$(address_of "$node")"; done))"
}

# hosts_of JOB: "node state×count; " for the tasks of array JOB, from the job completion records.
hosts_of() {
    awk -v job="ArrayJobId=$1" '$0 ~ " " job " " {
            for (i = 1; i <= NF; i++) { split($i, f, "="); v[f[1]] = f[2] }
            print v["NodeList"], v["JobState"]
        }' "$dir/logs/jobcomp.txt" | sort | uniq -c | awk '{ printf "%s %s×%s; ", $2, $3, $1 }'
}

# task_on NODE OUT: the pid of a miac task that runs on NODE and has registered as a writer of
# OUT, once there is one (60 s at most).
task_on() {
    local node=$1 out=$2 deadline proc
    deadline=$(($(date +%s) + 60))
    while :; do
        (($(date +%s) < deadline)) || fail "no task ran on $node within 60 s"
        for proc in /proc/[0-9]*; do
            if [[ $proc/ns/net -ef $dir/netns/$node && -e $out/.writers/$node.${proc#/proc/}.json ]]; then
                echo "${proc#/proc/}"
                return
            fi
        done
        sleep 0.05
    done
}

# start_array NAME OUT: the reproduce array into OUT with its merge, in the background
# (`submitter` is its pid), its logs moved out of the way of the last array's first.
start_array() {
    local name=$1 out=$2
    mkdir -p "$dir/jobs/before-$name"
    mv "$dir"/jobs/miac-reproduce-* "$dir/jobs/before-$name/"
    # In a process group of its own, which the clean-up ends if the test fails meanwhile.
    MIAC=$dir/miac MIAC_SLURM_DIR=$dir/jobs setsid slurm/submit.sh --wait --cpus-per-task=1 \
        --time=00:10:00 --array=1-"$shards" reproduce --seeds "$seeds" \
        --experiments "$dir/experiments" --out "$out" >"$dir/logs/submit-$name.out" 2>&1 &
    submitter=$!
}

# end_array NAME: waits for start_array's submission, which must succeed; sets `job`, the array's
# id.
end_array() {
    local name=$1 status=0 deadline=$(($(date +%s) + 180))
    while kill -0 "$submitter" 2>/dev/null; do
        (($(date +%s) < deadline)) || fail "$name: the array and its merge did not end in 180 s"
        sleep 0.2
    done
    wait "$submitter" || status=$?
    submitter=""
    ((status == 0)) || {
        cat "$dir/logs/submit-$name.out" >&2
        fail "$name: the array or its merge failed (exit $status); logs in $dir/jobs/"
    }
    job=$(sed -n 's/^array job \([0-9]*\):.*/\1/p' "$dir/logs/submit-$name.out")
}

# The two arrays' warnings, one a line.
warnings_of_tasks() {
    grep -h '^warning: ' "$dir"/jobs/miac-reproduce-*.out || true
}

# 1. Both nodes run tasks, and the merge holds the local run's bytes.
both_nodes() {
    local job hosts files
    submit reproduce "$shards" --array=1-"$shards" reproduce --seeds "$seeds" \
        --experiments "$dir/experiments" --out "$dir/slurm-reproduce"
    job=$(sed -n 's/^array job \([0-9]*\):.*/\1/p' "$dir/logs/submit-reproduce.out")
    hosts=$(hosts_of "$job")
    say "the tasks of array $job ran on: $hosts"
    [[ $hosts == *"node1 COMPLETED×"* && $hosts == *"node2 COMPLETED×"* ]] ||
        fail "the tasks did not run on both nodes: $hosts"
    run_locally reproduce --seeds "$seeds" --experiments "$dir/experiments" \
        --out "$dir/local-reproduce"
    files=$(same_files "$dir/local-reproduce" "$dir/slurm-reproduce")
    say "both nodes: the merge holds the bytes of the local run ($files files)"
}

# 2. node2 dies half a second into a task: every process in its namespace is killed (slurmd,
# slurmstepd, the task) and the node marked DOWN, as a health check would.
node_dies() {
    local out=$dir/slurm-failure t0 task killed job hosts warnings requeued files
    t0=$(date +%s.%N)
    start_array failure "$out"
    task=$(task_on node2 "$out")
    sleep 0.5
    [[ -e $out/.writers/node2.$task.json ]] ||
        fail "the task on node2 (pid $task) ended before it could be killed; it needs more seeds"
    killed=$(kill_namespace node2)
    scontrol update NodeName=node2 State=DOWN Reason="killed by the test"
    say "node2 dies: $killed processes of its namespace killed (slurmd, slurmstepd, miac pid" \
        "$task), the node marked DOWN"
    end_array failure
    hosts=$(hosts_of "$job")
    say "node failure: array $job and its merge in $(seconds_since "$t0") s; records: $hosts"
    [[ $hosts == *"node2 NODE_FAIL×"* ]] || fail "no task of array $job ended NODE_FAIL on node2"
    warnings=$(warnings_of_tasks)
    [[ $(grep -c . <<<"$warnings") == 1 && $warnings == *"taking over from "*"(pid $task on host node2)"* ]] ||
        fail "expected one warning: line taking over node2's registration, found: $warnings"
    say "the takeover: $warnings"
    # Only the requeued task finds per-seed files of its shard already written.
    requeued=$(grep -h '(shard [0-9]*/[0-9]*), [0-9]* rollouts (' "$dir"/jobs/miac-reproduce-*_*.out |
        grep -v ' (0 resumed') || true
    say "the requeued task: ${requeued:-resumed nothing (the killed copy wrote no per-seed file)}"
    files=$(same_files "$dir/local-reproduce" "$out")
    say "node failure: the merge holds the bytes of the local run ($files files), no temporary file"
}

# 3. A task runs twice at once: node2's task is stopped (SIGSTOP, a node that hangs) and its
# slurmd killed, the node marked DOWN; once Slurm's requeued copy on node1 has registered, the
# first copy goes on (SIGCONT). Both must end well, the later one saying so in one warning, and
# the merge hold the local run's bytes.
task_twice() {
    local out=$dir/slurm-twice t0 task job hosts warnings files deadline
    restart_node node2
    t0=$(date +%s.%N)
    start_array twice "$out"
    task=$(task_on node2 "$out")
    kill -STOP "$task"
    kill -KILL "$(pid_of node2)"
    scontrol update NodeName=node2 State=DOWN Reason="hangs, says the test"
    task_on node1 "$out" >/dev/null
    deadline=$(($(date +%s) + 60))
    until grep -qs 'running twice' "$dir"/jobs/miac-reproduce-*.out; do
        (($(date +%s) < deadline)) || fail "no requeued copy of node2's task within 60 s"
        sleep 0.1
    done
    kill -CONT "$task"
    say "a task twice: node2's miac (pid $task) stopped, its slurmd killed; requeued on node1," \
        "then the first copy continued"
    end_array twice
    deadline=$(($(date +%s) + 60))
    while kill -0 "$task" 2>/dev/null; do
        (($(date +%s) < deadline)) || fail "the first copy (pid $task) did not end within 60 s"
        sleep 0.1
    done
    hosts=$(hosts_of "$job")
    # The merge may have started while the first copy still ran, and said so.
    warnings=$(warnings_of_tasks | grep -v 'the merge reads what the shards have written') || true
    [[ $(grep -c . <<<"$warnings") == 1 && $warnings == *"running twice, here and as pid $task on host node2"* ]] ||
        fail "expected one warning: line naming the first copy, found: $warnings"
    say "the twin: $warnings"
    files=$(same_files "$dir/local-reproduce" "$out")
    say "a task twice: array $job and its merge in $(seconds_since "$t0") s ($hosts), the merge" \
        "holds the bytes of the local run ($files files)"
}

run_test() {
    trap cleanup EXIT
    trap 'exit 130' INT TERM
    stop_leftovers
    write_configuration
    cp "$miac" "$dir/miac"
    cp -r harness/experiments "$dir/experiments"
    start_cluster
    both_nodes
    node_dies
    task_twice
    stop_daemons
    say "passed in $(seconds_since "$MIAC_SLURM_CI_STARTED") s: the three merges hold the bytes" \
        "of the local run (timings.json, wall times, not compared); daemons stopped"
}

if [[ ${1:-} == --in-namespace ]]; then
    run_test
    exit
fi
[[ $(id -u) == 0 ]] ||
    skip "it starts munged, slurmctld and slurmd and makes network namespaces as root; uid $(id -u)"
[[ -x $miac ]] || fail "MIAC=$miac is not an executable (cargo test --workspace builds it)"
if ! command -v ip >/dev/null || ! command -v ss >/dev/null; then
    apt_install "${TMPDIR:-/tmp}/miac-slurm-nodes-apt.log" iproute2
fi
for program in ip ss unshare nsenter mount; do
    command -v "$program" >/dev/null || skip "it needs $program (iproute2, util-linux)"
done
install_slurm "${TMPDIR:-/tmp}/miac-slurm-nodes-apt.log"
probe=$(unshare --net --uts --mount -- sh -c 'ip link add miac-probe type bridge' 2>&1) ||
    skip "network, UTS and mount namespaces with a bridge are not allowed here: $probe"
exec unshare --net --uts --mount --propagation private -- "$self" --in-namespace
