#!/usr/bin/env bash
# The training step in candle (composite ops and fused ops) against the same
# model and batch in PyTorch (bench/torch_step.py), preset by preset, in one
# run; prints a table with the ratios. PyTorch comes from a throwaway venv:
#   python3 -m venv /tmp/torchenv && /tmp/torchenv/bin/pip install torch
# Usage: bash bench/step_vs_torch.sh [tiny small]   (TORCH_PYTHON=/path/to/python)
set -euo pipefail
cd "$(dirname "$0")/.."
py="${TORCH_PYTHON:-/tmp/torchenv/bin/python}"
presets=("${@:-tiny}")
[ $# -eq 0 ] && presets=(tiny small)
"$py" -c "import torch" 2>/dev/null || { echo "no PyTorch at $py (set TORCH_PYTHON)"; exit 1; }
cargo build --profile dev -q -p icrl-trainer --bin icrl-train
cargo bench --profile dev -q -p icrl-trainer --bench train_step --no-run
out=$(mktemp -d)
for p in "${presets[@]}"; do
  ./target/debug/icrl-train --config "trainer/configs/$p.toml" --print-config > "$out/$p.toml"
  cargo bench --profile dev -q -p icrl-trainer --bench train_step -- "$p" | tee -a "$out/log"
  "$py" bench/torch_step.py --config "$out/$p.toml" --threads 2 2>/dev/null | tee -a "$out/log"
done
echo
echo "| preset | PyTorch (best of manual / SDPA attention) | candle composite | candle fused | fused / PyTorch | FLOP floor | fused / floor |"
echo "|---|---|---|---|---|---|---|"
for p in "${presets[@]}"; do
  awk -v p="$p" '$1 == "RESULT" && $2 == p { v[$3] = $4 }
    END {
      t = v["torch-manual"]; if (v["torch-sdpa"] < t) t = v["torch-sdpa"]
      printf "| %s | %.0f ms | %.0f ms | %.0f ms | %.2fx | %.0f ms | %.2fx |\n", p, t, v["candle-composite"], v["candle-fused"], v["candle-fused"] / t, v["floor"], v["candle-fused"] / v["floor"]
    }' "$out/log"
done
rm -rf "$out"
