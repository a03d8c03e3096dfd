#!/usr/bin/env bash
# MAML against ICRL at three training seeds (docs/RESULTS.md section 5): for
# each source and seed, picks the MAML run's checkpoint with the best
# closed-loop distance on *training* tasks (50 tasks, 16 steps on 16
# demonstrated episodes, as for the shipped MAML model), then compares it
# with the ICRL model of the same seed on 100 held-out tasks of seed 1
# (`icrl-run compare`). Writes docs/results/maml-seeds/<source>-seed<N>.json
# and, beside it, <source>-seed<N>.selection.json (every checkpoint's
# training-task figure and the one chosen). Expects the runs of the commands in RESULTS section 5.
# With `demos` as a third argument the ICRL side is the four-episode model
# of `sweeps/icrl-demos.toml` (scored after 0-3 demonstrations) and the
# report is <source>-seed<N>-demos.json; the MAML checkpoint is the one the
# selection file already names (the same rule), chosen anew if it is absent.
# Also writes <source>-seed<N>.training.json: the MAML run's evaluation
# records (held-out one-shot distance against elapsed training time), for
# the comparison at equal wall time (tools/maml_plot.py).
# Usage: bash tools/maml_seeds.sh SOURCE SEED [demos]
set -euo pipefail
cd "$(dirname "$0")/.."
src="$1" seed="$2" icrl_side="${3:-}"
run="icrl-run"
command -v icrl-run >/dev/null || run="target/debug/icrl-run"
maml_run="runs/maml-noise-$src-seed$seed"
case "$src" in
  synthetic) icrl="runs/sweeps/peer-candle-synthetic/seed=$seed/checkpoints/step_002000/model.onnx" ;;
  omniglot) icrl="runs/sweeps/icrl-omniglot-seeds/seed=$seed/checkpoints/step_002000/model.onnx" ;;
  *) echo "source must be synthetic or omniglot" >&2; exit 2 ;;
esac
report="$src-seed$seed"
case "$icrl_side" in
  "") ;;
  demos)
    icrl="runs/sweeps/icrl-demos/data.corpus.source=$src,seed=$seed/checkpoints/step_002000/model.onnx"
    report="$src-seed$seed-demos" ;;
  *) echo "the third argument is 'demos' or nothing" >&2; exit 2 ;;
esac
[ -f "$icrl" ] || { echo "no ICRL model at $icrl: run its sweep first" >&2; exit 2; }
out=docs/results/maml-seeds
mkdir -p "$out"
selection="$out/$src-seed$seed.selection.json"
python3 - "$maml_run/metrics.jsonl" "$out/$src-seed$seed.training.json" <<'PY'
import json, os, sys
keep = ("step", "elapsed_s", "test_one_shot", "test_one_shot_ci", "test_zero_shot", "train_one_shot")
recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
rec = {"run": os.path.dirname(sys.argv[1]), "records": [{k: r[k] for k in keep} for r in recs]}
open(sys.argv[2] + ".tmp", "w").write(json.dumps(rec, indent=1) + "\n")
os.replace(sys.argv[2] + ".tmp", sys.argv[2])
PY
best="" best_d="" figures=""
if [ -f "$selection" ] && [ -n "$icrl_side" ]; then
  best="$maml_run/checkpoints/$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["chosen"])' "$selection")"
fi
# Chosen anew unless a demos run reuses the recorded choice.
[ -n "$best" ] || for ck in "$maml_run"/checkpoints/step_*; do
  d=$("$run" maml --model "$ck/model.onnx" --split train --tasks 50 --steps 16 --episodes 16 --seed 1 --json 2>/dev/null |
      python3 -c 'import json,sys; print(json.load(sys.stdin)["by_steps"][-1]["distance"]["mean"])')
  echo "$src seed $seed $(basename "$ck"): training-task distance after 16 steps $d" >&2
  figures="$figures $(basename "$ck")=$d"
  if [ -z "$best" ] || python3 -c "import sys; sys.exit(0 if $d < $best_d else 1)"; then best="$ck" best_d="$d"; fi
done
[ -n "$figures" ] && python3 - "$selection" "$(basename "$best")" $figures <<'PY'
import json, os, sys
path, chosen, figures = sys.argv[1], sys.argv[2], sys.argv[3:]
rec = {"rule": "least training-task distance after 16 steps on 16 episodes (50 tasks, seed 1)",
       "checkpoints": {f.split("=")[0]: float(f.split("=")[1]) for f in figures}, "chosen": chosen}
open(path + ".tmp", "w").write(json.dumps(rec, indent=1) + "\n")
os.replace(path + ".tmp", path)
PY
"$run" compare --icrl "$icrl" --maml "$best/model.onnx" --split test --tasks 100 --seed 1 --steps 16 --max-episodes 256 --json > "$out/$report.json.tmp"
mv "$out/$report.json.tmp" "$out/$report.json"
echo "wrote $out/$report.json ($(basename "$best"))" >&2
