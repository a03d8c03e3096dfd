#!/usr/bin/env bash
# Runs the tract rollout bench and the onnxruntime peer back to back on the same
# model, so their medians can be compared (the machine is shared and noisy).
# Needs a venv with onnxruntime: python3 -m venv /tmp/ortenv && /tmp/ortenv/bin/pip install onnxruntime numpy
# ISA=avx2 caps tract at AVX2 + FMA (TRACT_CPU_ISA without every AVX-512
# feature tract knows: avx512f, avx512vnni, avx512fp16) to emulate an
# AVX2-only host; onnxruntime's pip build has no such switch (MLAS picks its
# kernels from CPUID), so it keeps the host's best: a comparison against an
# uncapped peer.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${ISA:-}" = avx2 ]; then
  export TRACT_CPU_ISA=-avx512f,-avx512vnni,-avx512fp16
elif [ -n "${ISA:-}" ]; then
  echo "ISA=$ISA: only ISA=avx2 (or unset, the host's best) is known"; exit 1
fi
PY=${PY:-/tmp/ortenv/bin/python}
cargo bench --profile dev -q -p icrl-runtime --bench rollout
"$PY" bench/ort_rollout.py models/tiny-synthetic/model.onnx
