#!/usr/bin/env python3
"""RL from scratch beside the references on the same held-out tasks: the
policies of a report written by examples/sb3/ppo.py (`summary.json`), their
zero-shot and one-shot distances (a policy that ignores demonstrations has
the two alike), with the run's budget and wall time.

    python3 tools/rl_table.py docs/results/sb3-ppo/summary.json
"""
import json
import sys


def cell(x):
    return "-" if x is None else f"{x['mean']:.4f} ± {x['half_width']:.4f}"


def main():
    s = json.load(open(sys.argv[1]))
    r = s["report"]
    last = s["curve"][-1]
    print(f"| policy ({r['tasks']} held-out tasks, seed {r['seed']}) | zero-shot | one-shot | trained |")
    print("|---|---|---|---|")
    for row in r["rows"]:
        trained = ""
        if row["policy"] == r["rows"][0]["policy"]:
            trained = (f"{last['steps']:,} environment steps, {s['envs']} environments, seed {s['seed']}, "
                       f"{s['train_s']:.0f} s (SB3 {s['sb3']})")
        print(f"| {row['policy']} | {cell(row['zero_shot'])} | {cell(row['one_shot'])} | {trained} |")


if __name__ == "__main__":
    main()
