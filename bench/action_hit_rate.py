"""Does a prompt produce the action it names? For every action of the prepared Bandai-Namco test split, held-out
captions are generated and measured with simple kinematic tests (root speed for walk vs run, heading change for
turns, travel direction for back/side steps, wrist height and oscillation for raise/wave with the named hand).
The same tests run on the real test motions give the ceiling each test can reach.

  /usr/bin/python3 bench/action_hit_rate.py --data DATASET_DIR [--model models/default] [--captions 3]
        [--variations 4] [--steps 100] [--guidance s (default: the model's)] [--json out.json]
"""
import argparse
import collections
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "addon", "moddm"))
import _moddm  # noqa: E402

J = {name: i for i, name in enumerate(_moddm.JOINT_NAMES)}
FPS = _moddm.FPS


def measures(joints):
    """Kinematic summary of a (frames, 22, 3) motion, Y up, facing +Z at frame 0."""
    root = joints[:, J["pelvis"]]
    seconds = (len(joints) - 1) / FPS
    travel = root[-1, [0, 2]] - root[0, [0, 2]]
    # HumanML3D's facing: forward = up x across, across from the right to the left hip and shoulder.
    across = (joints[:, J["right_hip"]] - joints[:, J["left_hip"]]) + (
        joints[:, J["right_shoulder"]] - joints[:, J["left_shoulder"]])
    forward = np.stack([across[:, 2], -across[:, 0]], axis=1)  # (x, z) of up x across
    heading = np.unwrap(np.arctan2(forward[:, 0], forward[:, 1]))
    facing0 = forward[0] / (np.linalg.norm(forward[0]) + 1e-9)
    left0 = np.array([facing0[1], -facing0[0]])  # facing +Z, left is +X
    # Turning left turns the facing from +Z towards +X: a positive angle about +Y.
    out = {
        "speed": float(np.linalg.norm(travel) / max(seconds, 1e-6)),
        "forward_travel": float(travel @ facing0),
        "left_travel": float(travel @ left0),
        "heading_change_deg": float(np.degrees(heading[-1] - heading[0])),
    }
    for side in ("left", "right"):
        wrist = joints[:, J[side + "_wrist"]]
        head = joints[:, J["head"]]
        shoulder = joints[:, J[side + "_shoulder"]]
        out[side + "_raised"] = float(np.mean(wrist[:, 1] > head[:, 1]))
        out[side + "_above_shoulder"] = float(np.mean(wrist[:, 1] > shoulder[:, 1]))
        local = wrist - joints[:, J["pelvis"]]
        out[side + "_sway"] = float(np.std(local[:, 0]) + np.std(local[:, 2]))
    return out


def hit(action, m):
    """The kinematic test of an action, or None when the action has none."""
    walking = m["forward_travel"] / max(m["speed"], 1e-6) > 0  # moves towards its initial facing
    one_hand = {"left": "right", "right": "left"}
    if action == "walk":
        return 0.3 < m["speed"] < 1.9 and abs(m["heading_change_deg"]) < 45 and walking
    if action in ("run", "dash"):
        return m["speed"] >= 1.9
    if action == "walk-turn-left":
        return m["heading_change_deg"] > 30
    if action == "walk-turn-right":
        return m["heading_change_deg"] < -30
    if action == "walk-back":
        return m["forward_travel"] < -0.3
    if action == "walk-left":
        return m["left_travel"] > 0.3
    if action == "walk-right":
        return m["left_travel"] < -0.3
    for side in ("left", "right"):
        other = one_hand[side]
        named_hand_up = (m[side + "_above_shoulder"] > 0.2 and
                         m[side + "_above_shoulder"] > m[other + "_above_shoulder"] + 0.1)
        if action == f"raise-up-{side}-hand":
            return named_hand_up
        if action == f"wave-{side}-hand":
            return named_hand_up and m[side + "_sway"] > m[other + "_sway"]
    if action in ("raise-up-both-hands", "wave-both-hands"):
        return m["left_above_shoulder"] > 0.2 and m["right_above_shoulder"] > 0.2
    return None


def read_split(data, split):
    """A split of a prepared set, read by the module as training reads it, and the labels.tsv action of each clip."""
    dataset = _moddm.Dataset(data, split)
    return dataset, [dataset.labels(i)["content"] for i in range(len(dataset))]


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", default=os.path.join(os.path.dirname(__file__), "..", "models", "default"))
    parser.add_argument("--captions", type=int, default=3, help="held-out captions per action")
    parser.add_argument("--variations", type=int, default=4, help="generations per caption")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--guidance", type=float, default=None)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json")
    args = parser.parse_args(argv)

    test, actions = read_split(args.data, "test")
    by_action = collections.defaultdict(list)
    for clip, action in enumerate(actions):  # mirrored copies (M...) included: their labels swap sides with their motion
        by_action[action].append(clip)
    generator = _moddm.Generator(args.model)
    rng = np.random.default_rng(args.seed)
    rows = {}
    start = time.time()
    for action in sorted(by_action):
        clips = by_action[action]
        real = [hit(action, measures(test.joints(c))) for c in clips]
        if real[0] is None:
            continue
        chosen = rng.choice(len(clips), size=min(args.captions, len(clips)), replace=False)
        generated, captions = [], []
        for k, index in enumerate(chosen):
            caption = test.captions(clips[index])[0]["text"]
            captions.append(caption)
            features = generator.generate(caption, seconds=args.seconds, steps=args.steps, guidance=args.guidance,
                                          seed=args.seed + k, count=args.variations)
            generated += [hit(action, measures(generator.joints(f))) for f in features]
        rows[action] = {"generated_hit_rate": float(np.mean(generated)), "generated": len(generated),
                        "real_hit_rate": float(np.mean(real)), "real": len(real), "captions": captions}
        print(f"{action:22s} generated {rows[action]['generated_hit_rate']:6.1%} of {len(generated):3d}   "
              f"real {rows[action]['real_hit_rate']:6.1%} of {len(real):3d}   e.g. \"{captions[0]}\"", flush=True)
    total = [r["generated_hit_rate"] for r in rows.values()]
    print(f"mean over {len(rows)} actions: generated {np.mean(total):.1%}, "
          f"real {np.mean([r['real_hit_rate'] for r in rows.values()]):.1%}  ({time.time() - start:.0f} s)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
