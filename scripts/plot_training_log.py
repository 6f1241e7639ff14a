#!/usr/bin/python3
"""Plot a `moddm train vq` log (MODEL_DIR/train_vq.csv): loss, validation MPJPE and codebook usage vs step.

usage: plot_training_log.py MODEL_DIR/train_vq.csv [out.png]
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_log(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows yet")
    return rows


def column(rows, name):
    """(steps, values) for the rows where `name` has a value."""
    pairs = [(int(r["step"]), float(r[name])) for r in rows if r.get(name)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def main():
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    path = sys.argv[1]
    out = sys.argv[2] if len(sys.argv) == 3 else path.rsplit(".", 1)[0] + ".png"
    rows = read_log(path)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name, label in [("loss", "train loss"), ("reconstruction", "train reconstruction"),
                        ("val_reconstruction", "val reconstruction")]:
        axes[0].plot(*column(rows, name), label=label, marker="o" if name.startswith("val") else None)
    axes[0].set_yscale("log")
    axes[0].set_title("loss (SmoothL1, normalised features)")
    axes[1].plot(*column(rows, "val_mpjpe_mm"), marker="o", color="tab:red")
    axes[1].set_title("validation MPJPE (mm, global joints)")
    axes[2].plot(*column(rows, "val_usage_pct"), marker="o", label="val codebook usage %")
    ax2 = axes[2].twinx()
    ax2.plot(*column(rows, "perplexity"), color="tab:gray", alpha=0.6, label="train perplexity")
    ax2.set_ylabel("perplexity")
    axes[2].set_title("codebook usage (%)")
    for ax in axes:
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(out)


if __name__ == "__main__":
    main()
