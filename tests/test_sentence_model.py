"""The shipped model that reads sentences (models/v4, with the sentence encoder of models/text_encoder): it reads
every word as written, reports per clause what is outside what it was trained on with the nearest things it can do,
and generates deterministically for a seed."""
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
V4 = os.path.join(ROOT, "models", "v4")


@pytest.fixture(scope="module")
def v4(moddm_native):
    if not os.path.isfile(os.path.join(ROOT, "models", "text_encoder", "sentence_encoder.json")):
        pytest.fail("models/text_encoder is missing: scripts/test.sh installs it (scripts/fetch_text_encoder.py)")
    return moddm_native.Generator(V4)


def test_reads_every_word_and_generates_deterministically(moddm_native, v4):
    assert v4.info["reads_sentences"]
    assert v4.info["config"]["sentence_condition"]["encoder"]["model"] == "sentence-transformers/all-MiniLM-L6-v2"
    first = v4.generate("she greets a friend with a cheerful wave", seconds=4, seed=3)
    assert first.shape == (1, 80, 263)
    assert v4.last_word_mappings == []
    np.testing.assert_array_equal(first, v4.generate("she greets a friend with a cheerful wave", seconds=4, seed=3))
    encoder = moddm_native.SentenceEncoder(os.path.join(ROOT, "models", "text_encoder"))
    assert v4.sentence_token_ids("she greets a friend") == encoder.token_ids("she greets a friend")
    assert encoder.tokenize("greets") == ["greet", "##s"]


def test_reports_what_it_was_not_trained_on_per_clause(v4):
    v4.generate("a person walks forward, then rides a bicycle", seconds=6, seed=1)
    walk, bicycle = v4.last_coverage
    assert not walk["repertoire"]["outside"] and walk["repertoire"]["message"] == ""
    assert bicycle["repertoire"]["outside"]
    assert bicycle["repertoire"]["severity"] == "warning"
    assert "is outside what this model knows" in bicycle["repertoire"]["message"]
    assert len(bicycle["repertoire"]["nearest"]) == 3
    for prompt in ("does a cartwheel", "plays the guitar"):
        [clause] = v4.coverage(prompt)
        assert clause["repertoire"]["outside"], clause
    for prompt in ("a person jogs forward", "someone waves with the left hand", "a man walks backwards"):
        [clause] = v4.coverage(prompt)
        assert not clause["repertoire"]["outside"], clause


def test_a_run_longer_than_its_training_clips_is_sampled_in_pieces_when_asked(v4):
    [run] = v4.coverage("a person jogs forward")
    assert 2.0 < run["repertoire"]["clip_seconds"] < 5.0, run["repertoire"]
    v4.generate("a person jogs forward", seconds=5, seed=1, steps=5, pieces=True)
    [segment] = v4.last_plan["segments"]
    assert 0 < segment["piece_frames"] < segment["frames"] == 100, segment
    assert segment["piece_frames"] == 4 * round(run["repertoire"]["clip_seconds"] * 5)
    v4.generate("a person jogs forward", seconds=5, seed=1, steps=5)
    assert v4.last_plan["segments"][0]["piece_frames"] == 0, "pieces are asked for"
    [wave] = v4.coverage("a woman waves at a friend")
    v4.generate("a woman waves at a friend", seconds=5, seed=1, steps=5, pieces=True)
    assert wave["repertoire"]["clip_seconds"] > 5.0 and v4.last_plan["segments"][0]["piece_frames"] == 0


def test_lengths_from_the_text_are_those_of_the_training_clips_near_each_clause(v4):
    [run] = v4.coverage("a person jogs forward")
    [wave] = v4.coverage("a woman waves at a friend")
    prompt = "a person jogs forward, then a woman waves at a friend and then rides a bicycle"
    parts = v4.clauses(prompt, "auto")
    assert [seconds for _, seconds in parts] == pytest.approx(
        [run["repertoire"]["clip_seconds"], wave["repertoire"]["clip_seconds"], 2.0]), parts  # the bicycle: 6 s / 3
    features = v4.generate(prompt, seconds="auto", seed=1, steps=5)
    assert features.shape[1] == sum(segment["frames"] for segment in v4.last_plan["segments"])
    assert [segment["frames"] / 20 for segment in v4.last_plan["segments"]] == pytest.approx([s for _, s in parts])
    assert [s for _, s in v4.clauses(prompt, 9.0)] == pytest.approx([3.0, 3.0, 3.0])
    with pytest.raises(ValueError, match="auto"):
        v4.generate("a person jogs forward", seconds="long")


def test_lengths_from_the_text_need_a_model_that_reads_sentences(moddm_native):
    v3 = moddm_native.Generator(os.path.join(ROOT, "models", "default"))
    with pytest.raises(ValueError, match="give the length in seconds instead"):
        v3.generate("a person jogs forward", seconds="auto", steps=2)
