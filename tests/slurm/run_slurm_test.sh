#!/usr/bin/env bash
# A navlab experiment as a SLURM job array on a real, one-node cluster that
# this script starts on localhost and stops again:
#   1. munged with a key generated into a temporary folder; slurmctld and
#      slurmd (SlurmUser root, no cgroups, no accounting) with a slurm.conf
#      written there, on two free ports; wait for the node to be idle;
#   2. `navlab slurm FILE --submit` on 4 trials of a few seconds (random
#      agent, two phases, a --set that the tasks must get): a job array of 4
#      tasks and a check job after it (`navlab status`, then `navlab report`);
#   3. while their trials run, `scontrol requeue` of task 1 (SLURM sends each
#      of its processes SIGTERM; navlab saves its state and exits 75; SLURM
#      runs the task again) and the time-limit warning to task 2 (SIGUSR1 to
#      its shell, which passes it on to navlab as SIGTERM; navlab saves and
#      exits 75; the task requeues itself); both resume when they run again;
#   4. every task and the check job must end COMPLETED, tasks 1 and 2 started
#      twice, and the run folder must equal a local `navlab run` of the same
#      file, byte for byte (every file but the logs, navlab's .navlab
#      folder and the reports), and the check job must have made the report
#      (where /usr/bin/python3 has the report's packages).
#
#   tests/slurm/run_slurm_test.sh NAVLAB_BINARY
#
# Exit code 0: passed; 1: failed; 77: skipped, where SLURM cannot start here
# (not root, slurm-wlm or munge missing, a daemon that does not come up),
# saying why. NAVLAB_KEEP_SLURM_TEST=1 keeps the temporary folder.
set -uo pipefail

if [ $# -ne 1 ] || [ ! -x "$1" ]; then
  echo "usage: $0 NAVLAB_BINARY" >&2
  exit 2
fi
navlab=$(realpath "$1")
PATH=$PATH:/usr/sbin:/sbin
start=$SECONDS

skip() {
  echo "SKIPPED: $*" >&2
  exit 77
}
fail() {
  echo "FAILED: $*" >&2
  show_logs
  exit 1
}
say() { echo "slurm test [$((SECONDS - start)) s]: $*"; }

[ "$(id -u)" -eq 0 ] ||
  skip "not root: the one-node cluster runs slurmctld and slurmd as root (SlurmUser=root)"
for b in munged munge slurmctld slurmd sbatch scontrol squeue sinfo scancel python3; do
  command -v "$b" >/dev/null ||
    skip "$b not found: apt-get install slurm-wlm munge (scripts/dev.sh test installs them)"
done

tmp=$(mktemp -d /tmp/navlab_slurm_test.XXXXXX)
# munged wants every folder above its socket searchable by everyone
chmod 755 "$tmp"
mkdir -p "$tmp/munge" "$tmp/munge-key" "$tmp/state" "$tmp/spool"
chmod 700 "$tmp/munge-key"
export SLURM_CONF=$tmp/slurm.conf
munge_pid= ctld_pid= slurmd_pid=

show_logs() {
  local f
  for f in "$tmp/submit.out" "$tmp/slurmctld.log" "$tmp/slurmd.log" \
           "$tmp"/runs\ here/slurm/.navlab/slurm/*.log; do
    [ -f "$f" ] || continue
    echo "---- $f (end)" >&2
    tail -n 40 "$f" >&2
  done
  echo "---- squeue" >&2
  squeue -a 2>&1 | head -20 >&2
}

# Every job, then every daemon this script started; last, any process that
# still carries this cluster's SLURM_CONF (a task that outlived its slurmd).
cleanup() {
  local rc=$? pid i
  trap - EXIT
  if [ -n "$ctld_pid" ] && kill -0 "$ctld_pid" 2>/dev/null; then
    scancel --quiet --user="$(id -un)" 2>/dev/null
    for i in $(seq 1 100); do
      [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break
      sleep 0.2
    done
  fi
  for pid in $slurmd_pid $ctld_pid $munge_pid; do
    kill "$pid" 2>/dev/null
  done
  for pid in $slurmd_pid $ctld_pid $munge_pid; do
    wait "$pid" 2>/dev/null
  done
  for pid in $(grep -lsF "SLURM_CONF=$SLURM_CONF" /proc/[0-9]*/environ |
               cut -d/ -f3); do
    [ "$pid" != $$ ] && kill -KILL "$pid" 2>/dev/null
  done
  if [ -n "${NAVLAB_KEEP_SLURM_TEST:-}" ]; then
    echo "kept $tmp" >&2
  else
    rm -rf "$tmp"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

# --- the cluster --------------------------------------------------------------

dd if=/dev/urandom of="$tmp/munge-key/munge.key" bs=1024 count=1 status=none
chmod 600 "$tmp/munge-key/munge.key"
munge_socket=$tmp/munge/munge.socket
munged -F --socket="$munge_socket" --key-file="$tmp/munge-key/munge.key" \
  --pid-file="$tmp/munge/munged.pid" --log-file="$tmp/munge/munged.log" \
  --seed-file="$tmp/munge/munged.seed" >"$tmp/munged.out" 2>&1 &
munge_pid=$!
for i in $(seq 1 50); do
  munge -n -S "$munge_socket" >/dev/null 2>&1 && break
  kill -0 "$munge_pid" 2>/dev/null || break
  sleep 0.1
done
munge -n -S "$munge_socket" >/dev/null 2>&1 ||
  skip "munged did not start: $(cat "$tmp/munged.out" "$tmp/munge/munged.log" 2>/dev/null)"

read -r ctld_port slurmd_port < <(python3 -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')
# this machine's processors and memory, as slurmd sees them
hardware=$(slurmd -C 2>/dev/null | head -n 1 | tr ' ' '\n' |
           grep -E '^(CPUs|Boards|SocketsPerBoard|CoresPerSocket|ThreadsPerCore|RealMemory)=' |
           tr '\n' ' ')
[ -n "$hardware" ] || hardware="CPUs=$(nproc)"
cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$hardware")

# cred_expire: a requeued job waits that long before it may start again
# (default 120 s); sched_interval: the scheduler's pass over the pending jobs
# (default 60 s), which starts a requeued job once it may
cat >"$SLURM_CONF" <<EOF
ClusterName=navlabtest
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$munge_socket,cred_expire=10
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
SchedulerParameters=sched_interval=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
KillWait=15
MinJobAge=600
NodeName=localhost NodeAddr=127.0.0.1 $hardware State=UNKNOWN
PartitionName=navlab Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF

slurmctld -D -f "$SLURM_CONF" >"$tmp/slurmctld.out" 2>&1 &
ctld_pid=$!
slurmd -D -N localhost -f "$SLURM_CONF" >"$tmp/slurmd.out" 2>&1 &
slurmd_pid=$!
node=
for i in $(seq 1 150); do
  node=$(sinfo -h -n localhost -o %T 2>/dev/null)
  [ "$node" = idle ] && break
  kill -0 "$ctld_pid" 2>/dev/null ||
    skip "slurmctld did not start: $(cat "$tmp/slurmctld.out"; tail -n 30 "$tmp/slurmctld.log" 2>/dev/null)"
  kill -0 "$slurmd_pid" 2>/dev/null ||
    skip "slurmd did not start: $(cat "$tmp/slurmd.out"; tail -n 30 "$tmp/slurmd.log" 2>/dev/null)"
  sleep 0.2
done
[ "$node" = idle ] ||
  skip "the node is not idle after 30 s (${node:-no answer}): $(tail -n 20 "$tmp/slurmctld.log" "$tmp/slurmd.log" 2>/dev/null)"
say "one-node cluster up ($hardware)"

# --- the experiment -----------------------------------------------------------

# 4 trials of several seconds each, long enough that the requeue below
# reaches tasks 1 and 2 while their trials run: a tiny platform, so that the
# random agent swims to the step limit; max_steps comes from --set, which every task must
# get as well.
mkdir -p "$tmp/exp dir"
exp="$tmp/exp dir/slurm test.toml"
cat >"$exp" <<'EOF'
[experiment]
name = "slurm-test"
seeds = [0, 1, 2, 3]
episodes = 30000
trajectory_every = 7500

[env]
plugin = "circular_mwm"
platform_radius = 0.05
max_steps = 100

[encoder]
plugin = "sightlines_raw"

[agent]
plugin = "random"

[[phase]]
name = "acquisition"
episodes = 24000

[[phase]]
name = "probe"
episodes = 6000
env.platform_present = false
EOF
sets=(--set env.max_steps=5000)
run="$tmp/runs here/slurm"
local_run="$tmp/runs here/local"

"$navlab" slurm "$exp" --out "$run" --cpus 1 "${sets[@]}" --submit \
  >"$tmp/submit.out" 2>&1 || fail "navlab slurm --submit failed"
array=$(sed -n 's/^submitted the job array \([0-9]*\).*/\1/p' "$tmp/submit.out")
check=$(sed -n 's/^submitted the check job \([0-9]*\).*/\1/p' "$tmp/submit.out")
[ -n "$array" ] && [ -n "$check" ] || fail "no job ids in the output of navlab slurm --submit"
say "submitted the array $array and the check job $check"

# the local run meanwhile, on what the cluster leaves of this machine
"$navlab" run "$exp" --out "$local_run" "${sets[@]}" --jobs 2 >"$tmp/local.out" 2>&1 &
local_pid=$!

task_state() { scontrol -o show job "${array}_$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p'; }

# The process id of task $1's batch shell: the parent of its navlab (the
# script starts navlab in the background). Found through /proc/PID/stat and
# the shells' environment: reading a busy navlab's cmdline or environ waits
# for its memory map's lock, and under load took seconds.
batch_shell() {
  local proc comm stat ppid env
  for proc in /proc/[0-9]*; do
    read -r comm <"$proc/comm" 2>/dev/null || continue
    [ "$comm" = navlab ] || continue
    read -r stat <"$proc/stat" 2>/dev/null || continue
    read -r _ ppid _ <<<"${stat##*) }"
    env=$(tr '\0' '\n' <"/proc/$ppid/environ" 2>/dev/null) || continue
    grep -qx "SLURM_CONF=$SLURM_CONF" <<<"$env" || continue
    grep -qx "SLURM_ARRAY_JOB_ID=$array" <<<"$env" || continue
    grep -qx "SLURM_ARRAY_TASK_ID=$1" <<<"$env" || continue
    echo "$ppid"
    return
  done
}

# --- tasks 1 and 2 stopped while they run -------------------------------------

# Task 1 is requeued (SLURM sends TERM to each of its processes; navlab saves
# and exits 75; SLURM runs the task again). Task 2 gets the shell's warning
# that SLURM sends before a time limit (USR1, passed on to navlab as TERM;
# navlab saves and exits 75; the task requeues itself).
#
# navlab catches TERM from when its trials start (the trial's status.toml;
# task k runs trial k - 1, seed k - 1); a task that SLURM shows RUNNING may
# still be loading, and a TERM then ends it unsaved. Only the files are
# watched: on a loaded machine one scontrol call can take seconds, longer
# than a slice of these trials.
# From here this shell runs before the tasks' trials (root may raise its
# priority; the tasks, slurmd and the local run keep theirs): on a loaded
# machine a shell at their priority waited seconds for each command it ran.
renice -n -10 -p $$ >/dev/null 2>&1 || true
until [ -f "$run/seed_0/status.toml" ] && [ -f "$run/seed_1/status.toml" ]; do
  ((SECONDS - start < 90)) ||
    fail "the trials of tasks 1 and 2 did not run together within 90 s ($(task_state 1), $(task_state 2))"
  sleep 0.05
done
say "the trials of tasks 1 and 2 run"
# Task 2's warning first, sent as slurmstepd sends --signal=B:USR1@T: to the
# task's batch shell. Not through `scancel --batch --signal=USR1`: SLURM
# 22.05 answers it "try again later" for an array with pending tasks, and
# scancel retries every few seconds, signalling the task again each time (also
# once it runs again), while under load its first attempt can take seconds.
shell=$(batch_shell 2)
[ -n "$shell" ] || fail "no batch shell of task 2 found"
kill -USR1 "$shell" || fail "kill -USR1 of task 2's batch shell ($shell) failed"
# then task 1's requeue, which can take seconds under load
scontrol requeue "${array}_1" || fail "scontrol requeue ${array}_1 failed"
say "warned task 2 and requeued task 1 while they ran"

# --- until the check job has ended ---------------------------------------------

while [ -n "$(squeue -h -j "$array,$check" -o %i 2>/dev/null)" ]; do
  ((SECONDS - start < 150)) || fail "the array and its check job did not end within 150 s"
  sleep 0.5
done
say "the array and its check job have ended"

for k in 1 2 3 4; do
  state=$(task_state "$k")
  [ "$state" = COMPLETED ] || fail "task $k ended $state, not COMPLETED"
done
for k in 1 2; do
  restarts=$(scontrol -o show job "${array}_$k" | sed -n 's/.* Restarts=\([0-9]*\).*/\1/p')
  [ "$restarts" = 1 ] || fail "task $k started $((restarts + 1)) time(s), not twice"
  grep -q "navlab saved its state and stopped (exit 75)" "$run/.navlab/slurm/${array}_$k.log" ||
    fail "task $k's log does not show navlab saving its state and exiting with code 75"
done
grep -q "requeueing ${array}_2" "$run/.navlab/slurm/${array}_2.log" ||
  fail "task 2 did not requeue itself"
check_state=$(scontrol -o show job "$check" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
[ "$check_state" = COMPLETED ] || fail "the check job (navlab status) ended $check_state"
if /usr/bin/python3 -c 'import matplotlib, numpy, scipy, pandas' 2>/dev/null; then
  [ -s "$run/report/index.html" ] ||
    fail "the check job made no report: $(cat "$run/.navlab/slurm/check_$check.log")"
fi

wait "$local_pid" || fail "the local run failed: $(cat "$tmp/local.out")"
differences=$(diff -r --exclude=.navlab --exclude='*.log' --exclude=report "$local_run" "$run" 2>&1 |
  head -n 20)
[ -z "$differences" ] || fail "the SLURM run differs from the local run: $differences"
say "passed: 4 array tasks, two stopped mid-run and resumed, identical to a local run"
