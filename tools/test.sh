#!/usr/bin/env bash
# The project's test command (README): the Rust workspace's tests, then the
# Python package's tests in a fresh virtual environment (python/tests/run.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
bash python/tests/run.sh
