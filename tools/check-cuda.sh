#!/usr/bin/env bash
# Type-checks the trainer with the `cuda` feature on a machine without a GPU
# or a system CUDA toolkit: nvcc and the CUDA headers come from NVIDIA's pip
# wheels in a throwaway virtual environment (about 200 MB), and candle's
# kernels are compiled for CUDA_COMPUTE_CAP (default 90, an H100). It checks
# (no link: there is no libcuda here) the library, its tests and benches in a
# target folder of its own. About 30 minutes on 2 cores, most of it nvcc.
# Usage: bash tools/check-cuda.sh   (CUDA_VENV=/tmp/cuda13 TARGET=/tmp/cuda-target)
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${CUDA_VENV:-/tmp/cuda13}"
if [ ! -x "$venv/bin/pip" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install -q nvidia-cuda-nvcc nvidia-cuda-runtime nvidia-cuda-cccl nvidia-cuda-crt
cuda=$("$venv/bin/python" -c 'import nvidia, os; print(os.path.join(nvidia.__path__[0], "cu13"))')
"$cuda/bin/nvcc" --version | tail -n 2
# cudarc 0.19.10 (candle 0.11's) knows CUDA up to 13.4; the 13.x driver API it
# binds is the same for the newer nvcc.
export CUDARC_CUDA_VERSION="${CUDARC_CUDA_VERSION:-13040}"
export CUDA_HOME="$cuda" CUDA_PATH="$cuda" NVCC="$cuda/bin/nvcc" PATH="$cuda/bin:$PATH"
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
cargo check -p icrl-trainer --features cuda --lib --tests --benches --target-dir "${TARGET:-/tmp/cuda-target}"
echo "the trainer type-checks with --features cuda"
