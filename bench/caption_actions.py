"""Do people's own sentences get the action they name? Three checks, each model in turn, in one run:

1. CMU validation captions (human-written HumanML3D captions of held-out CMU trials) that name exactly one of
   walking, running, jumping or kicking: the generated motion passes that action's kinematic test. The same test on
   the real clips gives its ceiling, and on the real clips encoded and decoded by the model's tokenizer the ceiling
   of anything its diffusion can generate.
2. Paraphrases nobody trained on (40 prompts: ambles, strides, jogs, dashes, greets with a wave, puts both hands
   up, ...): the motion passes its action family's test; the word report's rewrites are listed.
3. The repertoire report: prompts for what neither corpus holds ("does a cartwheel", "plays the guitar", "rides a
   bicycle") are reported as outside; 50 validation captions of actions the corpora hold are not.

  /usr/bin/python3 bench/caption_actions.py --data MERGED_DIR [--model models/default OTHER ...]
        [--variations 4] [--seed 1] [--paraphrase-seconds 5|auto] [--json out.json]

--paraphrase-seconds auto generates each paraphrase at its length from the text (`seconds="auto"`: the median
length of the training clips near it) instead of 5 s.

MERGED_DIR is `moddm prepare bandai=... cmu=... DIR`. Rates come with 95 % Wilson intervals.
"""
import argparse
import json
import math
import os
import re
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "addon", "moddm"))
import _moddm  # noqa: E402
from action_hit_rate import measures  # noqa: E402
from unseen_actions import foot_heights  # noqa: E402

FPS = _moddm.FPS

FAMILY_WORDS = {
    "walk": r"\b(walk|walks|walking|walked)\b",
    "run": r"\b(run|runs|running|jog|jogs|jogging)\b",
    "jump": r"\b(jump|jumps|jumping|hop|hops|hopping)\b",
    "kick": r"\b(kick|kicks|kicking)\b",
}

PARAPHRASES = {
    "walk": ["a person ambles forward", "someone strides ahead", "a man saunters along", "the woman strolls forward",
             "a person paces forward slowly", "someone marches forward", "a person treads forward carefully",
             "he wanders ahead", "she trudges forward", "a person takes a few steps forward"],
    "run": ["a person jogs forward", "someone dashes ahead", "a man sprints forward", "the woman races forward",
            "a person hurries forward at a run", "someone bolts forward", "a runner jogs ahead",
            "he rushes forward quickly", "she scampers forward", "a person darts ahead on foot"],
    "wave": ["she greets with a wave", "a person greets someone with the right hand",
             "someone says hello with a wave of the hand", "a man waves goodbye", "the person hails a friend, waving",
             "a woman waves at a friend", "someone signals with a wave", "he bids farewell with his hand",
             "a person flaps a hand in greeting", "she waves to say hi"],
    "hands-up": ["puts both hands up", "a person lifts both arms over the head", "someone throws both hands in the air",
                 "a man holds both arms up high", "the woman reaches up with both hands",
                 "a person raises their arms above their head", "someone stretches both hands upward",
                 "he puts his hands up", "she lifts her arms up high", "a person hoists both arms up"],
}

OUTSIDE = ["does a cartwheel", "plays the guitar", "rides a bicycle"]


def path_speed(joints):
    """Mean horizontal speed of the pelvis along its path (m/s): a walk in a circle travels too."""
    root = joints[:, 0][:, [0, 2]]
    return float(np.linalg.norm(np.diff(root, axis=0), axis=1).sum() / max((len(joints) - 1) / FPS, 1e-6))


def passes(family, joints):
    m = measures(joints)
    feet = foot_heights(joints)
    speed = path_speed(joints)
    if family == "walk":
        return 0.3 <= speed < 1.9
    if family == "run":
        return speed >= 1.9
    if family == "jump":  # both feet off the floor together for at least 0.1 s
        airborne = (feet["left"] > 0.08) & (feet["right"] > 0.08)
        return bool(np.convolve(airborne, np.ones(2), "valid").max() >= 2)
    if family == "kick":  # one foot well above the other and above the shin's height
        high, low = max(feet["left"].max(), feet["right"].max()), min(feet["left"].max(), feet["right"].max())
        return bool(high > 0.35 and high > low + 0.15)
    if family == "wave":
        return max(m["left_above_shoulder"], m["right_above_shoulder"]) > 0.2
    if family == "hands-up":
        return m["left_above_shoulder"] > 0.2 and m["right_above_shoulder"] > 0.2
    raise ValueError(family)


def wilson(hits, n):
    if n == 0:
        return float("nan"), float("nan")
    p, z = hits / n, 1.96
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def rate(results):
    hits, n = int(sum(results)), len(results)
    low, high = wilson(hits, n)
    return {"rate": hits / n if n else float("nan"), "n": n, "low": low, "high": high}


def fmt(r):
    return f"{r['rate']:6.1%} of {r['n']:3d} [{r['low']:.0%}, {r['high']:.0%}]"


def family_of(caption):
    named = [f for f, pattern in FAMILY_WORDS.items() if re.search(pattern, caption.lower())]
    return named[0] if len(named) == 1 else None


def validation_items(data):
    """(caption, family, real joints, real features, seconds) of the CMU validation clips' captions naming one
    family, and the distinct captions of the whole validation split by source."""
    val = _moddm.Dataset(data, "val")
    cmu, by_source = [], {"bandai": [], "cmu": []}
    for i in range(len(val)):
        source = "bandai" if val.labels(i)["content"] else "cmu"  # CMU's clips have captions, no labels
        for c in val.captions(i):
            text = c["text"]
            if text not in by_source[source]:
                by_source[source].append(text)
            if source != "cmu":
                continue
            family = family_of(text)
            if family:
                joints = val.joints(i)
                cmu.append((text, family, joints, val.features(i), min(max(len(joints) / FPS, 3.0), 9.6)))
    return cmu, by_source


def in_repertoire_sample(by_source, count, rng):
    """Validation captions of what the corpora hold: CMU ones naming a family, the rest Bandai-Namco's (every
    Bandai-Namco caption names one of its 27 labelled actions)."""
    cmu = [t for t in by_source["cmu"] if family_of(t)]
    cmu = list(rng.choice(cmu, size=min(len(cmu), count // 2), replace=False))
    bandai = list(rng.choice(by_source["bandai"], size=count - len(cmu), replace=False))
    return cmu + bandai


def main(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--model", nargs="+", default=[os.path.join(os.path.dirname(__file__), "..", "models", "default")])
    p.add_argument("--variations", type=int, default=4)
    p.add_argument("--paraphrase-variations", type=int, default=2)
    p.add_argument("--paraphrase-seconds", default="5", help="a duration, or auto: each at its length from the text")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json")
    args = p.parse_args(argv)
    paraphrase_seconds = "auto" if args.paraphrase_seconds == "auto" else float(args.paraphrase_seconds)
    rng = np.random.default_rng(args.seed)
    cmu, by_source = validation_items(args.data)
    sample = in_repertoire_sample(by_source, 50, rng)
    report = {"real": {}, "models": {}}
    for family in FAMILY_WORDS:
        real = [passes(family, joints) for _, f, joints, _, _ in cmu if f == family]
        report["real"][family] = rate(real)
        print(f"real CMU validation clips, {family:5s} {fmt(report['real'][family])}")
    for model in args.model:
        generator = _moddm.Generator(model)
        start = time.time()
        out = {"tokenizer": {}, "cmu": {}, "paraphrases": {}, "rewrites": [], "outside": {},
               "in_repertoire_flagged": []}
        tokenizer = _moddm.VqVae(model)  # nearest-code tokens: what its diffusion was trained on
        for family in FAMILY_WORDS:
            decoded = [generator.joints(np.asarray(tokenizer.decode(tokenizer.encode(features, search=1))))
                       for _, f, _, features, _ in cmu if f == family]
            out["tokenizer"][family] = rate([passes(family, joints) for joints in decoded])
            print(f"{model}: real CMU validation clips through its tokenizer, {family:5s} "
                  f"{fmt(out['tokenizer'][family])}", flush=True)
        per_family = {f: [] for f in FAMILY_WORDS}
        for k, (caption, family, _, _, seconds) in enumerate(cmu):
            features = generator.generate(caption, seconds=seconds, seed=args.seed + k, count=args.variations)
            per_family[family] += [passes(family, generator.joints(f)) for f in features]
        every = sum(per_family.values(), [])
        for family, results in per_family.items():
            out["cmu"][family] = rate(results)
            print(f"{model}: CMU validation captions, {family:5s} {fmt(out['cmu'][family])}", flush=True)
        out["cmu"]["all"] = rate(every)
        print(f"{model}: CMU validation captions, all   {fmt(out['cmu']['all'])}")
        para = []
        for family, prompts in PARAPHRASES.items():
            results = []
            for k, prompt in enumerate(prompts):
                features = generator.generate(prompt, seconds=paraphrase_seconds, seed=args.seed + k,
                                              count=args.paraphrase_variations)
                results += [passes(family, generator.joints(f)) for f in features]
                out["rewrites"] += [f"{m['word']} -> {m['mapped_to'] or '<unk>'}" for m in generator.last_word_mappings]
            out["paraphrases"][family] = rate(results)
            para += results
            print(f"{model}: paraphrases, {family:8s} {fmt(out['paraphrases'][family])}", flush=True)
        out["paraphrases"]["all"] = rate(para)
        print(f"{model}: paraphrases, all      {fmt(out['paraphrases']['all'])}")
        print(f"{model}: words rewritten: {', '.join(out['rewrites']) or 'none'}")
        if generator.info["reads_sentences"]:
            for prompt in OUTSIDE:
                r = generator.coverage(prompt)[0]["repertoire"]
                out["outside"][prompt] = r["outside"]
                print(f"{model}: \"{prompt}\" outside: {r['outside']} (support {r['support']}, similarity "
                      f"{r['similarity']:.2f}; nearest: {r['nearest'][:2]})")
            out["in_repertoire_flagged"] = [t for t in sample if generator.coverage(t)[0]["repertoire"]["outside"]]
            print(f"{model}: in-repertoire validation captions reported outside: {len(out['in_repertoire_flagged'])} "
                  f"of {len(sample)} {out['in_repertoire_flagged']}")
        out["seconds"] = time.time() - start
        print(f"{model}: {out['seconds']:.0f} s")
        report["models"][model] = out
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
