#!/usr/bin/env bash
# Installs what the test suite needs beyond the Rust toolchain, on a fresh
# Debian machine: Python packages (ROBOTIS's DynamixelSDK, MuJoCo), and
# for the deployment checks SLURM with munge
# (a real one-node cluster runs the job script), systemd-analyze and
# docker-compose (to validate the unit and compose files offline).
# Idempotent; safe to run again.
set -euo pipefail

# ROBOTIS's DynamixelSDK (the virtual bus is checked against it) and
# MuJoCo (exported URDF is loaded and stepped in it).
if ! python3 -c "import dynamixel_sdk, mujoco" 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        dynamixel-sdk==4.1.0 mujoco==4.0.1
fi

missing=()
command -v slurmctld >/dev/null || missing+=(slurm-wlm)
command -v munged >/dev/null || missing+=(munge)
command -v docker-compose >/dev/null || missing+=(docker-compose)
command -v systemd-analyze >/dev/null || missing+=(systemd)
if [[ ${#missing[@]} -gt 0 ]]; then
    sudo=""
    [[ $(id -u) -eq 0 ]] || sudo=sudo
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get install -y -q "${missing[@]}" >/dev/null \
        || { $sudo apt-get update -q >/dev/null && $sudo apt-get install -y -q "${missing[@]}" >/dev/null; }
fi
