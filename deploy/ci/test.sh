#!/usr/bin/env bash
# The whole test suite, as the README gives it and CI runs it: installs the
# prerequisites, runs `cargo test --workspace` (unit, property, golden and
# cross-process tests, and the ROBOTIS SDK check of the virtual bus), then
# the deployment tests: the SLURM job script on a real local SLURM, the
# systemd and compose files validated offline, and the compose cluster run
# for real in podman. Extra arguments go to cargo
# test (e.g. --locked).
set -euo pipefail
cd "$(dirname "$0")/../.."

deploy/ci/install-test-deps.sh
cargo test --workspace "$@"
# The tests that need root: a cluster of hosts in network namespaces.
# `--workspace --tests`: the same features as above, so nothing is rebuilt.
cargo test --workspace --tests "$@" -- --ignored hosts::
# The tests built the binaries (test profile, target/debug).
PULVINUS_BIN=$PWD/target/debug deploy/slurm/test-local-slurm.sh
PULVINUS_BIN=$PWD/target/debug deploy/ci/check-deploy.sh
PULVINUS_BIN=$PWD/target/debug deploy/ci/test-compose.sh
