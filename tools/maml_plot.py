#!/usr/bin/env python3
"""MAML against ICRL at three seeds as one figure (docs/RESULTS.md section 5,
the paper's Fig. 8). Left: held-out distance against the number of
demonstrated episodes, ICRL reading 0-3 in context (the four-episode models
of `sweeps/icrl-demos.toml`) and MAML after 16 gradient steps on 0-256, the
mean across seeds with a Student-t 95% interval. Right: at equal wall time,
each run's own held-out one-shot distance (one demonstration; MAML after
its evaluation's inner steps) against its elapsed training time, ICRL the
tiny preset's two-episode runs. Reads committed summaries only. Needs
matplotlib.

    python3 tools/maml_plot.py OUT.png [--seeds 0,1,2]
"""
import json
import os
import statistics
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from maml_table import ICRL_RUNS  # noqa: E402
from table_stats import half_width  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs", "results")


def across(values):
    return statistics.mean(values), half_width(values) if len(values) > 1 else 0.0


def curve(reports, key):
    """x -> (mean, half width) across reports, for the x every report holds."""
    per = [{p["x"]: p["distance"]["mean"] for p in r[key]} for r in reports]
    xs = sorted(set.intersection(*(set(c) for c in per)))
    return xs, [across([c[x] for c in per]) for x in xs]


def load(path):
    if not os.path.exists(path):
        sys.exit(f"missing {path}: run the commands of RESULTS section 5 first")
    return json.load(open(path))


def main():
    args = sys.argv[1:]
    seeds = ["0", "1", "2"]
    if "--seeds" in args:
        i = args.index("--seeds")
        seeds = args[i + 1].split(",")
        del args[i : i + 2]
    if len(args) != 1:
        sys.exit(__doc__)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.5, 5.0), dpi=100)
    for k, source in enumerate(("synthetic", "omniglot")):
        reports = [load(f"{RESULTS}/maml-seeds/{source}-seed{s}-demos.json") for s in seeds]
        for key, name, marker in (("icrl", "ICRL, in context", "o"), ("maml", "MAML, 16 steps", "s")):
            xs, stats = curve(reports, key)
            # 0 episodes sits at 0.5 on the log axis, labelled 0.
            left.errorbar([x if x else 0.5 for x in xs], [m for m, _ in stats], yerr=[h for _, h in stats],
                          fmt="-" + marker, color=f"C{2 * k + (key == 'maml')}", capsize=3,
                          label=f"{name}, {source} ({len(reports)} seeds)")
        for s in seeds:
            maml = load(f"{RESULTS}/maml-seeds/{source}-seed{s}.training.json")["records"]
            icrl = load(f"{RESULTS}/{ICRL_RUNS[source]}/points/seed={s}.json")["curve"]
            for recs, key in ((icrl, "icrl"), (maml, "maml")):
                right.plot([r["elapsed_s"] for r in recs], [r["test_one_shot"] for r in recs],
                           "-" + ("o" if key == "icrl" else "s"), ms=4, alpha=0.8,
                           color=f"C{2 * k + (key == 'maml')}",
                           label=(f"{'ICRL' if key == 'icrl' else 'MAML'}, {source}" if s == seeds[0] else None))
    left.set_xscale("log", base=2)
    ticks = [0.5, 1, 2, 4, 16, 64, 256]
    left.set_xticks(ticks, ["0"] + [str(t) for t in ticks[1:]])
    left.set_xlabel("demonstrated episodes")
    left.set_ylabel("held-out trial distance (100 tasks)")
    left.set_title("at equal demonstrated episodes")
    left.grid(alpha=0.3)
    left.legend(fontsize=8)
    right.set_xlabel("training wall time, s (one thread each; loads differed)")
    right.set_ylabel("held-out one-shot distance (training records)")
    right.set_title("at equal wall time")
    right.grid(alpha=0.3)
    right.legend(fontsize=8)
    fig.tight_layout()
    tmp = args[0] + ".tmp.png"
    fig.savefig(tmp)
    os.replace(tmp, args[0])


if __name__ == "__main__":
    main()
