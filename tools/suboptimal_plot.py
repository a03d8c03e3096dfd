#!/usr/bin/env python3
"""The trial after a suboptimal demonstration against the demonstration's
noise, as a figure (docs/RESULTS.md section 9): for each group of point
summaries (seeds of one recipe) the mean trial across seeds with a
Student-t 95% interval, solid, and the same with the rewards replaced by
their mean, dashed; the demonstrations' own distance; and the floors'
trials where a summary holds them. Needs matplotlib.

    python3 tools/suboptimal_plot.py OUT.png LABEL=FILE[,FILE...] [LABEL=FILE...] [--split test]
"""
import json
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from table_stats import half_width, plot_args  # noqa: E402


def levels(path, split):
    report = json.load(open(path))
    if "suboptimal_demos" in report:
        return report["suboptimal_demos"]
    for e in report.get("evals", []):
        if e["split"] == split and e.get("suboptimal_demos"):
            return e["suboptimal_demos"]
    sys.exit(f"{path} holds no suboptimal demonstrations on the {split} split")


def across(values):
    return statistics.mean(values), half_width(values) if len(values) > 1 else 0.0


def main():
    out, groups, split = plot_args(sys.argv[1:], __doc__)
    fig, ax = plt.subplots(figsize=(8.2, 5.2), dpi=100)
    demo, floors = None, {}
    for k, (label, files) in enumerate(groups):
        runs = [levels(f, split) for f in files.split(",")]
        xs = [s["demo_noise"] for s in runs[0]]
        colour = f"C{k}"
        for key, style, suffix in (("trial", "-", ""), ("trial_rewards_replaced", "--", ", rewards replaced")):
            stats = [across([r[i][key]["mean"] for r in runs]) for i in range(len(xs))]
            ax.errorbar(xs, [m for m, _ in stats], yerr=[h for _, h in stats], fmt=style + "o", color=colour,
                        capsize=3, label=f"{label}{suffix} ({len(runs)} seeds)")
        demo = demo or (xs, [s["demonstration"]["mean"] for s in runs[0]])
        for r in runs:
            for s in r:
                for name, i in s.get("floors", []):
                    floors.setdefault(name, {})[s["demo_noise"]] = i["mean"]
    ax.plot(*demo, ":", color="black", label="the demonstration itself")
    for j, (name, pts) in enumerate(sorted(floors.items())):
        xs = sorted(pts)
        ax.plot(xs, [pts[x] for x in xs], "-.", color="grey", alpha=0.5 + 0.5 * j, label=f"{name} (floor)")
    ax.axhline(0.04, color="red", linewidth=0.8, alpha=0.6, label="goal at noise 0.2: 0.040")
    ax.set_xlabel("noise of the demonstration's executed actions (deviation)")
    ax.set_ylabel("mean per-step distance of the trial (closed loop)")
    ax.set_title(f"the trial after one suboptimal demonstration ({split} tasks)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main()
