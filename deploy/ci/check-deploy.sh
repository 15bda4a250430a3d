#!/bin/bash
# Validates the deployment files offline:
#   - systemd units with `systemd-analyze verify` (any message fails) and
#     `systemd-analyze --offline=yes security` (overall exposure must be
#     rated OK, i.e. below 2.0); the binaries must be at the units' paths,
#     so they are installed to /usr/local/bin for the check (and removed
#     again if they were not there before);
#   - the compose file with `docker-compose config` (parses and validates
#     without an engine; the image itself is not built here).
#
#   deploy/ci/check-deploy.sh     (needs root, systemd, docker-compose, built binaries)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${PULVINUS_BIN:-$root/target/debug}
work=$(mktemp -d /tmp/pulvinus-deploy.XXXXXX)
installed=()
cleanup() {
    for f in "${installed[@]}"; do rm -f "$f"; done
    rm -rf "$work"
}
trap cleanup EXIT

for b in master worker; do
    if [[ ! -e /usr/local/bin/$b ]]; then
        install -m 0755 "$bin/$b" "/usr/local/bin/$b"
        installed+=("/usr/local/bin/$b")
    fi
done

units=("$root/deploy/systemd/pulvinus-master.service")
# A template is verified as an instance of it.
cp "$root/deploy/systemd/pulvinus-worker@.service" "$work/pulvinus-worker@0.service"
units+=("$work/pulvinus-worker@0.service")
for unit in "${units[@]}"; do
    messages=$(cd "$work" && systemd-analyze verify "$unit" 2>&1) || true
    if [[ -n "$messages" ]]; then
        echo "check-deploy: systemd-analyze verify $(basename "$unit"):" >&2
        echo "$messages" >&2
        exit 1
    fi
    verdict=$(cd "$work" && systemd-analyze --offline=yes security "$unit" 2>&1 | grep 'Overall exposure level')
    echo "check-deploy: $(basename "$unit") verified; ${verdict#→ }"
    level=$(echo "$verdict" | sed -E 's/.*: ([0-9.]+) .*/\1/')
    awk -v l="$level" 'BEGIN { exit !(l < 2.0) }' || {
        echo "check-deploy: $(basename "$unit") exposure $level is not below 2.0" >&2
        exit 1
    }
done

compose=$root/deploy/docker/compose.yaml
if ! PULVINUS_TOKEN=check docker-compose -f "$compose" config --quiet; then
    echo "check-deploy: $compose does not validate" >&2
    exit 1
fi
services=$(PULVINUS_TOKEN=check docker-compose -f "$compose" config --services | sort | tr '\n' ' ')
[[ "$services" == "master worker " ]] || { echo "check-deploy: compose services are '$services'" >&2; exit 1; }
echo "check-deploy: compose.yaml validates (services: $services); the image is not built here (no container engine)"
