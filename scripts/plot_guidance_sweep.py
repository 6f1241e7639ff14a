#!/usr/bin/python3
"""Plots R-precision and FID against the guidance scale from `moddm eval --guidance-sweep ... --json FILE`.

Usage: /usr/bin/python3 scripts/plot_guidance_sweep.py eval.json guidance_sweep.png
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def sweep_points(report):
    points = []
    for row in report.get("guidance_sweep", []):
        if "skipped" in row:
            continue
        points.append((row["guidance"], row["r_precision_top1"], row["r_precision_top3"], row["fid"]))
    if not points:
        raise SystemExit("the report has no evaluated guidance sweep; run moddm eval with --guidance-sweep")
    return sorted(points)


def plot(report, out_path):
    points = sweep_points(report)
    scales = [p[0] for p in points]
    fig, (ax_r, ax_f) = plt.subplots(1, 2, figsize=(9, 3.6))
    for index, label in ((1, "top-1"), (2, "top-3")):
        means = [p[index]["mean"] for p in points]
        errors = [p[index]["ci95"] for p in points]
        ax_r.errorbar(scales, means, yerr=errors, marker="o", capsize=3, label=label)
    ax_r.set_xlabel("guidance scale s")
    ax_r.set_ylabel("R-precision")
    ax_r.legend()
    ax_r.grid(alpha=0.3)
    ax_f.plot(scales, [p[3]["mean"] for p in points], marker="o", color="tab:red")
    ax_f.set_xlabel("guidance scale s")
    ax_f.set_ylabel("FID")
    ax_f.grid(alpha=0.3)
    settings = report.get("settings", {})
    fig.suptitle(f"Guidance sweep ({settings.get('texts', '?')} test texts, {settings.get('repeats', '?')} repeats)")
    fig.tight_layout()
    fig.savefig(out_path, dpi=120)


def main(argv):
    if len(argv) != 3:
        raise SystemExit(__doc__)
    with open(argv[1], encoding="utf-8") as f:
        report = json.load(f)
    plot(report, argv[2])
    print(f"wrote {argv[2]}")


if __name__ == "__main__":
    main(sys.argv)
