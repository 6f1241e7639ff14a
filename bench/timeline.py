"""Chained prompts, long timelines and their seams.

1. "a person walks forward, then waves with the right hand" over N seeds: is the first clause's part a walk and
   the second one's a right-hand wave, by the kinematic tests of action_hit_rate.py?
2. A long prompt of five clauses (30 s by default): time to generate it, and its seams.
3. Continuation: real test clips, their first --given seconds continued by another action's caption; the given
   part as decoded from the timeline against the plain tokenizer reconstruction of the same frames (MPJPE), and
   how often the new part is the new action.
4. Seams: the largest joint jump from one frame to the next within 2 frames of each border between segments,
   against the largest frame-to-frame jump inside real test clips of the actions on either side (the bound:
   the larger of the two, since either motion makes such jumps itself).

  /usr/bin/python3 bench/timeline.py --data DATASET_DIR [--model models/default] [--seeds 20] [--steps 100]
        [--long-seconds 30] [--clips 12] [--given 3] [--json out.json]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from action_hit_rate import FPS, hit, measures, read_split  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "addon", "moddm"))
import _moddm  # noqa: E402

CHAINED = "a person walks forward, then waves with the right hand"
CHAINED_ACTIONS = ("walk", "wave-right-hand")
LONG = ("a person walks forward, then runs forward, and then waves with the left hand; after that walks backwards, "
        "afterwards bows")
LONG_ACTIONS = ("walk", "run", "wave-left-hand", "walk-back", "bow")


def largest_step(joints):
    """Largest joint displacement (m) from each frame to the next: (frames - 1,)."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1)


def seam_jumps(joints, borders, reach=2):
    """Largest frame-to-frame joint jump within `reach` frames of each border frame."""
    steps = largest_step(joints)
    return [float(steps[max(b - reach, 0):min(b + reach, len(steps))].max()) for b in borders]


def real_bound(data, actions):
    """Largest frame-to-frame joint jump inside real test clips of each action."""
    test, labels = read_split(data, "test")
    bound = {}
    for action in actions:
        bound[action] = max(float(largest_step(test.joints(c)).max()) for c, label in enumerate(labels)
                            if label == action)
    return bound


def border_bounds(bound, actions):
    """The bound of each border between consecutive actions: the larger of their own largest jumps."""
    return [max(bound[a], bound[b]) for a, b in zip(actions, actions[1:])]


def mpjpe(a, b, root_aligned=False):
    if root_aligned:
        a, b = a - a[:, :1], b - b[:, :1]
    return float(np.linalg.norm(a - b, axis=-1).mean())


CONTINUE_WITH = {"walk": ("a person waves with the right hand", "wave-right-hand"),
                 "wave-right-hand": ("a person walks forward", "walk"),
                 "run": ("a person walks forward", "walk"),
                 "walk-back": ("a person raises the left hand", "raise-up-left-hand")}


def continuation(generator, data, clips, given_seconds, steps):
    """Continues real test clips with another action; see the module docstring, item 3."""
    test, labels = read_split(data, "test")
    ids = test.ids
    vq = _moddm.VqVae(generator.info["model_dir"])
    rows = []
    for action, (caption, new_action) in CONTINUE_WITH.items():
        for index in [c for c, label in enumerate(labels) if label == action and not ids[c].startswith("M")][:clips]:
            clip, features = ids[index], test.features(index)
            given = features[:int(given_seconds * FPS)]
            real = generator.joints(given)
            recon = generator.joints(vq.decode(vq.encode(given)))
            out = generator.generate(caption, seconds=3.0, before=given, seed=len(rows), steps=steps)[0]
            plan = generator.last_plan
            joints = generator.joints(out)
            n = plan["before_frames"]
            rows.append({"clip": clip, "caption": caption,
                         "given_global_mm": 1000 * mpjpe(joints[:n], real[-n:]),
                         "recon_global_mm": 1000 * mpjpe(recon[-n:], real[-n:]),
                         "given_aligned_mm": 1000 * mpjpe(joints[:n], real[-n:], True),
                         "recon_aligned_mm": 1000 * mpjpe(recon[-n:], real[-n:], True),
                         "new_part_hit": bool(hit(new_action, measures(joints[n:])))})
    return rows


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", default=os.path.join(os.path.dirname(__file__), "..", "models", "default"))
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=6.0, help="length of the chained prompt")
    parser.add_argument("--long-seconds", type=float, default=30.0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--clips", type=int, default=12, help="real test clips per action to continue")
    parser.add_argument("--given", type=float, default=3.0, help="seconds of each real clip given")
    parser.add_argument("--json")
    args = parser.parse_args(argv)

    generator = _moddm.Generator(args.model)
    bound = real_bound(args.data, sorted(set(CHAINED_ACTIONS + LONG_ACTIONS)))
    print("largest frame-to-frame joint jump in real test clips: " +
          ", ".join(f"{a} {b * 1000:.0f} mm" for a, b in bound.items()))

    hits, seams, times = [], [], []
    for seed in range(args.seeds):
        start = time.perf_counter()
        features = generator.generate(CHAINED, seconds=args.seconds, seed=seed, steps=args.steps)[0]
        times.append(time.perf_counter() - start)
        joints = generator.joints(features)
        parts = generator.last_plan["segments"]
        ok = [bool(hit(action, measures(joints[p["first_frame"]:p["first_frame"] + p["frames"]])))
              for action, p in zip(CHAINED_ACTIONS, parts)]
        hits.append(ok)
        seams += seam_jumps(joints, [p["first_frame"] for p in parts[1:]])
    both = float(np.mean([all(h) for h in hits]))
    limit = border_bounds(bound, CHAINED_ACTIONS)[0]
    print(f'"{CHAINED}", {args.seconds:g} s, {args.seeds} seeds: walk {np.mean([h[0] for h in hits]):.0%}, '
          f"wave {np.mean([h[1] for h in hits]):.0%}, both {both:.0%}; {np.median(times):.2f} s median; "
          f"seam jump max {max(seams) * 1000:.0f} mm, median {np.median(seams) * 1000:.0f} mm "
          f"(bound {limit * 1000:.0f} mm)")

    long_times, long_seams, long_hits = [], [], []
    for seed in range(3):
        start = time.perf_counter()
        features = generator.generate(LONG, seconds=args.long_seconds, seed=seed, steps=args.steps)[0]
        long_times.append(time.perf_counter() - start)
        joints = generator.joints(features)
        parts = generator.last_plan["segments"]
        long_seams += seam_jumps(joints, [p["first_frame"] for p in parts[1:]])
        long_hits.append([hit(a, measures(joints[p["first_frame"]:p["first_frame"] + p["frames"]]))
                          for a, p in zip(LONG_ACTIONS, parts)])
    long_bounds = border_bounds(bound, LONG_ACTIONS)
    per_seam = np.array(long_seams).reshape(-1, len(long_bounds)).max(axis=0)
    print(f"{len(parts)} clauses in {args.long_seconds:g} s: {np.median(long_times):.2f} s median of 3 "
          f"({generator.last_plan['tokens']} tokens); largest seam jump per border: " +
          ", ".join(f"{a}->{b} {j * 1000:.0f} mm (bound {m * 1000:.0f})"
                    for a, b, j, m in zip(LONG_ACTIONS, LONG_ACTIONS[1:], per_seam, long_bounds)))
    rates = [[h[i] for h in long_hits if h[i] is not None] for i in range(len(LONG_ACTIONS))]
    print("clause hits: " + ", ".join(f"{a} {np.mean(r):.0%}" if r else f"{a} (no test)"
                                      for a, r in zip(LONG_ACTIONS, rates)))
    cont = continuation(generator, args.data, args.clips, args.given, args.steps)
    mean = {k: float(np.mean([r[k] for r in cont])) for k in cont[0] if k.endswith("_mm")}
    print(f"{len(cont)} real test clips continued after {args.given:g} s: given part as decoded "
          f"{mean['given_aligned_mm']:.1f} mm root-aligned / {mean['given_global_mm']:.1f} mm global MPJPE, plain "
          f"reconstruction {mean['recon_aligned_mm']:.1f} / {mean['recon_global_mm']:.1f} mm; new part is the new "
          f"action in {np.mean([r['new_part_hit'] for r in cont]):.0%}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"chained": {"prompt": CHAINED, "hits": hits, "both": both, "seconds": times,
                                   "seam_jumps_m": seams},
                       "long": {"prompt": LONG, "seconds": long_times, "seam_jumps_m": long_seams,
                                "hits": long_hits},
                       "continuation": cont, "real_bound_m": bound}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
