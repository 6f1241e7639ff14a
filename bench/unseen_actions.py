"""Actions that Bandai-Namco's 27 labels do not have but CMU's captured people do: does a prompt naming one give it?
Fixed everyday prompts per action, several variations each, measured by kinematic tests (a jump leaves the floor
with both feet; a kick lifts the named foot well above the other; turning around turns the facing by more than
120 degrees). With --data (a prepared CMU set), the same tests on the real clips whose captions name the action give
the ceiling of each test.

  /usr/bin/python3 bench/unseen_actions.py [--model models/default ...] [--data PREPARED_CMU_DIR]
        [--variations 4] [--seconds 4] [--steps 100]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "addon", "moddm"))
import _moddm  # noqa: E402
from action_hit_rate import J, measures  # noqa: E402

FEET = {side: (J[side + "_ankle"], J[side + "_foot"]) for side in ("left", "right")}

# action: (prompts, words that mark a real caption as this action)
ACTIONS = {
    "jump": (["a person jumps up and down", "someone jumps forward", "the person jumps in place"], ["jump"]),
    "kick-right": (["a person kicks with the right leg", "someone kicks forward with the right foot"],
                   ["kick"]),
    "turn-around": (["a person turns around", "someone walks forward then turns around and walks back"],
                    ["turn around", "turns around"]),
}


def foot_heights(joints):
    """Per side, the height of the lower of ankle and foot above the motion's floor (its lowest foot point)."""
    floor = min(joints[:, list(FEET[s]), 1].min() for s in FEET)
    return {side: joints[:, list(FEET[side]), 1].min(axis=1) - floor for side in FEET}


def hit(action, joints):
    feet = foot_heights(joints)
    if action == "jump":  # both feet off the floor together for at least 0.1 s
        airborne = (feet["left"] > 0.08) & (feet["right"] > 0.08)
        return bool(np.convolve(airborne, np.ones(2), "valid").max() >= 2)
    if action == "kick-right":
        return bool(feet["right"].max() > 0.35 and feet["right"].max() > feet["left"].max() + 0.15)
    if action == "turn-around":
        return abs(measures(joints)["heading_change_deg"]) > 120
    raise ValueError(action)


def real_ceiling(data, words):
    """Hit rate of the test on the real clips (mirrored copies included) whose captions hold one of `words`."""
    hits = {}
    with open(os.path.join(data, "dataset.json")) as f:
        info = json.load(f)
    for split in [split for split in ("train", "val", "test") if info[split + "_clips"]]:
        clips = _moddm.Dataset(data, split)
        for i, clip in enumerate(clips.ids):
            captions = [c["text"].lower() for c in clips.captions(i)]
            if any(w in c for c in captions for w in words[1]):
                hits[clip] = hit(words[0], clips.joints(i))
    return hits


def main(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", nargs="+", default=["models/default"])
    p.add_argument("--data", help="a prepared CMU set (moddm prepare) for the real motions' ceiling")
    p.add_argument("--variations", type=int, default=4)
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--steps", type=int, default=0, help="0: the model's own")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.data:
        for action, (_, words) in ACTIONS.items():
            hits = real_ceiling(args.data, (action, words))
            print(f"real {action:12s} {np.mean(list(hits.values())) if hits else float('nan'):6.1%} of {len(hits)} clips")
    for model in args.model:
        generator = _moddm.Generator(model)
        start, rates = time.time(), []
        for action, (prompts, _) in ACTIONS.items():
            results = []
            for k, prompt in enumerate(prompts):
                features = generator.generate(prompt, seconds=args.seconds, steps=args.steps, seed=args.seed + k,
                                              count=args.variations)
                results += [hit(action, generator.joints(f)) for f in features]
            rates.append(np.mean(results))
            print(f"{model}: {action:12s} {rates[-1]:6.1%} of {len(results)}", flush=True)
        print(f"{model}: mean {np.mean(rates):.1%} ({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
