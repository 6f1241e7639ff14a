#!/usr/bin/python3
"""What the analysis-by-synthesis token search buys and costs: global and root-aligned MPJPE, and encoding time
per clip, for each setting of candidates x lookahead.

usage: token_search.py --model MODEL_DIR --data DATA_DIR [--split test] [--every 10] [--settings 1x0,8x8,16x8]

Each clip is encoded with each setting (candidates x lookahead tokens, one pass) and decoded; joints come from the
features as features_to_joints recovers them, and the errors are means over all frames as in `moddm tokens
evaluate`. Times are wall-clock for the encoding alone, on the threads ATen is given (OMP_NUM_THREADS).
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "build", "native", "python"))
import _moddm  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--every", type=int, default=10, help="measure every N-th clip of the split")
    ap.add_argument("--settings", default="1x0,8x8,16x8", help="comma-separated CANDIDATESxLOOKAHEAD")
    args = ap.parse_args()
    settings = [tuple(int(v) for v in s.split("x")) for s in args.settings.split(",")]

    tokenizer = _moddm.VqVae(args.model)
    frames_per_token = 2 ** tokenizer.config["down_sampling"]
    data = _moddm.Dataset(args.data, args.split, captions=False)
    clips = []
    for i in range(0, len(data), args.every):
        real = data.features(i)
        real = real[: len(real) // frames_per_token * frames_per_token]
        clips.append((real, _moddm.features_to_joints(real)))
    frames = sum(len(real) for real, _ in clips)
    print(f"{args.model} on {len(clips)} {args.split} clips ({frames / len(clips) / 20:.1f} s on average)")
    print(f"{'candidates x lookahead':>24s} {'global MPJPE':>13s} {'root-aligned':>13s} {'ms per clip':>12s}")
    for candidates, lookahead in settings:
        global_m, aligned_m, seconds = 0.0, 0.0, 0.0
        for real, joints in clips:
            start = time.perf_counter()
            tokens = tokenizer.encode(real, search=candidates, lookahead=lookahead)
            seconds += time.perf_counter() - start
            decoded = _moddm.features_to_joints(tokenizer.decode(tokens))
            error = decoded - joints
            global_m += np.linalg.norm(error, axis=-1).mean(-1).sum()
            aligned_m += np.linalg.norm(error - error[:, :1], axis=-1).mean(-1).sum()
        label = f"{candidates} x {lookahead}"
        print(f"{label:>24s} {1000 * global_m / frames:10.1f} mm {1000 * aligned_m / frames:10.1f} mm "
              f"{1000 * seconds / len(clips):12.0f}")


if __name__ == "__main__":
    main()
