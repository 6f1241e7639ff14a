"""The eager PyTorch twin (bench/twin.py) samples exactly the tokens of native generation with the shipped model:
same weights, same seed, same op order, the same CPU generator."""
import os
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = os.path.join(ROOT, "models", "default")
sys.path.insert(0, os.path.join(ROOT, "bench"))
import twin  # noqa: E402

SECONDS = 8.0  # 40 tokens: one window


@pytest.fixture(scope="module")
def models(moddm_native):
    return moddm_native.Generator(MODEL), twin.load(MODEL)


def test_weights_load_completely_as_float32(models):
    _, model = models
    tensors = dict(model.state_dict())
    assert len(tensors) == 155
    assert all(t.dtype == torch.float32 for t in tensors.values())


def test_encode_prompt_gives_the_word_ids_the_model_reads(models):
    g, _ = models
    ids = g.encode_prompt("A person walks forward.")  # the unknown "." is left out
    assert [g.vocabulary[i] for i in ids] == ["a", "person", "walks", "forward"]
    assert g.encode_prompt("") == []


@pytest.mark.parametrize("prompt, steps, guidance, truncation, count, seed", [
    ("a person walks forward", 100, None, 1.0, 1, 0),
    ("a person walks forward", 100, 1.0, 1.0, 1, 5),
    ("a man waves with his left hand", 25, None, 1.0, 2, 11),
    ("someone jumps up and down", 25, 1.0, 1.0, 1, 3),
    ("a person bows", 25, 4.0, 0.9, 1, 1234567),
    ("", 25, None, 1.0, 1, 2),  # unconditional: no guidance pass
])
def test_twin_samples_the_native_tokens(models, prompt, steps, guidance, truncation, count, seed):
    g, model = models
    assert len(g.clauses(prompt, SECONDS)) == 1  # one window, one caption
    kwargs = {} if guidance is None else {"guidance": guidance}
    g.generate(prompt, seconds=SECONDS, steps=steps, truncation=truncation, count=count, seed=seed, **kwargs)
    native = g.last_tokens
    config = model.config
    schedule = twin.Schedule(config["denoiser"]["num_codes"], config["denoiser"]["steps"])
    ours = twin.generate_tokens(model, schedule, g.encode_prompt(prompt), twin.tokens_for_seconds(config, SECONDS),
                                count=count, steps=steps, guidance=g.info["sampling"]["guidance"] if guidance is None
                                else guidance, truncation=truncation, seed=seed).numpy()
    assert native.shape == ours.shape == (count, 40)
    np.testing.assert_array_equal(ours, native)
