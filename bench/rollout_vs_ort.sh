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
# The runtime itself runs tract's AVX2 + FMA kernels by default
# (icrl_runtime::tract_kernels); ISA=host gives tract its own choice
# (ICRL_TRACT_KERNELS=host: AVX-512 where the CPU has it).
if [ "${ISA:-}" = avx2 ]; then
  export TRACT_CPU_ISA=-avx512f,-avx512vnni,-avx512fp16
elif [ "${ISA:-}" = host ]; then
  export ICRL_TRACT_KERNELS=host
elif [ -n "${ISA:-}" ]; then
  echo "ISA=$ISA: only ISA=avx2, ISA=host (or unset, the runtime's default) are known"; exit 1
fi
PY=${PY:-/tmp/ortenv/bin/python}
cargo bench --profile dev -q -p icrl-runtime --bench rollout
"$PY" bench/ort_rollout.py models/tiny-synthetic/model.onnx
