#!/usr/bin/env bash
# Time Revolve2 1.2.4 (Python, MuJoCo) live on this machine.
#
# Why: our speed bench reports pulvinus' time per evaluation divided by
# Revolve2's time per evaluation of a comparable robot (15 modules, 8 hinges,
# one 5 s episode). That ratio only means something if both figures come from
# the same machine in the same run, so the bench calls this script instead of
# using a constant measured somewhere else.
#
# What it does:
#   1. makes sure a Python venv holding exactly the pinned Revolve2 1.2.4
#      packages exists (created and filled from PyPI with pip if missing or
#      incomplete);
#   2. runs time_revolve2.py (next to this script) in that venv, passing all
#      arguments through (e.g. --reps 5).
#
# Output: install/progress messages go to stderr; stdout carries only the
# key=value lines of time_revolve2.py, ending with
#   revolve2_seconds_per_episode_median=<seconds>
#
# Environment:
#   REVOLVE2_VENV    venv location (default: <repo>/target/revolve2-venv)
#   REVOLVE2_PYTHON  interpreter used to create the venv (default: python3,
#                    must be 3.10+; Revolve2 1.2.4 requires it)
set -euo pipefail

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# This script lives in <repo>/worker/benches/revolve2/.
REPO="$(cd "$SCRIPT_DIR/../../.." && pwd)"
VENV="${REVOLVE2_VENV:-$REPO/target/revolve2-venv}"
PYTHON="${REVOLVE2_PYTHON:-python3}"

REVOLVE2_VERSION="1.2.4"
# Real PyPI distribution names (the MuJoCo one is revolve2-mujoco-simulator;
# there is no revolve2-simulators-mujoco-simulator on PyPI).
PACKAGES=(
    revolve2-modular-robot
    revolve2-modular-robot-simulation
    revolve2-mujoco-simulator
    revolve2-standards
    revolve2-experimentation
)

# True when the venv exists and has every package at the pinned version.
venv_ready() {
    [[ -x "$VENV/bin/python" ]] || return 1
    "$VENV/bin/python" - "$REVOLVE2_VERSION" "${PACKAGES[@]}" <<'PY' >/dev/null 2>&1
import sys
from importlib.metadata import version
want, names = sys.argv[1], sys.argv[2:]
sys.exit(0 if all(version(n) == want for n in names) else 1)
PY
}

if ! venv_ready; then
    if [[ ! -x "$VENV/bin/python" ]]; then
        echo "time_revolve2.sh: creating venv at $VENV" >&2
        "$PYTHON" -m venv "$VENV"
    fi
    echo "time_revolve2.sh: installing Revolve2 $REVOLVE2_VERSION into $VENV" >&2
    specs=()
    for p in "${PACKAGES[@]}"; do specs+=("$p==$REVOLVE2_VERSION"); done
    start=$SECONDS
    "$VENV/bin/python" -m pip install --quiet "${specs[@]}" >&2
    echo "time_revolve2.sh: install took $((SECONDS - start)) s" >&2
    venv_ready || { echo "time_revolve2.sh: packages still missing after install" >&2; exit 1; }
fi

exec "$VENV/bin/python" "$SCRIPT_DIR/time_revolve2.py" "$@"
