"""Token sequences a model generates for the training captions of one source, one sequence per line: what
`moddm train vq --distill-generated FILE` distils, so that a fine-tuned decoder reads the sequences the diffusion
model actually writes as the decoder it was trained with did.

  python3 scripts/sample_tokens.py --model models/v4 --data MERGED --source bandai --out bandai_tokens.txt \
      [--split train] [--clips 400] [--variations 4] [--seed 0]

Each of --clips training clips drawn from the source (labels.tsv's dataset column) gives --variations sequences
of one of its captions at the clip's length, generated at the model's defaults.
"""
import argparse
import csv
import os
import random
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "addon", "moddm"))
import _moddm  # noqa: E402


def source_clips(data, split, source):
    with open(os.path.join(data, "labels.tsv"), newline="") as f:
        of_source = {row["id"] for row in csv.DictReader(f, delimiter="\t") if row["dataset"] == source}
    ids = [i for i in _moddm.read_split_ids(data, split) if i in of_source]
    if not ids:
        sys.exit(f"{data}: no {split} clip comes from the source '{source}' (labels.tsv's dataset column)")
    return ids


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--source", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--split", default="train")
    p.add_argument("--clips", type=int, default=400)
    p.add_argument("--variations", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if args.clips < 1 or not 1 <= args.variations <= 64:
        sys.exit("--clips must be at least 1 and --variations between 1 and 64")
    generator = _moddm.Generator(args.model, threads=1)
    limits, fps = generator.info["limits"], generator.info["fps"]
    rng = random.Random(args.seed)
    ids = source_clips(args.data, args.split, args.source)
    chosen = rng.sample(ids, min(args.clips, len(ids)))
    started, lines = time.time(), []
    for k, clip in enumerate(chosen):
        with open(os.path.join(args.data, "texts", clip + ".txt")) as f:
            captions = [line.split("#")[0] for line in f if line.strip()]
        frames = np.load(os.path.join(args.data, "new_joint_vecs", clip + ".npy"), mmap_mode="r").shape[0]
        seconds = min(max(frames / fps, limits["min_seconds"]), limits["window_seconds"])
        generator.generate(rng.choice(captions), seconds=seconds, seed=args.seed * 1000003 + k, count=args.variations)
        lines += [" ".join(str(int(t)) for t in row) for row in generator.last_tokens]
        elapsed = time.time() - started
        print(f"\r{k + 1}/{len(chosen)} clips, ETA {elapsed / (k + 1) * (len(chosen) - k - 1):.0f} s", end="",
              file=sys.stderr, flush=True)
    print(file=sys.stderr)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, args.out)
    print(f"wrote {len(lines)} sequences of {args.source}'s {args.split} captions to {args.out}")


if __name__ == "__main__":
    main()
