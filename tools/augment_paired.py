#!/usr/bin/env python3
"""The augmentation ablation as paired differences: for each removal, its
held-out one-shot distance minus the full recipe's (`base`) of the same
seed and N, then the mean across seeds with its Student-t interval. A
removal costs only where that interval excludes 0.

    python3 tools/augment_paired.py docs/results/augment-synthetic all

Reads the sweep's committed points (`points/*.json`, ids `NAME,data.n=N,seed=S`).
"""
import glob
import json
import os
import statistics
import sys

from table_stats import t975


def main():
    folder, n = sys.argv[1], sys.argv[2]
    one_shot = {}
    for path in glob.glob(os.path.join(folder, "points", "*.json")):
        p = json.load(open(path))
        if p.get("status") != "done":
            continue
        coords = dict(p["coords"])
        if str(coords.get("data.n")) != n:
            continue
        test = next(e for e in p["evals"] if e["split"] == "test")
        one_shot[(coords["point"], int(coords["seed"]))] = test["one_shot"]["mean"]
    seeds = sorted({s for (name, s) in one_shot if name == "base"})
    names = [name for name in dict.fromkeys(sorted({k[0] for k in one_shot})) if name != "base"]
    print(f"| removal (N = {n}) | " + " | ".join(f"seed {s}" for s in seeds) + " | across seeds | costs |")
    print("|---" * (len(seeds) + 3) + "|")
    for name in names:
        diffs = [one_shot[(name, s)] - one_shot[("base", s)] if (name, s) in one_shot else None for s in seeds]
        have = [d for d in diffs if d is not None]
        cells = [f"{d:+.4f}" if d is not None else "-" for d in diffs]
        if len(have) >= 2:
            m, h = statistics.mean(have), t975(len(have) - 1) * statistics.stdev(have) / len(have) ** 0.5
            across = f"{m:+.4f} ± {h:.4f} ({len(have)} seeds)"
            verdict = "yes" if m - h > 0 else ("gains" if m + h < 0 else "not distinguished")
        else:
            across, verdict = "-", "-"
        print(f"| {name} | " + " | ".join(cells) + f" | {across} | {verdict} |")


if __name__ == "__main__":
    main()
