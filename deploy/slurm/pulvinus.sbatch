#!/bin/bash
# pulvinus on a SLURM allocation: the master on the first node, a worker on
# every other allocated core (the paper's layout: 23 workers on a 24-core
# node), any number of nodes.
#
#   sbatch --nodes=2 --ntasks-per-node=24 deploy/slurm/pulvinus.sbatch \
#       run /shared/runs/moving-c0-s1 --seed 1 --energy-cost 0
#   sbatch --array=0-287%8 --ntasks-per-node=24 deploy/slurm/pulvinus.sbatch \
#       grid deploy/experiments/paper.toml /shared/runs/paper
#
# run RUN_DIR [flags]  one run; flags go to `master run`.
# grid FILE OUT        one cell of an experiment grid per array task (cell
#                      $SLURM_ARRAY_TASK_ID in `master experiment --dry-run`
#                      order; deploy/slurm/submit-grid.sh sizes the array).
#
# Requeue-friendly: a job that is preempted and requeued, hits its time
# limit, or is cancelled and submitted again finds its run directory and
# resumes it exactly where its last committed round left off; the result is
# bit for bit the undisturbed run's. Directories must be on storage every
# node sees and that outlives the job.
#
# Environment:
#   PULVINUS_BIN   directory with the master and worker binaries
#                  (default: $SLURM_SUBMIT_DIR/target/release)
#   PULVINUS_PORT  the master's port (default: 20000 + job ID mod 20000)
#   PULVINUS_HOST  the name or address workers dial (default: this node's
#                  hostname; set it when that is not the cluster network's)
#
#SBATCH --job-name=pulvinus
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --signal=B:TERM@120
set -euo pipefail

usage="usage: sbatch pulvinus.sbatch run RUN_DIR [master run flags] | grid FILE OUT"
mode=${1:?$usage}
shift
bin=${PULVINUS_BIN:-${SLURM_SUBMIT_DIR:-$PWD}/target/release}
for b in master worker; do
    [[ -x "$bin/$b" ]] || { echo "pulvinus: no $b binary in $bin (set PULVINUS_BIN)" >&2; exit 2; }
done

# The master runs here, on the first node; workers dial it by name.
host=${PULVINUS_HOST:-$(hostname)}
port=${PULVINUS_PORT:-$((20000 + ${SLURM_JOB_ID:-0} % 20000))}
listen=(--workers 0 --listen "0.0.0.0:$port")
# A token made for this job, handed to the master and the workers in the
# environment (never on a command line, where `ps` would show it).
PULVINUS_TOKEN=$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')
export PULVINUS_TOKEN
job="job ${SLURM_JOB_ID:-?}, restart ${SLURM_RESTART_COUNT:-0}"

case "$mode" in
run)
    run_dir=${1:?$usage}
    shift
    mkdir -p "$(dirname "$run_dir")"
    if [[ -e "$run_dir/run.db" ]]; then
        echo "pulvinus: resuming $run_dir ($job)"
        "$bin/master" resume "$run_dir" "${listen[@]}" &
    else
        echo "pulvinus: starting $run_dir ($job)"
        "$bin/master" run --out "$run_dir" "${listen[@]}" "$@" &
    fi
    ;;
grid)
    file=${1:?$usage}
    out=${2:?$usage}
    cell=${SLURM_ARRAY_TASK_ID:?grid mode runs as a job array: sbatch --array=0-N}
    echo "pulvinus: cell $cell of $file in $out ($job)"
    "$bin/master" experiment "$file" --out "$out" --cell "$cell" "${listen[@]}" &
    ;;
*)
    echo "pulvinus: unknown mode '$mode'; $usage" >&2
    exit 2
    ;;
esac
master_pid=$!

# Workers on every allocated core but the master's. They retry until the
# master listens, and leave when it says the run is over.
tasks=${SLURM_NTASKS:-1}
workers=$((tasks > 1 ? tasks - 1 : 1))
srun --ntasks="$workers" --cpus-per-task=1 --kill-on-bad-exit=0 \
    "$bin/worker" --master "http://$host:$port" --retry-seconds 120 &
workers_pid=$!

# Preemption, scancel and the time limit send TERM: the master finishes
# its round, commits it and exits; the next start resumes from there.
trap 'kill -TERM "$master_pid" 2>/dev/null || true' TERM INT

status=0
wait "$master_pid" || status=$?
# A trapped signal interrupts `wait`; wait again for the master itself.
while kill -0 "$master_pid" 2>/dev/null; do
    wait "$master_pid" || status=$?
done
kill -TERM "$workers_pid" 2>/dev/null || true
wait "$workers_pid" 2>/dev/null || true
echo "pulvinus: master exited with status $status"
exit "$status"
