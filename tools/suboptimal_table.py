#!/usr/bin/env python3
"""The suboptimal-demonstration evaluations of `icrl-run eval --demo-noise
... --json` reports (or sweep point summaries holding `suboptimal_demos`) as
a markdown table, for the docs' generated tables.

    python3 tools/suboptimal_table.py [--split test] [--across] FILE...

One row per file and noise level: the report (file name without .json),
the deviation of the noise on the demonstrations' executed actions, the
demonstrations' own distance, the model's trial after them, their paired
difference, the trial with every reward replaced by the demonstrations'
mean, and the ratio of that to the trial (how much farther the model writes
without the rewards), all with 95% intervals over tasks. Where the reports
hold the floors' trials after the same demonstrations (`reward-image`,
`reward-continuity`: told what the model is told), a second table gives
them per report and noise level; they do not depend on the model, so a
report whose floors repeat an earlier one's (the same tasks: a sweep's
seeds) adds no row. Point summaries
hold a split each (`--split` keeps one); `--across` adds, per noise level,
the mean over the files with a Student-t interval across them (seeds).
"""
import argparse
import json
import os
import statistics

from table_stats import t975


def fmt(stat):
    return f"{stat['mean']:.4f} ± {stat['half_width']:.4f}"


def levels(report, split):
    """(split label, suboptimal_demos) pairs of a report or a point summary."""
    if "suboptimal_demos" in report:
        return [("", report["suboptimal_demos"])]
    return [(f" ({e['split']})", e["suboptimal_demos"]) for e in report.get("evals", [])
            if e.get("suboptimal_demos") and split in (None, e["split"])]


def across(values, digits=4):
    m = statistics.mean(values)
    h = t975(len(values) - 1) * statistics.stdev(values) / len(values) ** 0.5 if len(values) > 1 else float("nan")
    return f"{m:.{digits}f} ± {h:.{digits}f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--split")
    ap.add_argument("--across", action="store_true")
    ap.add_argument("files", nargs="+")
    args = ap.parse_args()
    by_level, floors = {}, []
    print("| report | demo noise | demonstration | trial | trial - demonstration | trial, rewards replaced by their mean | replaced / trial |")
    print("|---|---|---|---|---|---|---|")
    for path in args.files:
        report = json.load(open(path))
        name = os.path.basename(path)[: -len(".json")]
        for label, rows in levels(report, args.split):
            for s in rows:
                ratio = s["trial_rewards_replaced"]["mean"] / s["trial"]["mean"]
                by_level.setdefault(s["demo_noise"], []).append((s, ratio))
                if s.get("floors"):
                    row = (name + label, s["demo_noise"], s["demonstration"], s["floors"])
                    if not any(r[1:] == row[1:] for r in floors):
                        floors.append(row)
                print(f"| {name}{label} | {s['demo_noise']:g} | {fmt(s['demonstration'])} | {fmt(s['trial'])} "
                      f"| {fmt(s['trial_less_demonstration'])} | {fmt(s['trial_rewards_replaced'])} | {ratio:.2f}x |")
    if args.across:
        for level, rows in sorted(by_level.items()):
            col = lambda key: across([s[key]["mean"] for s, _ in rows])
            ratios = across([r for _, r in rows], 2)
            print(f"| across {len(rows)} | {level:g} | {col('demonstration')} | {col('trial')} "
                  f"| {col('trial_less_demonstration')} | {col('trial_rewards_replaced')} | ({ratios})x |")
    names = [n for _, _, _, fs in floors for n, _ in fs]
    names = list(dict.fromkeys(names))
    if names:
        print()
        print("| floors of | demo noise | demonstration | " + " | ".join(f"`{n}` trial" for n in names) + " |")
        print("|---|---|---|" + "---|" * len(names))
        for source, level, demo, fs in floors:
            got = dict(fs)
            cells = " | ".join(fmt(got[n]) if n in got else "" for n in names)
            print(f"| {source} | {level:g} | {fmt(demo)} | {cells} |")


if __name__ == "__main__":
    main()
