"""Generate one motion file per prompt, headless:

  blender -b -P addon/moddm/batch.py -- --prompts prompts.txt|prompts.csv --out DIR
          [--format bvh|fbx|glb|blend] [--seconds S|auto] [--seed N] [--model DIR] [--steps N] [--guidance G]
          [--no-foot-contacts]

prompts.txt / prompts.csv: see prompt_file.py. A duration of "auto" (flag or column) makes each clause as long
as the training motions near it (a model that reads sentences).
A prompt that cannot be generated is reported and skipped; the exit code is 1 if any failed."""
import os
import sys

if __name__ == "__main__":  # run as a script: import the add-on package from the folder above
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from moddm.batch import main
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []))

import argparse  # noqa: E402
import time  # noqa: E402

import bpy  # noqa: E402

from . import generation  # noqa: E402
from .armature import create_reference_armature  # noqa: E402
from .export import FORMATS, export  # noqa: E402
from .native import ModdmError, Skeleton  # noqa: E402
from .prompt_file import file_name, lengths_from_text, read_prompts  # noqa: E402
from .retarget import RigBinding  # noqa: E402


def run_one(args, model_dir, index, name, prompt, seconds, seed):
    from_text = lengths_from_text(seconds)
    try:
        seconds, seed = (generation.Request.seconds if from_text else float(seconds)), int(seed)
    except ValueError:
        raise ModdmError(f"duration '{seconds}' (a number or auto) or seed '{seed}' is not a number") from None
    request = generation.Request(prompt, seconds, 1, args.guidance, args.steps, seed,
                                 lengths_from_text=from_text).validate()
    features = generation.generate(request, model_dir)[0]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    context = bpy.context
    obj = create_reference_armature(context, mannequin=args.format != "bvh")
    generation.apply_features(context.scene, RigBinding(obj, 'REFERENCE'), features, generation.action_name(prompt),
                              args.foot_contacts)
    path = os.path.join(args.out, file_name(index, name, prompt) + "." + args.format)
    return export(context, obj, path, args.format, Skeleton().fps)


def main(argv):
    parser = argparse.ArgumentParser(prog="blender -b -P addon/moddm/batch.py --", description=__doc__.split("\n")[0])
    parser.add_argument("--prompts", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--format", default="bvh", choices=FORMATS)
    parser.add_argument("--seconds", default="4.0", help="a duration, or auto: each clause as long as the text asks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", default="")
    parser.add_argument("--steps", type=int, default=None, help="default: all of the model's")
    parser.add_argument("--guidance", type=float, default=None, help="default: the model's tuned scale")
    parser.add_argument("--no-foot-contacts", dest="foot_contacts", action="store_false")
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:
        return stop.code
    try:
        jobs = read_prompts(args.prompts, args.seconds, args.seed)
        model_dir = generation.resolve_model_dir(args.model)
        generation.generator(model_dir)
    except ModdmError as error:
        print(f"moddm batch: {error}", file=sys.stderr)
        return 2
    failed, written, started = [], [], time.perf_counter()
    for index, (line, name, prompt, seconds, seed) in enumerate(jobs, start=1):
        begin = time.perf_counter()
        label = f"[{index}/{len(jobs)}] line {line} '{prompt}'"
        try:
            path = run_one(args, model_dir, index, name, prompt, seconds, seed)
        except (ModdmError, RuntimeError) as error:  # RuntimeError: a Blender operator refused
            failed.append((line, prompt, str(error)))
            print(f"{label}: FAILED: {error}", flush=True)
            continue
        written.append(path)
        words = generation.word_report(model_dir)
        print(f"{label}: {path} ({time.perf_counter() - begin:.1f} s){'; ' + words if words else ''}", flush=True)
    print(f"moddm batch: {len(written)} written, {len(failed)} failed, {time.perf_counter() - started:.1f} s "
          f"-> {args.out}")
    for line, prompt, error in failed:
        print(f"  failed: line {line} '{prompt}': {error}")
    return 1 if failed else 0
