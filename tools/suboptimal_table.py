#!/usr/bin/env python3
"""The suboptimal-demonstration evaluations of `icrl-run eval --demo-noise
... --json` reports (or sweep point summaries holding `suboptimal_demos`) as
a markdown table, for the docs' generated tables.

    python3 tools/suboptimal_table.py FILE...

One row per file and noise level: the report (file name without .json),
the deviation of the noise on the demonstrations' executed actions, the
demonstrations' own distance, the model's trial after them, their paired
difference, the trial with every reward replaced by the demonstrations'
mean, and the ratio of that to the trial (how much farther the model writes
without the rewards), all with 95% intervals over tasks.
"""
import argparse
import json
import os


def fmt(stat):
    return f"{stat['mean']:.4f} ± {stat['half_width']:.4f}"


def levels(report):
    """(split label, suboptimal_demos) pairs of a report or a point summary."""
    if "suboptimal_demos" in report:
        return [("", report["suboptimal_demos"])]
    return [(f" ({e['split']})", e["suboptimal_demos"]) for e in report.get("evals", [])
            if e.get("suboptimal_demos")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    args = ap.parse_args()
    print("| report | demo noise | demonstration | trial | trial - demonstration | trial, rewards replaced by their mean | replaced / trial |")
    print("|---|---|---|---|---|---|---|")
    for path in args.files:
        report = json.load(open(path))
        name = os.path.basename(path)[: -len(".json")]
        for label, rows in levels(report):
            for s in rows:
                ratio = s["trial_rewards_replaced"]["mean"] / s["trial"]["mean"]
                print(f"| {name}{label} | {s['demo_noise']:g} | {fmt(s['demonstration'])} | {fmt(s['trial'])} "
                      f"| {fmt(s['trial_less_demonstration'])} | {fmt(s['trial_rewards_replaced'])} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
