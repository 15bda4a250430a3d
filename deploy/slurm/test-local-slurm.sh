#!/bin/bash
# Brings up a real one-node SLURM cluster on this machine (munged,
# slurmctld, slurmd from Debian's slurm-wlm and munge, everything under a
# temporary directory), and runs the project's own job script on it:
#   1. a short run with sbatch, checked complete in its run directory;
#   2. the same run as a second job, scancel'ed mid-run and submitted
#      again: it must resume and finish with exactly the first run's rows;
#   3. the same run as a third job, requeued mid-run (as preemption does):
#      SLURM restarts it, and it must finish with the first run's rows;
#   4. a two-cell experiment grid as a job array, through submit-grid.sh.
# Every daemon it started is stopped by PID on exit.
#
#   deploy/slurm/test-local-slurm.sh        (needs root, slurm-wlm, munge,
#                                            and the binaries in target/debug)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${PULVINUS_BIN:-$root/target/debug}
for b in master worker; do
    [[ -x "$bin/$b" ]] || { echo "test-local-slurm: build first: no $bin/$b" >&2; exit 2; }
done
for tool in munged slurmctld slurmd sbatch; do
    command -v "$tool" >/dev/null || { echo "test-local-slurm: $tool missing: apt-get install slurm-wlm munge" >&2; exit 2; }
done
started=$(date +%s)
work=$(mktemp -d /tmp/pulvinus-slurm.XXXXXX)
pids=()
cleanup() {
    local status=$?
    for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
    if [[ $status -ne 0 ]]; then
        echo "test-local-slurm: FAILED; logs:" >&2
        for log in "$work"/*.log "$work"/*.out; do
            [[ -e "$log" ]] && { echo "== $log" >&2; tail -n 30 "$log" >&2; }
        done
    fi
    rm -rf "$work"
    exit $status
}
trap cleanup EXIT

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
node=$(hostname -s)
mkdir -p "$work/state" "$work/spool" "$work/runs"

# munge, on its own socket and key.
dd if=/dev/urandom of="$work/munge.key" bs=1024 count=1 status=none
chmod 400 "$work/munge.key"
munged --foreground --force --key-file="$work/munge.key" --socket="$work/munge.sock" \
    --pid-file="$work/munged.pid" --log-file="$work/munged.log" --seed-file="$work/munge.seed" \
    2>>"$work/munged.log" &
pids+=($!)
for _ in $(seq 100); do [[ -S "$work/munge.sock" ]] && break; sleep 0.1; done
[[ -S "$work/munge.sock" ]] || { echo "munged never made its socket: $(cat "$work/munged.log")" >&2; exit 1; }

cat > "$work/slurm.conf" <<CONF
ClusterName=pulvinustest
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$(free_port)
SlurmdPort=$(free_port)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$work/munge.sock
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
KillWait=30
NodeName=$node NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$work/slurm.conf
slurmctld -D -i -f "$SLURM_CONF" 2>>"$work/slurmctld.log" &
pids+=($!)
slurmd -D -f "$SLURM_CONF" -N "$node" 2>>"$work/slurmd.log" &
pids+=($!)
for i in $(seq 300); do
    state=$(sinfo -h -o %T 2>/dev/null || true)
    [[ "$state" == idle ]] && break
    [[ $i -eq 300 ]] && { echo "the node never came up (state: '$state')" >&2; exit 1; }
    sleep 0.1
done
echo "test-local-slurm: cluster up in $(( $(date +%s) - started )) s"

job_script=$root/deploy/slurm/pulvinus.sbatch
run_args=(--evaluations 1380 --population 46 --seed 5 --env moving)
# Two tasks (the master's and one worker's) whatever the machine's size, so
# that a run's length does not shrink with its core count. A run that is
# to be interrupted is given at least 20 ms an evaluation (the worker's
# PULVINUS_FAULT_DELAY_MS): its 1 380 take 28 s however fast the machine
# is, and the interruption lands mid-run.
submit() { # NAME RUN_DIR [slow]
    local slow=${3:+,PULVINUS_FAULT_DELAY_MS=20}
    sbatch --parsable --ntasks=2 --output="$work/$1.out" \
        --export=ALL,PULVINUS_BIN="$bin$slow" "$job_script" run "$2" "${run_args[@]}"
}
gone() { [[ -z "$(squeue -h -j "$1" -o %i 2>/dev/null)" ]]; }
wait_gone() { # JOB SECONDS
    for _ in $(seq $(( $2 * 10 ))); do gone "$1" && return 0; sleep 0.1; done
    echo "job $1 still there after $2 s" >&2; return 1
}
rows() { cut -d, -f1-16 "$1/evaluations.csv"; }
row_count() { [[ -e "$1/evaluations.csv" ]] && wc -l < "$1/evaluations.csv" || echo 0; }
complete() { python3 -c 'import json,sys; sys.exit(json.load(open(sys.argv[1]))["status"] != "complete")' "$1/summary.json"; }
wait_rows() { # RUN_DIR ROWS SECONDS
    for _ in $(seq $(( $3 * 10 ))); do [[ $(row_count "$1") -ge $2 ]] && return 0; sleep 0.1; done
    echo "$1 never reached $2 rows" >&2; return 1
}

# 1. An undisturbed run.
a=$work/runs/a
job=$(submit a "$a")
wait_gone "$job" 300
complete "$a" || { echo "run a did not complete" >&2; exit 1; }
[[ $(row_count "$a") -eq 1381 ]] || { echo "run a has $(row_count "$a") rows" >&2; exit 1; }
echo "test-local-slurm: [$(( $(date +%s) - started )) s] job $job ran the run to completion"

# 2. Cancelled mid-run, submitted again: resumes.
b=$work/runs/b
job=$(submit b "$b" slow)
wait_rows "$b" 300 120
scancel "$job"
wait_gone "$job" 120
echo "test-local-slurm: [$(( $(date +%s) - started )) s] job $job cancelled"
cut_at=$(row_count "$b")
if complete "$b" 2>/dev/null; then echo "run b finished before it was cancelled" >&2; exit 1; fi
job=$(submit b2 "$b" slow)
wait_gone "$job" 300
grep -q "resuming $b" "$work/b2.out" || { echo "the resubmitted job did not resume" >&2; exit 1; }
complete "$b" || { echo "run b did not complete after resubmission" >&2; exit 1; }
diff <(rows "$a") <(rows "$b") > /dev/null || { echo "the resumed run differs from the undisturbed one" >&2; exit 1; }
echo "test-local-slurm: [$(( $(date +%s) - started )) s] job cancelled at $((cut_at - 1)) evaluations, resubmitted, resumed: same rows as the undisturbed run"

# 3. Requeued mid-run (what preemption does): SLURM restarts the job itself.
c=$work/runs/c
job=$(submit c "$c" slow)
wait_rows "$c" 300 120
scontrol requeue "$job"
# A requeued job waits (BeginTime, 2 min) before it is eligible again; a
# real preemption waits just the same. Let it start as soon as it is pending.
pending=""
for _ in $(seq 1200); do
    if [[ "$(squeue -h -j "$job" -o %T 2>/dev/null)" == PENDING ]]; then
        pending=yes
        break
    fi
    sleep 0.1
done
[[ -n $pending ]] || { echo "job $job never went back to pending after its requeue" >&2; exit 1; }
if complete "$c" 2>/dev/null; then echo "run c finished before it was requeued" >&2; exit 1; fi
scontrol update JobId="$job" StartTime=now
echo "test-local-slurm: [$(( $(date +%s) - started )) s] job $job requeued"
wait_gone "$job" 300
grep -q "resuming $c (job $job, restart 1)" "$work/c.out" || { echo "the requeued job did not resume" >&2; exit 1; }
complete "$c" || { echo "run c did not complete after requeue" >&2; exit 1; }
diff <(rows "$a") <(rows "$c") > /dev/null || { echo "the requeued run differs from the undisturbed one" >&2; exit 1; }
echo "test-local-slurm: [$(( $(date +%s) - started )) s] job requeued mid-run, restarted by SLURM, resumed: same rows"

# 4. A grid as a job array, one task per cell, through submit-grid.sh.
cat > "$work/grid.toml" <<GRID
name = "slurm-test"
evaluations = 92
population = 46
seeds = 1

[[group]]
name = "environments"
environments = ["stationary", "blocked"]
max_solar = [1]
GRID
job=$(PULVINUS_BIN=$bin "$root/deploy/slurm/submit-grid.sh" "$work/grid.toml" "$work/grid" \
    --parsable --ntasks="$(nproc)" --output="$work/grid-%a.out")
wait_gone "$job" 300
for cell in stationary-solar1-cost0 blocked-solar1-cost0; do
    complete "$work/grid/$cell/seed-0" || { echo "grid cell $cell did not complete" >&2; exit 1; }
done
echo "test-local-slurm: [$(( $(date +%s) - started )) s] grid of 2 cells ran as array job $job"

echo "test-local-slurm: passed in $(( $(date +%s) - started )) s"
