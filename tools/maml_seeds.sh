#!/usr/bin/env bash
# MAML against ICRL at three training seeds (docs/RESULTS.md section 5): for
# each source and seed, picks the MAML run's checkpoint with the best
# closed-loop distance on *training* tasks (50 tasks, 16 steps on 16
# demonstrated episodes, as for the shipped MAML model), then compares it
# with the ICRL model of the same seed on 100 held-out tasks of seed 1
# (`icrl-run compare`). Writes docs/results/maml-seeds/<source>-seed<N>.json
# and, beside it, <source>-seed<N>.selection.json (every checkpoint's
# training-task figure and the one chosen). Expects the runs of the commands in RESULTS section 5.
# Usage: bash tools/maml_seeds.sh SOURCE SEED
set -euo pipefail
cd "$(dirname "$0")/.."
src="$1" seed="$2"
run="icrl-run"
command -v icrl-run >/dev/null || run="target/debug/icrl-run"
maml_run="runs/maml-noise-$src-seed$seed"
case "$src" in
  synthetic) icrl="runs/sweeps/peer-candle-synthetic/seed=$seed/checkpoints/step_002000/model.onnx" ;;
  omniglot) icrl="runs/sweeps/icrl-omniglot-seeds/seed=$seed/checkpoints/step_002000/model.onnx" ;;
  *) echo "source must be synthetic or omniglot" >&2; exit 2 ;;
esac
out=docs/results/maml-seeds
mkdir -p "$out"
best="" best_d="" figures=""
for ck in "$maml_run"/checkpoints/step_*; do
  d=$("$run" maml --model "$ck/model.onnx" --split train --tasks 50 --steps 16 --episodes 16 --seed 1 --json 2>/dev/null |
      python3 -c 'import json,sys; print(json.load(sys.stdin)["by_steps"][-1]["distance"]["mean"])')
  echo "$src seed $seed $(basename "$ck"): training-task distance after 16 steps $d" >&2
  figures="$figures $(basename "$ck")=$d"
  if [ -z "$best" ] || python3 -c "import sys; sys.exit(0 if $d < $best_d else 1)"; then best="$ck" best_d="$d"; fi
done
python3 - "$out/$src-seed$seed.selection.json" "$(basename "$best")" $figures <<'PY'
import json, os, sys
path, chosen, figures = sys.argv[1], sys.argv[2], sys.argv[3:]
rec = {"rule": "least training-task distance after 16 steps on 16 episodes (50 tasks, seed 1)",
       "checkpoints": {f.split("=")[0]: float(f.split("=")[1]) for f in figures}, "chosen": chosen}
open(path + ".tmp", "w").write(json.dumps(rec, indent=1) + "\n")
os.replace(path + ".tmp", path)
PY
"$run" compare --icrl "$icrl" --maml "$best/model.onnx" --split test --tasks 100 --seed 1 --steps 16 --max-episodes 256 --json > "$out/$src-seed$seed.json.tmp"
mv "$out/$src-seed$seed.json.tmp" "$out/$src-seed$seed.json"
echo "wrote $out/$src-seed$seed.json ($(basename "$best"))" >&2
