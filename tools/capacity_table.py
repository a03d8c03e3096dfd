#!/usr/bin/env python3
"""One panel of the capacity sweep (depth x width at one N) as a markdown
table (docs/RESULTS.md, "Capacity: depth x width"), read from the sweep's
committed summary.csv.

    python3 tools/capacity_table.py docs/results/capacity-synthetic 1024 [MORE_RESULTS ...]

Each cell is the held-out one-shot distance with its 95% interval over
tasks and the share of trials under 0.05 in brackets (one seed); with
several seeds of a cell, the mean across them with a Student-t interval,
the seeds' count and each seed's mean. Further results folders (sweeps of
the same recipe at other seeds: capacity-seeds, capacity-rows-seeds) add
their points' seeds to the cells, read from the points' overrides.
"""
import csv
import glob
import json
import statistics
import sys

from table_stats import t975


def percent(rate):
    p = 100 * rate
    return f"{p:.1f}%"


# The tiny preset's values of the three axes, for a point that does not set one.
DEFAULTS = {"data.n": "all", "model.n_layer": "2", "model.n_embd": "64"}


def point_rows(folder, n):
    """The held-out rows of a results folder's points, as summary.csv's."""
    out = []
    for path in sorted(glob.glob(f"{folder}/points/*.json")):
        p = json.load(open(path))
        if p.get("status") != "done":
            continue
        axes = dict(DEFAULTS)
        for o in p["overrides"]:
            key, _, value = (x.strip() for x in o.partition("="))
            if key in axes:
                axes[key] = value.strip('"')
        if axes["data.n"] != n:
            continue
        for e in p["evals"]:
            if e["split"] == "test":
                share = next(s["rate"] for s in e["one_shot_success"] if s["threshold"] == 0.05)
                out.append({**axes, "one_shot": e["one_shot"]["mean"], "one_shot_ci": e["one_shot"]["half_width"], "success_05": share})
    return out


def main():
    folder, n = sys.argv[1], sys.argv[2]
    rows = [r for r in csv.DictReader(open(f"{folder}/summary.csv"))
            if r["status"] == "done" and r["split"] == "test" and r["data.n"] == n]
    for more in sys.argv[3:]:
        rows += point_rows(more, n)
    layers = sorted({int(r["model.n_layer"]) for r in rows})
    widths = sorted({int(r["model.n_embd"]) for r in rows})
    print(f"| N = {n} | " + " | ".join(f"width {w}" for w in widths) + " |")
    print("|---" * (len(widths) + 1) + "|")
    for depth in layers:
        cells = []
        for w in widths:
            rs = [r for r in rows if int(r["model.n_layer"]) == depth and int(r["model.n_embd"]) == w]
            if not rs:
                cells.append("-")
            elif len(rs) == 1:
                r = rs[0]
                cells.append(f"{float(r['one_shot']):.4f} ± {float(r['one_shot_ci']):.4f} ({percent(float(r['success_05']))})")
            else:
                v = [float(r["one_shot"]) for r in rs]
                h = t975(len(v) - 1) * statistics.stdev(v) / len(v) ** 0.5
                each = ", ".join(f"{x:.3f}" for x in v)
                cells.append(f"{statistics.mean(v):.4f} ± {h:.4f} ({len(v)} seeds: {each})")
        print(f"| {depth} layer{'s' if depth > 1 else ''} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
