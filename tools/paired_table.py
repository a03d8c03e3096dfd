#!/usr/bin/env python3
"""Variants against a baseline, paired by seed, as one markdown table: for
each variant its held-out one-shot distance per seed, its difference from
the baseline's run of the same seed, and the mean difference across seeds
with its Student-t interval; a variant differs only where that interval
excludes 0. Reads committed sweep point summaries (`points/*.json`).

    python3 tools/paired_table.py BASE=S0.json,S1.json,S2.json NAME=S0.json,S1.json,S2.json [NAME=...]

The files of each group are in seed order; the baseline is the first group.
"""
import json
import statistics
import sys

from table_stats import half_width


def one_shot(path):
    point = json.load(open(path))
    if point.get("status") != "done":
        sys.exit(f"{path}: the point is not done")
    test = next(e for e in point["evals"] if e["split"] == "test")
    return test["one_shot"]["mean"]


def main():
    groups = [a.split("=", 1) for a in sys.argv[1:]]
    if len(groups) < 2 or any(len(g) != 2 for g in groups):
        sys.exit(__doc__)
    (base_name, base_files), variants = groups[0], groups[1:]
    base = [one_shot(f) for f in base_files.split(",")]
    head = f"| variant | one-shot per seed | minus `{base_name}` per seed | across seeds | differs |"
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    print(f"| {base_name} | " + ", ".join(f"{v:.4f}" for v in base) + " | | | |")
    for name, files in variants:
        values = [one_shot(f) for f in files.split(",")]
        if len(values) != len(base):
            sys.exit(f"{name}: {len(values)} seeds against the baseline's {len(base)}")
        diffs = [v - b for v, b in zip(values, base)]
        mean = statistics.mean(diffs)
        hw = half_width(diffs) if len(diffs) > 1 else float("inf")
        verdict = ("farther" if mean > 0 else "nearer") if abs(mean) > hw else "not distinguished"
        print(f"| {name} | " + ", ".join(f"{v:.4f}" for v in values) + " | "
              + ", ".join(f"{d:+.4f}" for d in diffs) + f" | {mean:+.4f} ± {hw:.4f} ({len(diffs)} seeds) | {verdict} |")


if __name__ == "__main__":
    main()
