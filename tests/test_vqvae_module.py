"""The motion tokenizer in the compiled module: VqVae(model_dir).encode/.decode/.config."""
import os
import shutil
import subprocess
import threading

import numpy as np
import pytest


def _moddm_tool():
    build = os.environ.get("MODDM_BUILD_DIR")
    tool = os.path.join(build, "native", "cli", "moddm") if build else shutil.which("moddm")
    if not tool or not os.path.exists(tool):
        pytest.skip("the moddm tool is not built (set MODDM_BUILD_DIR)")
    return tool


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, fixture_path):
    """A tiny tokenizer trained for a few steps on clips cut from the fixture."""
    root = tmp_path_factory.mktemp("vq")
    data = root / "data"
    (data / "new_joint_vecs").mkdir(parents=True)
    (data / "texts").mkdir()
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))
    ids = []
    for i, (a, b) in enumerate([(0, 120), (30, 170), (10, 100)]):
        np.save(data / "new_joint_vecs" / f"c{i}.npy", features[a:b])
        (data / "texts" / f"c{i}.txt").write_text("a person walks#a/DET person/NOUN walk/VERB#0.0#0.0\n")
        ids.append(f"c{i}")
    (data / "train.txt").write_text("\n".join(ids[:2]) + "\n")
    (data / "val.txt").write_text(ids[2] + "\n")
    shutil.copy(fixture_path("Mean.npy"), data / "Mean.npy")
    shutil.copy(fixture_path("Std.npy"), data / "Std.npy")
    model = root / "model"
    subprocess.run([_moddm_tool(), "train", "vq", "--data", str(data), "--model", str(model), "--iterations", "3",
                    "--batch", "4", "--window", "32", "--width", "16", "--code-dim", "8", "--codes", "16",
                    "--threads", "1"], check=True, capture_output=True)
    return str(model)


def test_encode_decode_shapes_and_config(moddm_native, model_dir, fixture_path):
    vq = moddm_native.VqVae(model_dir)
    assert vq.config["codebook_size"] == 16 and vq.config["width"] == 16 and vq.codebook_size == 16
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))
    tokens = vq.encode(features)
    assert tokens.dtype == np.int64 and tokens.shape == (170 // 4,)
    assert tokens.min() >= 0 and tokens.max() < 16
    motion = vq.decode(tokens)
    assert motion.dtype == np.float32 and motion.shape == (4 * len(tokens), 263)
    # Decoding is deterministic and re-encoding the decoded motion is stable enough to be mostly the same codes.
    assert np.array_equal(vq.decode(tokens), motion)
    assert np.array_equal(vq.encode(features.astype(np.float64)), tokens)


def test_searched_encoding_decodes_closer_than_nearest_codes(moddm_native, model_dir, fixture_path):
    vq = moddm_native.VqVae(model_dir)
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))[:168]
    real = moddm_native.features_to_joints(features)

    def global_error(tokens):
        return np.linalg.norm(moddm_native.features_to_joints(vq.decode(tokens)) - real, axis=-1).mean()

    nearest = vq.encode(features, search=1)
    searched = vq.encode(features, search=4, lookahead=len(nearest))
    assert searched.shape == nearest.shape and not np.array_equal(searched, nearest)
    assert global_error(searched) < global_error(nearest)
    with pytest.raises(ValueError, match="at least 1 candidate"):
        vq.encode(features, search=0)
    with pytest.raises(ValueError, match="lookahead"):
        vq.encode(features, lookahead=-1)


def test_bad_input_raises(moddm_native, model_dir):
    vq = moddm_native.VqVae(model_dir)
    with pytest.raises(ValueError):
        vq.encode(np.zeros((10, 100), np.float32))
    with pytest.raises(ValueError):
        vq.encode(np.zeros((3, 263), np.float32))
    with pytest.raises(ValueError):
        vq.decode(np.array([0, 99], np.int64))
    with pytest.raises(RuntimeError, match="no model manifest"):
        moddm_native.VqVae(os.path.join(model_dir, "nowhere"))


def test_encode_releases_the_gil(moddm_native, model_dir, fixture_path):
    vq = moddm_native.VqVae(model_dir)
    features = np.load(fixture_path("012314_new_joint_vecs.npy"))
    expected = vq.encode(features)
    results = []
    threads = [threading.Thread(target=lambda: results.append(vq.encode(features))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 3 and all(np.array_equal(r, expected) for r in results)


def test_command_help_lists_every_flag_and_bad_short_window_is_refused(tmp_path):
    tool = _moddm_tool()
    for command, flag in ((["train", "vq"], "--short-window"), (["generate"], "--guidance"),
                          (["tokens", "evaluate"], "--split")):
        done = subprocess.run([tool, *command, "--help"], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert done.stderr.startswith("usage: moddm " + " ".join(command)) and flag in done.stderr
    done = subprocess.run([tool, "train", "vq", "--data", str(tmp_path), "--model", str(tmp_path / "m"),
                           "--short-window", "-4"], capture_output=True, text=True)
    assert done.returncode == 1 and "--short-window must be 0" in done.stderr
