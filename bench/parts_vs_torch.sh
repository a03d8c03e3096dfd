#!/usr/bin/env bash
# The training step's four passes (encoder and decoder, forward and backward)
# in candle (trainer/examples/step_parts.rs) and PyTorch (bench/torch_step.py
# --parts), at the host's best ISA and capped at AVX2 on both sides, in one run.
# Usage: bash bench/parts_vs_torch.sh [preset] (default small; ROUNDS=n, default 2;
# TORCH_PYTHON=/path/to/python as for step_vs_torch.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
preset="${1:-small}"
py="${TORCH_PYTHON:-/tmp/torchenv/bin/python}"
"$py" -c "import torch" 2>/dev/null || { echo "no PyTorch at $py (set TORCH_PYTHON)"; exit 1; }
echo "CPU: $(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -n 1)"
cargo build --profile dev -q -p icrl-trainer --example step_parts --bin icrl-train
cfg=$(mktemp)
trap 'rm -f "$cfg"' EXIT
./target/debug/icrl-train --config "trainer/configs/$preset.toml" --print-config > "$cfg"
avx2=(ICRL_MAX_ISA=avx2 ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2)
for r in $(seq "${ROUNDS:-2}"); do
  echo "== round $r"
  env "${avx2[@]}" ./target/debug/examples/step_parts "$preset" both 7 | sed 's/^/AVX2 cap, candle: /'
  env "${avx2[@]}" "$py" bench/torch_step.py --config "$cfg" --parts --threads 2 | sed 's/^/AVX2 cap, torch: /'
  ./target/debug/examples/step_parts "$preset" both 7 | sed 's/^/best ISA, candle: /'
  "$py" bench/torch_step.py --config "$cfg" --parts --threads 2 | sed 's/^/best ISA, torch: /'
done
