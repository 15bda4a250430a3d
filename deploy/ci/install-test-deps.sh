#!/usr/bin/env bash
# Installs what the test suite needs beyond the Rust toolchain, on a fresh
# Debian machine: ROBOTIS's DynamixelSDK (the virtual bus is checked
# against it). Idempotent; safe to run again.
set -euo pipefail

if ! python3 -c "import dynamixel_sdk" 2>/dev/null; then
    python3 -m pip install --quiet --disable-pip-version-check dynamixel-sdk==4.1.0
fi
