#!/usr/bin/env python3
"""The attempts curves of an `icrl-run eval --attempts N --json` report as a
markdown table (docs/RESULTS.md section 9): one row per curve, the model's
first, then the references' (`reward-continuity` after the model's own
attempt 1 included) and, when the report holds it, the model's curve with
its rewards replaced; each attempt's mean distance with its 95% interval
over the report's tasks.

    python3 tools/attempts_report_table.py REPORT.json
"""
import json
import sys


def fmt(i):
    return f"{i['mean']:.4f} ± {i['half_width']:.4f}"


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    report = json.load(open(sys.argv[1]))
    curves = list(report.get("attempts", []))
    if not curves:
        sys.exit(f"{sys.argv[1]} holds no attempts curve (icrl-run eval --attempts N)")
    if report.get("attempts_rewards_replaced"):
        curves.append(report["attempts_rewards_replaced"])
    n = len(curves[0]["distance"])
    print("| policy | " + " | ".join(f"attempt {k + 1}" for k in range(n)) + " |")
    print("|---" * (n + 1) + "|")
    for c in curves:
        print(f"| {c['policy']} | " + " | ".join(fmt(i) for i in c["distance"]) + " |")


if __name__ == "__main__":
    main()
