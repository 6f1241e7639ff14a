"""The coverage report of the shipped model (models/default, Bandai-Namco v3), whose diffusion.json carries the
training-caption count of every vocabulary word (added by `moddm model export --word-counts-from`)."""
import os

import pytest

MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "models", "default")


@pytest.fixture(scope="module")
def shipped(moddm_native):
    if not os.path.exists(os.path.join(MODEL, "diffusion.json")):
        pytest.skip(f"no shipped model at {MODEL}")
    return moddm_native.Generator(MODEL)


def _action(g, prompt):
    [clause] = g.coverage(prompt)
    [word] = [w for w in clause["words"] if w["action"]]
    return word


def test_counts_are_stored(shipped):
    counts = shipped.word_counts
    assert counts["captions"] == 12840  # the model's training summary: train_captions
    assert counts["words"]["walks"] > 1000


def test_warning_for_cartwheel_note_for_rare_nothing_for_walks(shipped):
    cartwheel = _action(shipped, "someone does a cartwheel")
    assert cartwheel["severity"] == "warning", cartwheel
    assert cartwheel["message"] == ("'cartwheel' never appears in this model's training captions; "
                                    "the result will not be a cartwheel")
    # The Bandai-Namco captions have no sitting at all: for this model "sits" is unseen, so it warns; its rare
    # action words are the kicks (4 captions of 12,840).
    sits = _action(shipped, "a person sits down")
    assert sits["word"] == "sits" and sits["level"] == "unseen" and sits["severity"] == "warning", sits
    kicks = _action(shipped, "kicks with the right leg")
    assert kicks["word"] == "kicks" and kicks["level"] == "rare" and kicks["severity"] == "note", kicks
    walks = _action(shipped, "a person walks forward")
    assert walks["level"] == "common" and walks["severity"] == ""
    [clause] = shipped.coverage("a person walks forward")
    assert not [w for w in clause["words"] if w["message"]]


def test_real_prompts_of_issue_15(shipped):
    [clause] = shipped.coverage("a person jumps up and down")
    by_word = {w["word"]: w for w in clause["words"]}
    assert by_word["jumps"]["severity"] == "warning" and by_word["jumps"]["read_as"] == "<unk>"
    assert by_word["down"]["read_as"] == "<unk>"  # a direction, never "gloomy"
    [clause] = shipped.coverage("kicks with the right leg")
    assert {w["word"]: w for w in clause["words"]}["leg"]["read_as"] == "<unk>"  # never "stage"
    assert [m["mapped_to"] for m in shipped.word_mappings("a person strolls")] == ["walks"]
