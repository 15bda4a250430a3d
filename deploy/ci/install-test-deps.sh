#!/usr/bin/env bash
# Installs what the test suite needs beyond the Rust toolchain, on a fresh
# Debian machine: Python packages (ROBOTIS's DynamixelSDK, MuJoCo), and
# for the deployment checks SLURM with munge
# (a real one-node cluster runs the job script), systemd-analyze and
# docker-compose (to validate the unit and compose files offline),
# podman, runc, podman-compose and debootstrap (the compose cluster is run
# for real), and Chromium (pages are checked in a real browser, headless).
# Idempotent; safe to run again.
set -euo pipefail

sudo=""
[[ $(id -u) -eq 0 ]] || sudo=sudo
export DEBIAN_FRONTEND=noninteractive
apt_install() {
    $sudo apt-get install -y -q "$@" >/dev/null \
        || { $sudo apt-get update -q >/dev/null && $sudo apt-get install -y -q "$@" >/dev/null; }
}

missing=()
command -v python3 >/dev/null || missing+=(python3)
python3 -m pip --version >/dev/null 2>&1 || missing+=(python3-pip)
command -v slurmctld >/dev/null || missing+=(slurm-wlm)
command -v munged >/dev/null || missing+=(munge)
command -v docker-compose >/dev/null || missing+=(docker-compose)
command -v systemd-analyze >/dev/null || missing+=(systemd)
# The animation's page is checked in a real browser, headless.
command -v chromium >/dev/null || missing+=(chromium)
# The namespace tests make their hosts with iproute2's `ip netns` (one of
# them runs a silent name server in python3).
command -v ip >/dev/null || missing+=(iproute2)
# The compose cluster runs in podman (with runc) on a locally made base.
for tool in podman runc podman-compose debootstrap; do
    command -v $tool >/dev/null || missing+=($tool)
done
if [[ ${#missing[@]} -gt 0 ]]; then
    apt_install "${missing[@]}"
fi

# ROBOTIS's DynamixelSDK (the virtual bus is checked against it), MuJoCo
# (exported URDF and MJCF are loaded and stepped in it; it is the
# simulator's reference in worker/tests/simulation/references.rs), SciPy (our rank
# correlation against MuJoCo's is held against scipy.stats'), and pandas
# with matplotlib and zstandard (examples/analyse.py, which a test runs on a
# real run; the run store's batches are zstd, which Python's standard
# library reads only from 3.14).
# Debian's own python3 refuses pip installs outside a venv (PEP 668); the tests run
# `python3`, so on such a system the packages go in with
# --break-system-packages. The check asks for the versions and numpy, not
# just the import: a half-removed package leaves a directory that still
# imports.
if ! python3 -c "import dynamixel_sdk, numpy, mujoco, scipy.stats, pandas, matplotlib, zstandard; assert mujoco.__version__ == '4.0.1' and scipy.__version__ == '1.17.1' and pandas.__version__ == '3.1.2' and matplotlib.__version__ == '3.11.2' and zstandard.__version__ == '0.26.0'" 2>/dev/null; then
    pip=(python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore --no-warn-script-location)
    packages=(dynamixel-sdk==4.1.0 mujoco==4.0.1 scipy==1.17.1 pandas==3.1.2 matplotlib==3.11.2 zstandard==0.26.0)
    "${pip[@]}" "${packages[@]}" 2>/dev/null \
        || "${pip[@]}" --break-system-packages "${packages[@]}"
fi
