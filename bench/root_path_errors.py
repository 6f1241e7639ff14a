#!/usr/bin/python3
"""Where a tokenizer's global MPJPE comes from: the root path it decodes, taken apart channel by channel.

usage: root_path_errors.py --model MODEL_DIR --data DATA_DIR [--split test] [--every 1] [--search N]

Each clip is encoded and decoded; the decoded root channels are then swapped one at a time for the real ones,
and the global MPJPE (metres -> mm, joints from the features as features_to_joints recovers them) is measured
again. It also fits how much of the real turning the decoder keeps (decoded / real total heading change per
clip, least squares: 1 keeps it all), and how much of the heading offset that HumanML3D puts into frame 0's yaw rate
(the unsmoothed facing against the smoothed root rotation) it keeps over the first token.
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "build", "native", "python"))
import _moddm  # noqa: E402


def global_mpjpe_mm(real, decoded):
    a, b = _moddm.features_to_joints(real), _moddm.features_to_joints(decoded)
    return 1000 * float(np.linalg.norm(a - b, axis=-1).mean())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--every", type=int, default=1, help="measure every N-th clip of the split")
    ap.add_argument("--search", type=int, help="candidate codes per token (1: nearest code; default: the tokenizer's)")
    args = ap.parse_args()
    layout = _moddm.FEATURE_LAYOUT
    yaw = layout["root_rot_vel"][0]
    velocity = slice(*layout["root_lin_vel"])
    root = slice(layout["root_rot_vel"][0], layout["root_height"][1])
    swaps = {"decoded as is": [], "real yaw rate": [yaw], "real x/z velocity": [velocity],
             "real yaw rate, x/z velocity and height": [root]}

    tokenizer = _moddm.VqVae(args.model)
    frames_per_token = 2 ** tokenizer.config["down_sampling"]
    data = _moddm.Dataset(args.data, args.split, captions=False)
    clips = range(0, len(data), args.every)
    errors = {name: [] for name in swaps}
    real_turn, decoded_turn = [], []
    real_start, decoded_start = [], []
    for i in clips:
        real = data.features(i)
        real = real[: len(real) // frames_per_token * frames_per_token]
        tokens = tokenizer.encode(real) if args.search is None else tokenizer.encode(real, search=args.search)
        decoded = tokenizer.decode(tokens)
        for label, channels in swaps.items():
            mixed = decoded.copy()
            for c in channels:
                mixed[:, c] = real[:, c]
            errors[label].append(global_mpjpe_mm(real, mixed))
        real_turn.append(2 * real[:, yaw].sum())  # the feature is half the heading's rate
        decoded_turn.append(2 * decoded[:, yaw].sum())
        real_start.append(2 * real[:frames_per_token, yaw].sum())
        decoded_start.append(2 * decoded[:frames_per_token, yaw].sum())

    print(f"{args.model} on {len(clips)} {args.split} clips: global MPJPE (mm, mean over clips)")
    for label, values in errors.items():
        print(f"  {label:40s} {np.mean(values):7.1f}")
    angles = {"turning kept (decoded / real heading change per clip)": (real_turn, decoded_turn),
              f"heading offset kept over the first {frames_per_token} frames": (real_start, decoded_start)}
    for what, (real_angle, decoded_angle) in angles.items():
        r, d = np.array(real_angle), np.array(decoded_angle)
        print(f"{what}: {float((r * d).sum() / (r * r).sum()):.3f}; "
              f"mean |error| {np.degrees(np.abs(d - r)).mean():.1f} deg (mean |real| {np.degrees(np.abs(r)).mean():.1f} deg)")


if __name__ == "__main__":
    main()
