#!/usr/bin/env bash
# The Python package's tests, run by tools/test.sh (the README's test command):
# builds the native module with the workspace's cargo build (with the test
# targets selected, so that features resolve as for `cargo test --workspace`
# and nothing it compiled is compiled again), stages the package (python/icrl plus the
# module as icrl/_icrl.abi3.so, the layout maturin's wheel has), makes a fresh
# virtual environment with numpy, gymnasium and pytest from the package index,
# and runs pytest there. The tests compare against the CLIs in the same target
# folder (ICRL_BIN_DIR).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
python="${PYTHON:-python3}"
if ! "$python" -c "import venv, ensurepip" >/dev/null 2>&1; then
  echo "python/tests/run.sh: $python has no venv/ensurepip: installing python3-venv"
  (apt-get update && apt-get install -y python3-venv) || sudo sh -c "apt-get update && apt-get install -y python3-venv"
fi
cargo build --workspace --lib --bins --tests
target="$(cargo metadata --format-version 1 --no-deps | "$python" -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/stage"
cp -r python/icrl "$work/stage/icrl"
cp "$target/debug/lib_icrl.so" "$work/stage/icrl/_icrl.abi3.so"
"$python" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet --disable-pip-version-check numpy gymnasium pytest
site="$("$work/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$work/stage" > "$site/icrl-dev.pth"
ICRL_BIN_DIR="$target/debug" "$work/venv/bin/python" -m pytest -q -p no:cacheprovider python/tests "$@"
