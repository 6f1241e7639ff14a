"""Batch generation: three prompts, one invalid -> two files, the third reported, non-zero exit."""
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from harness import MODEL_DIR, SOURCE_DIR, Suite, blender_command, have_generator  # noqa: E402

BATCH = os.path.join(SOURCE_DIR, "addon", "moddm", "batch.py")


def run_batch(*args):
    result = subprocess.run(blender_command(*args, script=BATCH), capture_output=True, text=True, timeout=600)
    print("\n".join("  | " + line for line in result.stdout.splitlines() if "moddm" in line or "[" in line))
    return result


def test_three_prompts_one_invalid():
    folder = tempfile.mkdtemp(prefix="moddm_batch_")
    prompts = os.path.join(folder, "prompts.csv")
    with open(prompts, "w") as f:
        f.write("prompt,seconds,seed\n"
                "a person walks forward,3.2,1\n"
                "a person waves with the right hand,700,2\n"  # over the model's 600 s
                "a person jumps up,2.4,3\n")
    out = os.path.join(folder, "out")
    result = run_batch("--prompts", prompts, "--out", out, "--format", "bvh", "--steps", "10", "--model", MODEL_DIR)
    assert result.returncode == 1, (result.returncode, result.stderr[-2000:])
    files = sorted(os.listdir(out))
    assert len(files) == 2 and all(f.endswith(".bvh") for f in files), files
    assert "2 written, 1 failed" in result.stdout
    assert "line 3 'a person waves with the right hand'" in result.stdout and "longer than" in result.stdout
    for name, seconds in zip(files, (3.2, 2.4)):  # whole numbers of 4-frame tokens
        text = open(os.path.join(out, name)).read()
        assert f"Frames: {round(seconds * 20)}\n" in text and "Frame Time: 0.050000" in text, name


def test_empty_prompt_is_unconditional_with_a_warning():
    """One policy with the CLI and the panel: an empty prompt generates unconditionally and says so."""
    folder = tempfile.mkdtemp(prefix="moddm_batch_empty_")
    prompts = os.path.join(folder, "prompts.csv")
    with open(prompts, "w") as f:
        f.write("prompt,seconds,seed\n,2.4,4\n")
    out = os.path.join(folder, "out")
    result = run_batch("--prompts", prompts, "--out", out, "--format", "bvh", "--steps", "10", "--model", MODEL_DIR)
    assert result.returncode == 0, (result.returncode, result.stdout[-2000:], result.stderr[-2000:])
    [name] = os.listdir(out)
    assert name == "001_motion.bvh", name  # prompt_file.file_name for a prompt without words
    assert "the prompt is empty, so the motion is unconditional" in result.stdout, result.stdout[-2000:]


def test_lengths_from_the_text():
    """--seconds auto with a model that reads sentences: each prompt as long as the training motions near it; a row
    with its own duration keeps it; a model with its own vocabulary says what to give instead."""
    v4 = os.path.join(SOURCE_DIR, "models", "v4")
    folder = tempfile.mkdtemp(prefix="moddm_batch_auto_")
    prompts = os.path.join(folder, "prompts.csv")
    with open(prompts, "w") as f:
        f.write("prompt,seconds,seed\n"
                "a person jogs forward,,1\n"
                "a woman waves at a friend,,2\n"
                "a person walks forward,2.4,3\n")
    out = os.path.join(folder, "out")
    result = run_batch("--prompts", prompts, "--out", out, "--seconds", "auto", "--steps", "5", "--model", v4)
    assert result.returncode == 0, (result.returncode, result.stdout[-2000:], result.stderr[-2000:])
    frames = [int(open(os.path.join(out, name)).read().split("Frames: ")[1].split()[0]) for name in sorted(os.listdir(out))]
    assert 40 <= frames[0] <= 100 and frames[1] > 100 and frames[2] == 48, frames  # a jog ~3 s, a wave ~7 s
    v3 = run_batch("--prompts", prompts, "--out", os.path.join(folder, "v3"), "--seconds", "auto", "--steps", "5",
                   "--model", MODEL_DIR)
    assert v3.returncode == 1 and "give the length in seconds instead" in v3.stdout + v3.stderr, v3.stdout[-2000:]


def test_missing_prompt_file():
    result = run_batch("--prompts", "/nonexistent/prompts.txt", "--out", tempfile.mkdtemp())
    assert result.returncode != 0 and "no prompt file" in result.stderr + result.stdout, result.stderr


def test_no_model():
    prompts = os.path.join(tempfile.mkdtemp(), "prompts.txt")
    with open(prompts, "w") as f:
        f.write("a person walks\n")
    result = run_batch("--prompts", prompts, "--out", tempfile.mkdtemp(), "--model", "/nonexistent/model")
    assert result.returncode == 2 and "no model directory at '/nonexistent/model'" in result.stderr, result.stderr


suite = Suite("test_batch")
suite.run(test_missing_prompt_file)
suite.run(test_no_model)
if have_generator():
    suite.run(test_three_prompts_one_invalid)
    suite.run(test_empty_prompt_is_unconditional_with_a_warning)
    suite.run(test_lengths_from_the_text)
else:
    suite.skip(test_lengths_from_the_text, "needs the trained models and the _moddm module")
    suite.skip(test_empty_prompt_is_unconditional_with_a_warning, "needs the trained model and the _moddm module")
    suite.skip(test_three_prompts_one_invalid,
               f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
suite.finish()
