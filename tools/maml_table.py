#!/usr/bin/env python3
"""`icrl-run compare --json` reports (MAML against ICRL, the paper's Fig. 8)
as one markdown table, for the docs' generated tables.

    python3 tools/maml_table.py docs/results/maml/synthetic-before-noise.json [MORE.json]
    python3 tools/maml_table.py --across synthetic=S0.json,S1.json,S2.json [omniglot=...]

One row per number of demonstrated episodes; for each report (named by its
file, without .json) three columns: ICRL (0 to K - 1 episodes, what its context holds), MAML after the
report's gradient steps, and MAML in one pass over the episodes, each the
held-out trial distance with its 95% interval over tasks. The references on
the same trials last. With `--across`, each named group of reports (one per
training seed, the same tasks) gives the three columns as the mean across
its seeds with a Student-t interval.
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


def main():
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
