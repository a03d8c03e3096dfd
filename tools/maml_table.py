#!/usr/bin/env python3
"""`icrl-run compare --json` reports (MAML against ICRL, the paper's Fig. 8)
as one markdown table, for the docs' generated tables.

    python3 tools/maml_table.py docs/results/maml/synthetic-before-noise.json [MORE.json]
    python3 tools/maml_table.py --across synthetic=S0.json,S1.json,S2.json [omniglot=...]
    python3 tools/maml_table.py --wall-time docs/results [--seeds 0,1,2]

One row per number of demonstrated episodes; for each report (named by its
file, without .json) three columns: ICRL (0 to K - 1 episodes, what its context holds), MAML after the
report's gradient steps, and MAML in one pass over the episodes, each the
held-out trial distance with its 95% interval over tasks. The references on
the same trials last. With `--across`, each named group of reports (one per
training seed, the same tasks) gives the three columns as the mean across
its seeds with a Student-t interval. With `--wall-time`, the comparison at
equal training time, per source and seed: the ICRL run's wall time and its
final held-out one-shot distance (the tiny preset's two-episode runs, their
sweep's point summaries), MAML's last evaluation record at or before that
time (none when its first came later) and its final record
(`maml-seeds/<source>-seed<N>.training.json`), both from the runs' own
training records (held-out one-shot after one demonstration; MAML after its
evaluation's inner steps).
"""
import json
import os
import statistics
import sys

from table_stats import interval


def across(groups):
    cols, head = [], ["demonstrated episodes"]
    for name, paths in groups:
        rs = [json.load(open(p)) for p in paths]
        steps = rs[0]["adapt"]["steps"]
        for k in ("icrl", "maml", "maml_one_pass"):
            per = [{e["x"]: e["distance"]["mean"] for e in r[k]} for r in rs]
            xs = set.intersection(*(set(c) for c in per))
            cols.append({x: [c[x] for c in per] for x in xs})
        head += [f"{name} ({len(rs)} seeds): ICRL", f"MAML, {steps} steps", "MAML, one pass"]
    print("| " + " | ".join(head) + " |")
    print("|---" * len(head) + "|")
    for x in sorted(set().union(*cols)):
        cells = [interval(c[x], 3) if x in c else "" for c in cols]
        print(f"| {x} | " + " | ".join(cells) + " |")


# The ICRL sweeps whose point summaries hold each source's two-episode runs.
ICRL_RUNS = {"synthetic": "peer-candle-synthetic", "omniglot": "icrl-omniglot-seeds"}


def wall_time(results, seeds):
    head = ("| source | seed | ICRL: wall time | ICRL: one-shot | MAML at that time: step, wall time | its one-shot "
            "| MAML at its end: step, wall time | its one-shot |")
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    for source, sweep in ICRL_RUNS.items():
        for s in seeds:
            icrl = json.load(open(f"{results}/{sweep}/points/seed={s}.json"))["curve"][-1]
            maml = json.load(open(f"{results}/maml-seeds/{source}-seed{s}.training.json"))["records"]
            then = [r for r in maml if r["elapsed_s"] <= icrl["elapsed_s"]]
            at = (f"{then[-1]['step']}, {then[-1]['elapsed_s']:.0f} s | {then[-1]['test_one_shot']:.4f}" if then
                  else f"none (its first record, step {maml[0]['step']}, at {maml[0]['elapsed_s']:.0f} s) | -")
            end = maml[-1]
            print(f"| {source} | {s} | {icrl['elapsed_s']:.0f} s | {icrl['test_one_shot']:.4f} | {at} "
                  f"| {end['step']}, {end['elapsed_s']:.0f} s | {end['test_one_shot']:.4f} |")


def main():
    if sys.argv[1:2] == ["--wall-time"]:
        seeds = sys.argv[sys.argv.index("--seeds") + 1].split(",") if "--seeds" in sys.argv else ["0", "1", "2"]
        wall_time(sys.argv[2], seeds)
        return
    if sys.argv[1:2] == ["--across"]:
        across([(g.split("=", 1)[0], g.split("=", 1)[1].split(",")) for g in sys.argv[2:]])
        return
    reports = [(os.path.basename(p)[: -len(".json")], json.load(open(p))) for p in sys.argv[1:]]
    if not reports:
        raise SystemExit(__doc__)
    cols, head = [], ["demonstrated episodes"]
    for name, r in reports:
        steps = r["adapt"]["steps"]
        cols += [{e["x"]: e["distance"] for e in r[k]} for k in ("icrl", "maml", "maml_one_pass")]
        head += [f"{name}: ICRL", f"MAML, {steps} steps", "MAML, one pass"]
    print("| " + " | ".join(head) + " |")
    print("|---" * len(head) + "|")
    for x in sorted(set().union(*cols)):
        cells = [f"{c[x]['mean']:.3f} ± {c[x]['half_width']:.3f}" if x in c else "" for c in cols]
        print(f"| {x} | " + " | ".join(cells) + " |")
    refs = []
    for _, r in reports:
        refs += [", ".join(f"{n} {s['mean']:.4f}" for n, s in r["references"]), "", ""]
    print("| references | " + " | ".join(refs) + " |")


if __name__ == "__main__":
    main()
