#!/usr/bin/env python3
"""The attempts teachers side by side, as a figure (docs/RESULTS.md section
9): on the left each group's held-out distance per own attempt (the mean
across its seeds with a Student-t 95% interval; one seed shows its own
interval over the tasks), beside the same-information floors (from the
first summary that holds them); on the right what the goals ask of one model at
once, each seed a point: attempt 2 against attempt 1 (the goal 0.5x)
across, attempt 4 (the goal 0.020) up, and a cross where the continuity floor
handed that seed's own attempt 1 lands. Needs matplotlib.

    python3 tools/teachers_plot.py OUT.png LABEL=FILE[,FILE...] [LABEL=FILE...] [--split test]
"""
import json
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from table_stats import half_width, plot_args  # noqa: E402

FLOORS = ("reward-image", "reward-continuity")
HANDED = "tiny then reward-continuity"


def attempts(path, split):
    """The point's attempt curves on `split`, by policy name."""
    report = json.load(open(path))
    for e in report.get("evals", []):
        if e["split"] == split and e.get("attempts"):
            return {a["policy"]: a["distance"] for a in e["attempts"]}
    sys.exit(f"{path} holds no attempts curve on the {split} split")


def main():
    out, groups, split = plot_args(sys.argv[1:], __doc__)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.2), dpi=100, gridspec_kw={"width_ratios": [1.25, 1]})
    floors = {}
    for k, (label, files) in enumerate(groups):
        runs = [attempts(f, split) for f in files.split(",")]
        for r in runs:
            for name in FLOORS:
                if r.get(name) and not floors.get(name):
                    floors[name] = r[name]
        curves = [r["tiny"] for r in runs]
        n = len(curves[0])
        xs = list(range(1, n + 1))
        if len(curves) > 1:
            means = [statistics.mean(c[i]["mean"] for c in curves) for i in range(n)]
            errs = [half_width([c[i]["mean"] for c in curves]) for i in range(n)]
        else:
            means = [d["mean"] for d in curves[0]]
            errs = [d["half_width"] for d in curves[0]]
        colour = f"C{k}"
        left.errorbar(xs, means, yerr=errs, fmt="-o", color=colour, capsize=3,
                      label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
        ratios = [c[1]["mean"] / c[0]["mean"] for c in curves]
        last = [c[3]["mean"] for c in curves]
        right.scatter(ratios, last, color=colour, s=40, label=label)
        for r in runs:
            if HANDED in r:
                h = r[HANDED]
                right.scatter([h[1]["mean"] / h[0]["mean"]], [h[3]["mean"]], color=colour, marker="x", s=40)
    for j, name in enumerate(FLOORS):
        if floors.get(name):
            curve = [d["mean"] for d in floors[name]]
            left.plot(range(1, len(curve) + 1), curve, "--", color="grey", alpha=1.0 - 0.3 * j, linewidth=1,
                      label=f"{name} (floor)")
    left.set_xticks(range(1, 5))
    left.set_xlabel("attempt (1 = zero-shot; each after the ones before and their rewards)")
    left.set_ylabel("mean per-step distance (closed loop, held out)")
    left.set_title(f"held-out distance per own attempt ({split} tasks)")
    left.set_ylim(bottom=0)
    left.grid(alpha=0.3)
    left.legend(fontsize=7.5)
    right.scatter([], [], color="grey", marker="x", s=40, label="reward-continuity handed that seed's attempt 1")
    right.axvline(0.5, color="red", linewidth=0.8, alpha=0.6, label="goals: 0.5x and 0.020")
    right.axvline(1.0, color="black", linewidth=0.6, alpha=0.4)
    right.axhline(0.020, color="red", linewidth=0.8, alpha=0.6)
    right.set_xlabel("attempt 2 / attempt 1 (after one attempt)")
    right.set_ylabel("attempt 4 (after three attempts)")
    right.set_title("what one model gives at once (a point per seed)")
    right.set_xlim(left=0.3)
    right.set_ylim(bottom=-0.003)
    right.grid(alpha=0.3)
    right.legend(fontsize=7.5, loc="upper right", bbox_to_anchor=(1.0, 0.86))
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main()
