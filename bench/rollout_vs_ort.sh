#!/usr/bin/env bash
# Runs the tract rollout bench and the onnxruntime peer back to back on the same
# model, so their medians can be compared (the machine is shared and noisy).
# Needs a venv with onnxruntime: python3 -m venv /tmp/ortenv && /tmp/ortenv/bin/pip install onnxruntime numpy
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-/tmp/ortenv/bin/python}
cargo bench --profile dev -q -p icrl-runtime --bench rollout
"$PY" bench/ort_rollout.py models/tiny-synthetic/model.onnx
