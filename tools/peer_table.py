"""The PyTorch peer beside the candle trainer: one row per training run
(held-out and training one-shot, zero-shot, wall time), then each trainer
across its seeds and the difference of the two means with Welch's 95%
interval.

    python3 tools/peer_table.py docs/results/pytorch-peer docs/results/peer-candle-synthetic

The first folder holds examples/pytorch/train.py's summaries (`seed=N.json`),
the second a sweep's results (its `points/*.json`), both scored on the same
200 tasks of seed 7.
"""
import glob
import json
import os
import statistics
import sys

from table_stats import interval, t975


def row_of(report):
    r = report["rows"][0]
    return r["one_shot"], r["zero_shot"]


def torch_runs(folder):
    out = []
    for path in sorted(glob.glob(os.path.join(folder, "seed=*.json"))):
        s = json.load(open(path))
        (test_one, test_zero), (train_one, _) = row_of(s["evals"]["test"]), row_of(s["evals"]["train"])
        out.append((f"PyTorch {s['torch'].split('+')[0]}, seed {s['seed']}", test_one, test_zero, train_one, s["train_s"]))
    return out


def candle_runs(folder):
    out = []
    for path in sorted(glob.glob(os.path.join(folder, "points", "*.json"))):
        p = json.load(open(path))
        if p.get("status") != "done":
            continue
        by = {e["split"]: e for e in p["evals"]}
        out.append((f"candle, {p['id']}", by["test"]["one_shot"], by["test"]["zero_shot"], by["train"]["one_shot"], p["train_s"]))
    return out


def cell(x):
    return f"{x['mean']:.4f} ± {x['half_width']:.4f}"


def welch(a, b):
    """Mean of b - a and its 95% half width (Welch-Satterthwaite)."""
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return statistics.mean(b) - statistics.mean(a), t975(max(1, int(df))) * (va + vb) ** 0.5


def main():
    torch, candle = torch_runs(sys.argv[1]), candle_runs(sys.argv[2])
    print("| run | held-out one-shot | held-out zero-shot | training one-shot | training wall time |")
    print("|---|---|---|---|---|")
    for name, one, zero, train_one, secs in candle + torch:
        print(f"| {name} | {cell(one)} | {cell(zero)} | {cell(train_one)} | {secs:.0f} s |")
    print()
    print("| across seeds | held-out one-shot | training one-shot |")
    print("|---|---|---|")
    for label, runs in (("candle", candle), ("PyTorch", torch)):
        if runs:
            print(f"| {label} ({len(runs)} seeds) | {interval([r[1]['mean'] for r in runs])} | {interval([r[3]['mean'] for r in runs])} |")
    if len(torch) >= 2 and len(candle) >= 2:
        d, h = welch([r[1]["mean"] for r in candle], [r[1]["mean"] for r in torch])
        print(f"| PyTorch - candle (Welch) | {d:+.4f} ± {h:.4f} | |")


if __name__ == "__main__":
    main()
