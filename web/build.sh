#!/usr/bin/env bash
# Builds the web page's WebAssembly module: web/pkg/icrl_web.wasm, beside
# web/index.html and web/icrl.js (serve the folder web/ as static files; see
# web/README.md). Needs the wasm32 target (`rustup target add
# wasm32-unknown-unknown`); downloads nothing else.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown \
  || rustup target add wasm32-unknown-unknown
# tract's rand draws entropy through getrandom: the module's own backend
# (web/src/wasm_api.rs) asks the page's crypto.getRandomValues. simd128
# gives tract its wasm SIMD kernels (every current browser has it).
RUSTFLAGS='--cfg getrandom_backend="custom" -C target-feature=+simd128' \
  cargo build -p icrl-web --lib --target wasm32-unknown-unknown --profile wasm
mkdir -p web/pkg
target="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
cp "$target/wasm32-unknown-unknown/wasm/icrl_web.wasm" web/pkg/icrl_web.wasm.tmp
mv web/pkg/icrl_web.wasm.tmp web/pkg/icrl_web.wasm
ls -l web/pkg/icrl_web.wasm
