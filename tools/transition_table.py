#!/usr/bin/env python3
"""The task-diversity transition as a markdown table (docs/RESULTS.md,
"transition-synthetic" and "transition-omniglot"), read from a sweep's
committed summary.csv.

    python3 tools/transition_table.py docs/results/transition-synthetic [--success]
    python3 tools/transition_table.py --closer SYNTHETIC_FOLDER OMNIGLOT_FOLDER

One row per pool size N (numeric order, `all` last): the seeds, the held-out
one-shot distance (mean across seeds, 95% Student-t interval), each seed's,
the training tasks' one-shot (the test rows' `train_one_shot`), the held-out
zero-shot mean, with --success each seed's share of held-out trials under
0.05, and the mean action distance to F-PS and to copy. With --closer,
for each source the same two distances seed by seed and how many seeds are
closer to F-PS than to copy (section 2's claim, in the share of seeds that
agree).
"""
import csv
import statistics
import sys

from table_stats import interval, percent


def by_pool(folder):
    rows = [r for r in csv.DictReader(open(f"{folder}/summary.csv")) if r["status"] == "done" and r["split"] == "test"]
    by_n = {}
    for r in sorted(rows, key=lambda r: int(r["seed"])):
        by_n.setdefault(r["data.n"], []).append(r)
    return by_n


def closer(folders):
    head = "| source | N | seeds | distance to F-PS, per seed | to copy, per seed | seeds closer to F-PS |"
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    for folder in folders:
        source = folder.rstrip("/").rsplit("-", 1)[-1]
        by_n = by_pool(folder)
        for n in sorted((n for n in by_n if n != "all"), key=int):
            pairs = [(float(r["closeness_fps"]), float(r["closeness_copy"])) for r in by_n[n] if r["closeness_fps"] != ""]
            if not pairs:
                continue
            near = sum(f < c for f, c in pairs)
            print(f"| {source} | {n} | {len(pairs)} | " + ", ".join(f"{f:.3f}" for f, _ in pairs) + " | "
                  + ", ".join(f"{c:.3f}" for _, c in pairs) + f" | {near} of {len(pairs)} |")


def main():
    args = sys.argv[1:]
    if args[:1] == ["--closer"]:
        closer(args[1:])
        return
    folder, success = args[0], "--success" in args
    rows = [r for r in csv.DictReader(open(f"{folder}/summary.csv")) if r["status"] == "done" and r["split"] == "test"]
    by_n = {}
    for r in sorted(rows, key=lambda r: int(r["seed"])):
        by_n.setdefault(r["data.n"], []).append(r)
    order = sorted(by_n, key=lambda n: (n == "all", int(n) if n != "all" else 0))
    head = "| N | seeds | held-out one-shot | per seed | training-task one-shot | held-out zero-shot |"
    head += " held-out success < 0.05 |" if success else ""
    head += " distance to F-PS / copy (held-out) |"
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    for n in order:
        rs = by_n[n]
        f = lambda k: [float(r[k]) for r in rs if r[k] != ""]
        cells = [n, str(len(rs)), interval(f("one_shot")), ", ".join(f"{v:.3f}" for v in f("one_shot")),
                 interval(f("train_one_shot")), f"{statistics.mean(f('zero_shot')):.3f}"]
        if success:
            cells.append(", ".join(percent(float(r["success_05"])) for r in rs))
        fps, copy = f("closeness_fps"), f("closeness_copy")
        fps_cell = f"{statistics.mean(fps):.3f}" if fps and n != "all" else "-"
        cells.append(f"{fps_cell} / {statistics.mean(copy):.3f}")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
