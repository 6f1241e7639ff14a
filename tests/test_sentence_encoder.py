"""The native sentence encoder (all-MiniLM-L6-v2) against a float64 PyTorch BERT forward of the released float32
weights (model.safetensors of the pinned package, kept in the cache by scripts/fetch_text_encoder.py): sentence
embeddings within 1e-4 of it (cosine >= 0.9999) on 200 sentences, and the last layer's token features. The network
and its files on a tiny random BERT: native/tests/models/test_sentence_encoder.cpp."""
import csv
import io
import json
import os
import sys
import tarfile

import numpy as np
import pytest

torch = pytest.importorskip("torch")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import fetch_text_encoder  # noqa: E402

MODEL = os.environ.get("MODDM_TEXT_ENCODER") or os.path.join(ROOT, "models", "text_encoder")
SHARED_DATA = os.path.join(ROOT, "..", "shared", "data")


def cmu_captions():
    """The CMU x HumanML3D captions, read in place (~/.cache) or from the shared archive, as the native tests do."""
    in_place = os.path.expanduser("~/.cache/cmu-humanml3d/captions.tsv")
    if os.path.exists(in_place):
        with open(in_place, encoding="utf-8") as f:
            text = f.read()
    else:
        archive = os.path.join(SHARED_DATA, "cmu-humanml3d.tar.xz")
        if not os.path.exists(archive):
            pytest.skip(f"CMU data not found in ~/.cache/cmu-humanml3d or {archive}")
        with tarfile.open(archive, "r:xz") as tar:
            text = tar.extractfile("cmu-humanml3d/captions.tsv").read().decode("utf-8")
    return [row["caption"] for row in csv.DictReader(io.StringIO(text), delimiter="\t")]


def sentences():
    """150 distinct CMU captions and 50 hard strings (accents, CJK, emoji, control characters, long runs)."""
    captions = list(dict.fromkeys(cmu_captions()))[:150]
    with open(os.path.join(ROOT, "native", "tests", "text", "wordpiece_hard_strings.json"), encoding="utf-8") as f:
        hard = json.load(f)
    return captions + hard[::5][:50]


class ReferenceBert:
    """Hugging Face's BertModel forward written out in float64: post-LayerNorm layers, erf GELU, token type 0,
    then sentence-transformers' masked mean pooling and L2 normalisation."""

    def __init__(self, source):
        self.w = {k: torch.from_numpy(v.astype(np.float64))
                  for k, v in fetch_text_encoder.read_safetensors(source / "model.safetensors").items()}
        self.config = json.loads((source / "config.json").read_text())

    def linear(self, x, name):
        return x @ self.w[name + ".weight"].T + self.w[name + ".bias"]

    def norm(self, x, name):
        return torch.nn.functional.layer_norm(x, x.shape[-1:], self.w[name + ".weight"], self.w[name + ".bias"],
                                              self.config["layer_norm_eps"])

    def forward(self, ids):
        w, heads = self.w, self.config["num_attention_heads"]
        ids = torch.tensor(ids)
        x = (w["embeddings.word_embeddings.weight"][ids] + w["embeddings.position_embeddings.weight"][:len(ids)] +
             w["embeddings.token_type_embeddings.weight"][0])
        x = self.norm(x, "embeddings.LayerNorm")
        for i in range(self.config["num_hidden_layers"]):
            p = f"encoder.layer.{i}."
            q, k, v = (self.linear(x, p + "attention.self." + n).view(len(ids), heads, -1).transpose(0, 1)
                       for n in ("query", "key", "value"))
            attention = torch.softmax(q @ k.transpose(1, 2) / np.sqrt(q.shape[-1]), -1)
            context = (attention @ v).transpose(0, 1).reshape(len(ids), -1)
            x = self.norm(x + self.linear(context, p + "attention.output.dense"), p + "attention.output.LayerNorm")
            h = torch.nn.functional.gelu(self.linear(x, p + "intermediate.dense"))
            x = self.norm(x + self.linear(h, p + "output.dense"), p + "output.LayerNorm")
        pooled = x.mean(0)
        return x.numpy(), (pooled / pooled.norm()).numpy()


@pytest.fixture(scope="module")
def encoders(moddm_native):
    if not os.path.exists(os.path.join(MODEL, "sentence_encoder.json")):
        pytest.skip(f"no text encoder in {MODEL}: install it with scripts/fetch_text_encoder.py")
    source = fetch_text_encoder.source_dir()
    if not (source / "model.safetensors").exists():
        pytest.skip(f"the released weights are not in {source}: run scripts/fetch_text_encoder.py")
    return moddm_native.SentenceEncoder(MODEL), ReferenceBert(source)


def test_sentence_embeddings_match_the_released_weights(encoders):
    native, reference = encoders
    texts = sentences()
    assert len(texts) == 200
    got = native.encode(texts)
    want = np.stack([reference.forward(native.token_ids(t))[1] for t in texts])
    error = np.abs(got - want).max(axis=1)
    cosine = (got * want).sum(axis=1) / np.linalg.norm(got, axis=1) / np.linalg.norm(want, axis=1)
    print(f"\n200 sentences: max |native - reference| {error.max():.2e}, min cosine {cosine.min():.8f}")
    assert error.max() <= 1e-4, texts[int(error.argmax())]
    assert cosine.min() >= 0.9999
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)


def test_token_features_are_the_last_layer(encoders):
    native, reference = encoders
    text = "A person walks forward, then waves with the right hand."
    features = native.token_features(text)
    want, _ = reference.forward(native.token_ids(text))
    assert features.shape == (len(native.token_ids(text)), native.width)
    # Not normalised: the features reach about 6, and differ from the reference by up to 6e-4 (the float16 embeddings).
    assert np.abs(features - want).max() < 2e-3


def test_long_sentences_are_cut_as_sentence_transformers_cuts_them(encoders):
    native, _ = encoders
    assert native.max_tokens == 256
    assert native.encode(["walk " * 1000]).shape == (1, native.width)
    sys.path.insert(0, str(fetch_text_encoder.python_dir()))
    tokenizers = pytest.importorskip("tokenizers")
    reference = tokenizers.Tokenizer.from_file(os.path.join(MODEL, "tokenizer.json"))
    reference.no_padding()
    reference.enable_truncation(native.max_tokens)
    for text in ["walk " * 1000, "unaffable " * 300, "a, " * 200 + "end", "\u4e2d" * 600, "x" * 5000]:
        assert native.token_ids(text) == reference.encode(text).ids
