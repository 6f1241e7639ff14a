"""The native Generator: a tiny model trained here with the `moddm` CLI on synthetic data, then sampled."""
import os
import subprocess

import numpy as np
import pytest

WORDS = ["walks", "jumps"]


def _moddm_binary():
    build = os.environ.get("MODDM_BUILD_DIR")
    path = os.path.join(build, "native", "cli", "moddm") if build else None
    if not path or not os.path.exists(path):
        pytest.skip("set MODDM_BUILD_DIR to a build with the moddm CLI (ctest does)")
    return path


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    moddm = _moddm_binary()
    root = tmp_path_factory.mktemp("generator")
    data, model = root / "data", root / "model"
    (data / "new_joint_vecs").mkdir(parents=True)
    (data / "texts").mkdir()
    rng = np.random.default_rng(0)
    ids = []
    for i in range(16):
        frames = 48 + 4 * (i % 4)
        f = (np.sin(np.arange(frames)[:, None] * 0.2 * (1 + i % 2)) + 0.05 * rng.standard_normal((frames, 263)))
        np.save(data / "new_joint_vecs" / f"c{i}.npy", f.astype(np.float32))
        # Two captions per clip, and one clip also "sits": in the 12 training clips "walks" is in 12 captions
        # (common), "sits" in one (rare), "cartwheel" in none (see test_coverage_report).
        lines = [f"a person {WORDS[i % 2]} forward", f"the person {WORDS[i % 2]}"] + (["a man sits"] if i == 0 else [])
        (data / "texts" / f"c{i}.txt").write_text("".join(f"{line}#a/DET#0.0#0.0\n" for line in lines))
        ids.append(f"c{i}")
    (data / "train.txt").write_text("\n".join(ids[:12]) + "\n")
    (data / "val.txt").write_text("\n".join(ids[12:]) + "\n")
    np.save(data / "Mean.npy", np.zeros(263, np.float32))
    np.save(data / "Std.npy", np.ones(263, np.float32))
    common = ["--data", str(data), "--model", str(model), "--batch", "8"]
    subprocess.run([moddm, "train", "vq", *common, "--iterations", "2", "--width", "16", "--code-dim", "8",
                    "--codes", "16", "--val-every", "2", "--window", "32"], check=True, capture_output=True)
    subprocess.run([moddm, "train", "diffusion", *common, "--iterations", "10", "--width", "32", "--layers", "1",
                    "--heads", "2", "--text-width", "32", "--text-layers", "1", "--steps", "20", "--val-every", "10",
                    "--val-samples", "16"], check=True, capture_output=True)
    return str(model)


def test_generate_shapes_info_and_vocabulary(moddm_native, model_dir):
    g = moddm_native.Generator(model_dir)
    out = g.generate("a person jumps forward", seconds=2.4, steps=5, seed=3, count=2)
    assert out.dtype == np.float32 and out.shape == (2, 48, 263)
    assert np.isfinite(out).all()
    assert "jumps" in g.vocabulary
    info = g.info
    assert info["fps"] == 20 and info["steps"] == 20
    assert info["limits"]["window_seconds"] == pytest.approx(9.8)
    assert info["limits"]["max_seconds"] == pytest.approx(600.0)
    assert info["training"]["step"] == 10
    joints = g.joints(out[0])
    assert joints.shape == (48, 22, 3)


def test_same_seed_same_motion_and_unconditional(moddm_native, model_dir):
    g = moddm_native.Generator(model_dir)
    a = g.generate("a person walks forward", seconds=3.0, steps=4, seed=9)
    b = g.generate("a person walks forward", seconds=3.0, steps=4, seed=9)
    np.testing.assert_array_equal(a, b)
    assert g.generate("", seconds=2.0, steps=4).shape == (1, 40, 263)


def test_tuned_sampling_defaults_travel_with_the_exported_model(moddm_native, model_dir, tmp_path):
    assert moddm_native.Generator(model_dir).info["sampling"] == {"guidance": 4.0, "truncation": 1.0}
    tuned = tmp_path / "tuned"
    subprocess.run([_moddm_binary(), "model", "export", "--model", model_dir, "--out", str(tuned), "--guidance", "2",
                    "--truncation", "0.9"], check=True, capture_output=True)
    g = moddm_native.Generator(str(tuned))
    assert g.info["sampling"] == {"guidance": 2.0, "truncation": 0.9}
    default = g.generate("a person walks forward", seconds=3.0, steps=5, seed=4)
    np.testing.assert_array_equal(default, g.generate("a person walks forward", seconds=3.0, steps=5, seed=4, guidance=2,
                                                      truncation=0.9))
    assert not np.array_equal(default, g.generate("a person walks forward", seconds=3.0, steps=5, seed=4, guidance=4,
                                                  truncation=1.0))
    bad = subprocess.run([_moddm_binary(), "model", "export", "--model", model_dir, "--out", str(tmp_path / "bad"),
                          "--truncation", "1.5"], capture_output=True, text=True)
    assert bad.returncode != 0 and "truncation must be in (0, 1]" in bad.stderr


def test_progress_cancel_and_word_mappings(moddm_native, model_dir):
    g = moddm_native.Generator(model_dir)
    seen = []
    g.generate("a person hops forward", seconds=2.0, steps=4, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert [m["word"] for m in g.last_word_mappings] == ["hops"]
    with pytest.raises(moddm_native.Cancelled):
        g.generate("a person walks", seconds=2.0, steps=4, progress=lambda done, total: done < 2)


def test_coverage_report(moddm_native, model_dir, tmp_path):
    g = moddm_native.Generator(model_dir)
    counts = g.word_counts
    assert counts["captions"] == 25 and counts["source"] == "moddm train diffusion"
    assert counts["words"]["walks"] == 12 and counts["words"]["sits"] == 1 and "cartwheel" not in counts["words"]

    def action(prompt):
        [clause] = g.coverage(prompt)
        [word] = [w for w in clause["words"] if w["action"]]
        return word

    cartwheel = action("someone does a cartwheel")
    assert cartwheel["word"] == "cartwheel" and cartwheel["level"] == "unseen" and cartwheel["severity"] == "warning"
    assert cartwheel["message"] == ("'cartwheel' never appears in this model's training captions; "
                                    "the result will not be a cartwheel")
    sits = action("a person sits")
    assert sits["level"] == "rare" and sits["severity"] == "note" and sits["captions"] == 1
    walks = action("a person walks forward")
    assert walks["level"] == "common" and walks["severity"] == "" and walks["message"] == ""
    # A generation reports per clause.
    g.generate("a person walks forward, then does a cartwheel", seconds=4.0, steps=2)
    first, second = g.last_coverage
    assert not [w for w in first["words"] if w["message"]]
    assert [w["word"] for w in second["words"] if w["severity"] == "warning"] == ["cartwheel"]
    # `model export --word-counts-from` stores the same counts from the data's train split.
    moddm = _moddm_binary()
    data = os.path.join(os.path.dirname(model_dir), "data")
    out = tmp_path / "exported"
    subprocess.run([moddm, "model", "export", "--model", model_dir, "--out", str(out), "--word-counts-from", data],
                   check=True, capture_output=True)
    exported = moddm_native.Generator(str(out)).word_counts
    assert exported["captions"] == 25 and exported["words"] == counts["words"]
    assert "--word-counts-from" in exported["source"]


def test_punctuation_reads_like_no_punctuation(moddm_native, model_dir):
    g = moddm_native.Generator(model_dir)
    plain = g.generate("a person walks forward", seconds=2.0, steps=3, seed=5)
    dotted = g.generate("A person walks forward.", seconds=2.0, steps=3, seed=5)
    assert g.last_word_mappings == []
    np.testing.assert_array_equal(plain, dotted)


def test_bad_input(moddm_native, model_dir, tmp_path):
    g = moddm_native.Generator(model_dir)
    with pytest.raises(ValueError, match="outside what one request supports"):
        g.generate("a person walks", seconds=601.0)
    with pytest.raises(ValueError, match="shorter than the 10 this model generates"):
        g.generate("a person walks", seconds=1.0)
    with pytest.raises(TypeError):
        g.generate("a person walks", 3.0)  # everything after the prompt is a keyword
    with pytest.raises(ValueError, match="263"):
        g.generate("a person walks", seconds=3.0, before=np.zeros((20, 7), np.float32))
    with pytest.raises(ValueError):
        g.generate("a person walks", seconds=3.0, steps=500)
    with pytest.raises(RuntimeError):
        moddm_native.Generator(str(tmp_path / "missing"))


def test_timeline_of_clauses_continuation_and_inbetweening(moddm_native, model_dir):
    g = moddm_native.Generator(model_dir)
    assert g.clauses("a person walks forward, then jumps", 4.0) == [("a person walks forward", 2.0),
                                                                    ("a person jumps", 2.0)]
    chained = g.generate("a person walks forward, then jumps", seconds=12.0, steps=4, seed=1)
    assert chained.shape == (1, 240, 263)
    plan = g.last_plan
    assert [(s["prompt"], s["first_frame"], s["frames"]) for s in plan["segments"]] == [
        ("a person walks forward", 0, 120), ("a person jumps", 120, 120)]
    assert plan["new_frames"] == (0, 240)
    np.testing.assert_array_equal(chained, g.generate("a person walks forward, then jumps", seconds=12.0, steps=4,
                                                      seed=1))
    segments = g.generate(segments=[("a person walks forward", 2.0), ("a person jumps", 3.0)], steps=4)
    assert segments.shape == (1, 100, 263)

    clip = chained[0, :80]
    continued = g.generate("a person jumps", seconds=2.0, before=clip, steps=4, count=2)
    assert continued.shape == (2, 120, 263)
    assert g.last_plan["new_frames"] == (80, 120) and g.last_plan["before_frames"] == 80
    # The given part's tokens are kept in every variation; the new part is sampled for each.
    tokens = g.last_tokens
    assert tokens.shape == (2, 30)
    np.testing.assert_array_equal(tokens[0, :20], tokens[1, :20])
    between = g.generate("a person walks", seconds=2.0, before=clip[:42], after=clip[40:], steps=4)
    assert g.last_plan["before_frames"] == 40 and g.last_plan["after_frames"] == 40
    assert between.shape == (1, 120, 263) and g.last_plan["new_frames"] == (40, 80)


def test_thread_settings_change_speed_not_results(moddm_native):
    """Generation's cores are a process setting made when a Generator is built; the shipped model's tokens are the
    same whichever split of the cores runs them (BLAS threads divide a matrix product's rows and columns, not its
    sums)."""
    shipped = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "default")
    tokens = []
    for threads in (1, 2, 0):
        g = moddm_native.Generator(shipped, threads=threads)
        g.generate("a person walks forward then waves", seconds=4.0, steps=10, seed=5, count=2)
        tokens.append(np.asarray(g.last_tokens))
    assert all(np.array_equal(tokens[0], t) for t in tokens[1:])
    with pytest.raises(ValueError, match="threads is how many cores"):
        moddm_native.Generator(shipped, threads=-1)
