#!/usr/bin/env bash
# The test command: sets up what the tests need (idempotent), builds the test profile
# once, and runs every test of the workspace, the Python conformance peers included.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/setup.sh
export HEADSTART_PYTHON="$PWD/.venv/bin/python"

cargo fmt --all -- --check
cargo build --workspace --all-targets --locked
cargo nextest run --workspace --all-targets --locked --no-fail-fast
