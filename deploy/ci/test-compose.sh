#!/bin/bash
# The compose cluster, run for real: deploy/docker/compose.yaml brought up
# with podman-compose (a master and 3 workers, a token, a short run), then
#   - `master health` passes inside the master's container;
#   - a worker container is stopped mid-run, and the run goes on;
#   - the master container is restarted mid-run, and resumes its run
#     (--resume-existing), its workers rejoining (one at least: see below);
#   - the run completes with evaluations identical to the same run made
#     without containers;
#   - everything is taken down: containers, the volume, the network (also
#     when a check fails).
#
# No registry is reachable from the test machines, so the image's base is
# made here: a minimal Debian (debootstrap, from the machine's own apt
# source) imported as localhost/pulvinus-base:bookworm (kept as a cache),
# and the image is the Dockerfile's `prebuilt` target with the host's
# binaries. Podman runs with runc and cgroupfs (crun and systemd cgroups
# are refused on these machines), set in a containers.conf of its own.
#
#   deploy/ci/test-compose.sh        (needs root; PULVINUS_BIN: the binaries, default target/debug)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${PULVINUS_BIN:-$root/target/debug}
work=$(mktemp -d /tmp/pulvinus-compose.XXXXXX)
project=pulvinus-ci-$$
base=localhost/pulvinus-base:bookworm
image=localhost/pulvinus:latest
budget=9200 # 100 rounds of 92
token=$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')
master=${project}_master_1
started=$(date +%s)

say() { echo "test-compose: $*"; }

if ! command -v podman-compose >/dev/null || ! command -v runc >/dev/null || ! command -v debootstrap >/dev/null; then
    say "installing podman, runc, podman-compose and debootstrap"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q podman runc podman-compose debootstrap >/dev/null
fi

export CONTAINERS_CONF=$work/containers.conf
cat >"$CONTAINERS_CONF" <<'EOF'
[containers]
default_ulimits = []
# Logs in files, readable with `podman logs` also where journald is not running.
log_driver = "k8s-file"

[engine]
cgroup_manager = "cgroupfs"
runtime = "runc"
EOF

# Down: podman-compose 1.0.3's `down -v` leaves the containers' anonymous
# volumes (the image's VOLUME /runs in every worker) and the network, so
# they go here too.
down() {
    podman ps -aq --filter "label=io.podman.compose.project=$project" | xargs -r podman rm -f -v >/dev/null 2>&1 || true
    compose down -v >/dev/null 2>&1 || true
    podman network rm -f "${project}_default" >/dev/null 2>&1 || true
}

# The workers take at least 5 ms an evaluation (the fault-injection hook
# PULVINUS_FAULT_DELAY_MS, in an override file), so the run lasts 15 s or
# more however fast the machine is, and the stop and the restart below
# land mid-run.
cat >"$work/slow-workers.yaml" <<'YAML'
services:
  worker:
    environment:
      PULVINUS_FAULT_DELAY_MS: "5"
YAML
compose() {
    PULVINUS_TOKEN=$token PULVINUS_EVALUATIONS=$budget PULVINUS_SEED=0 PULVINUS_WORKERS=3 \
        podman-compose -p "$project" -f "$root/deploy/docker/compose.yaml" -f "$work/slow-workers.yaml" "$@"
}

cleanup() {
    local status=$?
    if ((status != 0)); then
        say "FAILED; the master container's last lines:"
        podman logs "$master" 2>&1 | tail -25 || true
        for w in 1 2 3; do
            say "worker $w's last lines:"
            podman logs "${project}_worker_$w" 2>&1 | grep -v "level=error" | tail -40 || true
        done
    fi
    down
    podman volume ls -q --filter "label=io.podman.compose.project=$project" | xargs -r podman volume rm -f >/dev/null 2>&1 || true
    podman rmi -f "$image" >/dev/null 2>&1 || true
    rm -rf "$root/deploy/docker/bin" "$work"
    exit "$status"
}
trap cleanup EXIT

# The base image, from the machine's own Debian mirror.
if ! podman image exists "$base"; then
    mirror=$(sed -n 's/^URIs: *//p' /etc/apt/sources.list.d/debian.sources 2>/dev/null | head -1)
    mirror=${mirror:-http://deb.debian.org/debian}
    say "making the base image $base (debootstrap from $mirror)"
    debootstrap --variant=minbase bookworm "$work/rootfs" "$mirror" >"$work/debootstrap.log" 2>&1 ||
        { tail -20 "$work/debootstrap.log"; exit 1; }
    tar -C "$work/rootfs" -c . | podman import - "$base" >/dev/null
    rm -rf "$work/rootfs"
fi

# The image: the Dockerfile's runtime with the host's binaries.
install -d "$root/deploy/docker/bin"
install -m 0755 -t "$root/deploy/docker/bin" "$bin/master" "$bin/worker" "$bin/hardware-worker"
podman build -q -f "$root/deploy/docker/Dockerfile" --target prebuilt \
    --build-arg "RUNTIME_IMAGE=$base" -t "$image" "$root" >/dev/null
say "built $image"

# The same run without containers.
"$bin/master" run --threads 2 --evaluations "$budget" --seed 0 --out "$work/reference" >/dev/null 2>&1

volumes_before_up=$(podman volume ls -q | sort)
compose up -d >"$work/up.log" 2>&1 || { cat "$work/up.log"; exit 1; }
volume=$(podman volume inspect "${project}_runs" --format '{{.Mountpoint}}')
run=$volume/run

# Evaluations the containerised run has committed.
committed() {
    python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["evaluations"])' "$run/summary.json" 2>/dev/null || echo 0
}
# Waits until `committed` reaches $1 (at most $2 s).
wait_for() {
    local deadline=$(($(date +%s) + $2))
    until (($(committed) >= $1)); do
        (($(date +%s) < deadline)) || { say "the run did not reach $1 evaluations (at $(committed))"; exit 1; }
        sleep 0.2
    done
}

deadline=$(($(date +%s) + 120))
until health=$(podman exec "$master" master health --url http://127.0.0.1:50051 2>&1); do
    (($(date +%s) < deadline)) || { say "master health never passed: $health"; exit 1; }
    sleep 1
done
say "master health inside the container: $health"

wait_for $((budget / 5)) 300
podman stop -t 10 "${project}_worker_1" >/dev/null
at=$(committed)
say "stopped ${project}_worker_1 at $at evaluations"
wait_for $((at + 3 * 92)) 300
say "the run went on without it: $(committed) evaluations"

wait_for $((budget / 2)) 300
at=$(committed)
podman restart -t 60 "$master" >/dev/null
say "restarted the master container at $at evaluations"
# The workers rejoin the restarted master: the run completes only with
# one (the master has none of its own). A worker may wait longer: podman
# 4.3's name server (aardvark-dns 1.4) leaves some containers' lookups
# unanswered for 30-80 s after the network changes, a restart included,
# so a worker that has not rejoined by the end must still be trying.
rejoined_count() {
    podman logs "$master" 2>&1 | sed -n '/holds a run; resuming it/,$p' | grep -c "worker joined" || true
}
deadline=$(($(date +%s) + 300))
until [[ "$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["status"])' "$run/summary.json" 2>/dev/null)" == complete ]]; do
    (($(date +%s) < deadline)) || { say "the run did not complete (at $(committed)); $(rejoined_count) workers rejoined"; exit 1; }
    sleep 0.5
done
rejoined=$(rejoined_count)
say "$rejoined of the 2 running workers rejoined the restarted master before the run completed"
if ((rejoined < 2)); then
    for w in 2 3; do
        last=$(podman logs "${project}_worker_$w" 2>&1 | grep -v "level=" | tail -1)
        case "$last" in
        *"master shut down; worker exiting"* | *"retrying in"*) ;;
        *) say "worker $w neither rejoined nor kept trying; its last line: $last"; exit 1 ;;
        esac
    done
    say "the other was still retrying when the run completed"
fi
podman logs "$master" >"$work/master.log" 2>&1
grep -q "holds a run; resuming it" "$work/master.log" || { say "the restarted master did not resume"; exit 1; }
resumed_at=$(sed -n 's/.*run resumed.*evaluations=\([0-9]*\).*/\1/p' "$work/master.log" | tail -1)
[[ -n $resumed_at ]] || { say "the restarted master's 'run resumed' line is missing"; exit 1; }
((resumed_at < budget)) || { say "the master was restarted after its run was complete ($resumed_at evaluations)"; exit 1; }
say "the restarted master resumed at $resumed_at of $budget evaluations"
say "the run is complete: $(committed) evaluations"

# The deterministic columns (all but worker, seconds and reason).
if ! diff <(cut -d, -f1-16 "$work/reference/evaluations.csv") <(cut -d, -f1-16 "$run/evaluations.csv") >"$work/diff"; then
    say "the containerised run differs from the run without containers:"
    head -5 "$work/diff"
    exit 1
fi
rows=$(($(wc -l <"$run/evaluations.csv") - 1))
say "its $rows evaluations are identical to the run without containers"

down
left=$(podman ps -aq --filter "label=io.podman.compose.project=$project" | wc -l)
networks=$(podman network ls -q --filter "name=${project}_" | wc -l)
# Every volume the cluster made (the named one, the workers' anonymous ones) is gone.
volumes=$(comm -13 <(echo "$volumes_before_up") <(podman volume ls -q | sort) | grep -c . || true)
((left == 0 && volumes == 0 && networks == 0)) ||
    { say "left behind: $left containers, $volumes volumes, $networks networks"; exit 1; }
say "passed in $(($(date +%s) - started)) s: down with its volume and network"
