"""Models compared over several draws of the test captions and generations.

One `moddm eval` draws its 64 captions and generates each motion once with its seed, so FID and MM-Dist have no
interval and action accuracy counts 64 motions: between seeds 0, 1 and 2, v3's FID on the Bandai-Namco test
split ranged from 0.087 to 0.114 and its action accuracy from 0.938 to 0.969. This runs `moddm eval --rows moddm
--seed S` for every model and seed (paired: the same captions and generation seeds for every model) and prints
each figure's mean over the draws with a 95 % Student-t interval, the draws themselves, and each model's mean
difference from the first model with its paired interval; then, for the actions some model gets wrong, each
model's hits over all the draws (where action accuracy is lost).

  /usr/bin/python3 bench/eval_draws.py --data DIR --evaluator EVAL_DIR --model models/default models/v4 \
      [--draws 3] [--split test] [--texts 64] [--repeats 20] [--out-dir DIR] [--moddm build/native/cli/moddm]

With --out-dir, each draw's JSON is kept there and an existing one is read instead of evaluated again.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")

FIGURES = [("R@1", lambda r: r["r_precision_top1"]["mean"]), ("R@3", lambda r: r["r_precision_top3"]["mean"]),
           ("FID", lambda r: r["fid"]["mean"]), ("MM-Dist", lambda r: r["mm_dist"]["mean"]),
           ("action acc", lambda r: r["action_accuracy"]), ("style acc", lambda r: r["style_accuracy"])]

# Two-sided 95 % quantiles of Student's t by degrees of freedom.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def interval(values):
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, float("nan")
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, T95.get(n - 1, 1.96) * sd / math.sqrt(n)


def draw(args, model, seed):
    name = os.path.basename(os.path.normpath(model))
    suffix = "" if args.split == "test" else f"_{args.split}"
    path = os.path.join(args.out_dir, f"{name}{suffix}_seed{seed}.json") if args.out_dir else None
    if path and os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    out = path or tempfile.mkstemp(suffix=".json")[1]
    subprocess.run([args.moddm, "eval", "--data", args.data, "--model", model, "--evaluator", args.evaluator,
                    "--split", args.split, "--rows", "moddm", "--texts", str(args.texts), "--repeats", str(args.repeats), "--threads", "1",
                    "--seed", str(seed), "--json", out], check=True, stdout=subprocess.DEVNULL)
    with open(out) as f:
        report = json.load(f)
    if not path:
        os.remove(out)
    return report


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--evaluator", required=True)
    p.add_argument("--model", nargs="+", required=True)
    p.add_argument("--draws", type=int, default=3)
    p.add_argument("--split", default="test", choices=["test", "val"])
    p.add_argument("--texts", type=int, default=64)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--out-dir")
    p.add_argument("--moddm", default=os.path.join(REPO, "build", "native", "cli", "moddm"))
    args = p.parse_args()
    if args.draws < 1:
        sys.exit("--draws must be at least 1")
    if args.out_dir:
        os.makedirs(args.out_dir, exist_ok=True)
    values, hits = {}, {}
    for model in args.model:
        rows = [next(r for r in draw(args, model, seed)["rows"] if r["key"] == "moddm") for seed in range(args.draws)]
        values[model] = {name: [get(r) for r in rows] for name, get in FIGURES}
        hits[model] = {}
        for r in rows:
            for action, h in r.get("action_hits", {}).items():
                total = hits[model].setdefault(action, [0, 0])
                total[0] += h["hits"]
                total[1] += h["count"]
    base = args.model[0]
    print(f"{args.draws} draws (seeds 0..{args.draws - 1}), {args.texts} {args.split} captions each; mean ± 95 % interval")
    for model in args.model:
        print(f"\n{model}")
        for name, _ in FIGURES:
            mean, ci = interval(values[model][name])
            line = f"  {name:<11} {mean:.3f} ± {ci:.3f}   draws " + " ".join(f"{v:.3f}" for v in values[model][name])
            if model != base:
                d_mean, d_ci = interval([a - b for a, b in zip(values[model][name], values[base][name])])
                line += f"   minus {os.path.basename(os.path.normpath(base))}: {d_mean:+.3f} ± {d_ci:.3f}"
            print(line)
    missed = sorted({a for model in args.model for a, (hit, count) in hits[model].items() if hit < count})
    if missed:
        names = [os.path.basename(os.path.normpath(m)) for m in args.model]
        print("\naction hits over the draws, actions some model gets wrong:")
        print(f"  {'action':<22}" + "".join(f"{n:>14}" for n in names))
        for action in missed:
            cells = ["{}/{}".format(*hits[m].get(action, [0, 0])) for m in args.model]
            print(f"  {action:<22}" + "".join(f"{c:>14}" for c in cells))


if __name__ == "__main__":
    main()
