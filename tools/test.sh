#!/usr/bin/env bash
# The project's test command (README): the Rust workspace's tests (the web
# page's module and the C libraries built first), then the
# Python package's tests in a fresh virtual environment (python/tests/run.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
# The web page's WebAssembly module, for web/tests/browser.rs.
bash web/build.sh
# The C libraries of icrl-ffi (libicrl.a, libicrl.so), which `cargo test`
# does not build, for ffi/tests/c_example.rs; with the test build's features.
cargo build --workspace --lib --bins --tests
cargo test --workspace
# The host-dependent tests again with the instruction sets capped, so that an
# AVX-512 host also holds the AVX2 and AVX paths (tools/isa-caps.sh).
bash tools/isa-caps.sh
bash python/tests/run.sh
