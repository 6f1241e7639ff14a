"""Text -> motion features through the native Generator, and features -> keyed action; no UI here, so the
operators and the batch script call the same functions."""
import math
import os
import threading
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from . import native
from .keying import key_joints
from .native import ModdmError

_generators = {}
_generating = threading.Lock()  # one native Generator is not for concurrent use
_loading = threading.Lock()  # a model loads once, whichever thread asks first
_preloading = {}  # model_dir -> the thread that loads it


def default_model_dir():
    """A models/ folder packaged next to the add-on, else the repository's shipped model."""
    here = os.path.dirname(os.path.realpath(__file__))
    candidates = [os.path.join(here, "models", "default"), os.path.join(here, "..", "..", "models", "default")]
    for candidate in candidates:
        if os.path.isdir(candidate):
            return os.path.normpath(candidate)
    return os.path.normpath(candidates[-1])


def resolve_model_dir(preferred=""):
    path = os.path.normpath(os.path.abspath(os.path.expanduser(preferred))) if preferred else default_model_dir()
    if not os.path.isdir(path):
        raise ModdmError(f"no model directory at '{path}': train a model (see docs) or set the model "
                         "directory in the moddm add-on preferences")
    return path


def generator(model_dir):
    """The native Generator for model_dir, loaded once and reused."""
    cls = native.require("Generator")
    with _loading:
        if model_dir not in _generators:
            try:
                _generators[model_dir] = cls(model_dir)
            except (RuntimeError, ValueError) as error:
                raise ModdmError(f"could not load the model in '{model_dir}': {error}") from None
    return _generators[model_dir]


def _load_quietly(model_dir):
    try:
        generator(model_dir)
    except ModdmError:
        pass  # reported by the generation that needs the model


def preload(model_dir):
    """Start loading the model on a thread (the load releases the GIL), so that checking a request against its
    limits before a generation starts seldom has to wait."""
    if model_dir in _generators or model_dir in _preloading:
        return
    _preloading[model_dir] = threading.Thread(target=_load_quietly, args=(model_dir,), daemon=True)
    _preloading[model_dir].start()


def preloading(model_dir):
    """Whether preload(model_dir) is still loading."""
    thread = _preloading.get(model_dir)
    return thread is not None and thread.is_alive()


def _float_or_none(value):
    return None if value is None else float(value)


def _limits_of(model):
    info = model.info
    return dict(info["limits"], fps=int(info["fps"]), steps=int(info["steps"]),
                reads_sentences=bool(info["reads_sentences"]))


def limits(model_dir):
    """The model's limits: gen.info['limits'] (min_seconds, max_seconds (whole timeline), window_seconds (one
    sampling window), context_seconds, min_tokens, max_tokens, frames_per_token) with fps, steps (its diffusion
    steps T), max_words (what the text encoder reads of one caption) and reads_sentences (whether it can tell
    a clause's length from the text)."""
    return _limits_of(generator(model_dir))


def sampling_defaults(model_dir):
    """The sampling settings the model was tuned with (guidance, truncation)."""
    return dict(generator(model_dir).info.get("sampling", {}))


def lengths_from_text(asked, limits):
    """Whether clauses take their lengths from the text: asked for, and the model (its limits, None while not
    loaded) reads sentences; a setting left on from such a model does not hold for another."""
    return bool(asked and limits is not None and limits["reads_sentences"])


# Durations are float properties: 9.8 s is stored as 9.800000190734863.
_TOLERANCE = 1e-4


def _tokens(seconds, limits):
    """Tokens of a duration, rounded half away from zero like the model's tokens_for_seconds."""
    return max(1, math.floor(seconds * limits["fps"] / limits["frames_per_token"] + 0.5))


@dataclass
class Request:
    prompt: str
    seconds: float = 4.0
    variations: int = 1
    guidance: Optional[float] = None  # None: the model's tuned default
    steps: Optional[int] = None  # None: all of the model's diffusion steps
    seed: int = 0
    truncation: Optional[float] = None  # None: the model's tuned default
    segments: Optional[List[Tuple[str, float]]] = None  # [(caption, seconds)] instead of prompt and seconds
    # Each clause as long as the training motions near it (a model that reads sentences; seconds="auto" of the
    # module, where a clause outside its repertoire gets a share of 6 s); `seconds` is then not used.
    lengths_from_text: bool = False

    @property
    def total_seconds(self):
        return sum(s for _, s in self.segments) if self.segments else self.seconds

    @property
    def label(self):
        """A name for what is generated: the prompt ('unconditional' when empty), or the segments' captions joined
        by 'then'."""
        if self.segments:
            return ", then ".join(c for c, _ in self.segments)
        return (self.prompt or "").strip() or "unconditional"

    def validate(self, limits=None, context_seconds=0.0):
        """The request with a stripped prompt, or a ModdmError saying what is wrong. limits: the model's
        (generation.limits); without them only the model itself checks the duration. context_seconds: motion
        given around the new part (continuing or in-betweening), which counts towards the longest timeline and
        lets the new part be shorter than the shortest motion."""
        prompt = (self.prompt or "").strip()
        segments = None
        if self.segments:
            segments = []
            if self.lengths_from_text:
                raise ModdmError("segments have their own lengths: turn off the length from the text or the segments")
            for i, (caption, seconds) in enumerate(self.segments, start=1):
                caption = (caption or "").strip()
                if not caption:
                    raise ModdmError(f"segment {i} has no caption: describe its motion or remove the row")
                if not seconds > 0.0:
                    raise ModdmError(f"segment {i} ('{caption}') needs a positive duration (got {seconds} s)")
                segments.append((caption, float(seconds)))
        seconds = sum(s for _, s in segments) if segments else self.seconds
        if not (seconds > 0.0):
            raise ModdmError(f"the duration must be positive (got {seconds} s)")
        if self.variations < 1:
            raise ModdmError("ask for at least one variation")
        if self.steps is not None and self.steps < 1:
            raise ModdmError("use at least one diffusion step (or none given: all of the model's)")
        if limits is not None and self.lengths_from_text and not limits["reads_sentences"]:
            raise ModdmError("this model does not read sentences, so it cannot tell a length from the text; give the "
                             "length in seconds instead")
        if limits is not None and not self.lengths_from_text:  # lengths from the text: the model checks them
            longest = float(limits["max_seconds"])
            if seconds + context_seconds > longest + _TOLERANCE:
                what = "with the motion around it " if context_seconds > 0.0 else ""
                raise ModdmError(f"the duration {seconds + context_seconds:.1f} s {what}is longer than the "
                                 f"model's {longest:g} s")
            # Counted in whole tokens as the model counts them; the message is the command line's.
            tokens = sum(_tokens(s, limits) for _, s in segments) if segments else _tokens(seconds, limits)
            if context_seconds <= 0.0 and tokens < limits["min_tokens"]:
                raise ModdmError(f"the motion would be {tokens} tokens long, shorter than the {limits['min_tokens']} "
                                 "this model generates at least; ask for a longer duration")
            if self.steps is not None and self.steps > limits["steps"]:
                raise ModdmError(f"sampling steps must be between 1 and the model's {limits['steps']} diffusion "
                                 f"steps, got {self.steps}")
        if self.guidance is not None and self.guidance < 0.0:
            raise ModdmError("the guidance scale cannot be negative")
        if self.truncation is not None and not 0.0 < self.truncation <= 1.0:
            raise ModdmError(f"the truncation must be in (0, 1] (got {self.truncation})")
        return Request(prompt, float(self.seconds), int(self.variations), _float_or_none(self.guidance),
                       None if self.steps is None else int(self.steps), int(self.seed),
                       _float_or_none(self.truncation), segments, bool(self.lengths_from_text))


def generate(request, model_dir, progress=None, before=None, after=None, plan=None):
    """Features (variations, frames, 263) of the whole timeline. before / after: (frames, 263) features the new
    motion continues / leads into. plan: a dict that receives the generator's last_plan. progress(done, total)
    -> bool; False cancels (ModdmError)."""
    callback = progress if progress is not None else (lambda done, total: True)
    with _generating:
        model = generator(model_dir)
        context = sum(len(f) for f in (before, after) if f is not None) / float(native.require("FPS"))
        request = request.validate(_limits_of(model), context)
        if request.segments:
            kwargs = dict(segments=request.segments)
        else:
            kwargs = dict(seconds="auto" if request.lengths_from_text else request.seconds)
        if before is not None:
            kwargs["before"] = np.ascontiguousarray(before, dtype=np.float32)
        if after is not None:
            kwargs["after"] = np.ascontiguousarray(after, dtype=np.float32)
        try:
            features = model.generate(request.prompt if not request.segments else "", steps=request.steps,
                                      guidance=request.guidance, seed=request.seed, count=request.variations,
                                      truncation=request.truncation, progress=callback, **kwargs)
        except (RuntimeError, ValueError) as error:
            raise ModdmError(f"generation failed: {error}") from None
        if plan is not None:
            plan.clear()
            plan.update(model.last_plan)
    return np.asarray(features, dtype=np.float32)


def clauses(model_dir, prompt, seconds):
    """How the model splits a prompt into (caption, seconds) segments, seconds a duration or "auto" (each clause
    as long as the text asks), or None while the model is not loaded or busy (the panel must not wait for
    either)."""
    model = _generators.get(model_dir)
    if model is None or not _generating.acquire(blocking=False):
        return None
    try:
        return [(str(c), float(s)) for c, s in model.clauses(prompt, seconds if seconds == "auto" else float(seconds))]
    except (RuntimeError, ValueError):
        return None
    finally:
        _generating.release()


def loaded_limits(model_dir):
    """The model's limits (as limits()) if it is loaded already, else None (for drawing)."""
    model = _generators.get(model_dir)
    return None if model is None else _limits_of(model)


def word_report(model_dir):
    """How the last prompt's words outside the model's vocabulary were read, whether it was empty (unconditional),
    the captions cut to what the text encoder reads, then what the model never or rarely saw in training (the coverage report: "warning: 'cartwheel'
    never appears in this model's training captions; ..."); "" when all were known, common and read whole."""
    model = generator(model_dir)
    mappings = getattr(model, "last_word_mappings", [])
    words = [f"'{m['word']}' as '{m['mapped_to']}'" if m["mapped_to"] not in ("", "<unk>") else f"'{m['word']}' unknown"
             for m in mappings]
    parts = [f"words read: {', '.join(words)}"] if words else []
    segments = (model.last_plan or {}).get("segments", [])
    if any(not segment["prompt"].strip() for segment in segments):
        parts.append("warning: the prompt is empty, so the motion is unconditional (whatever the model makes without "
                     "text); describe the motion to guide it")
    parts += _cut_captions(model)
    for clause in getattr(model, "last_coverage", []):
        parts += [f"{w['severity']}: {w['message']}" for w in clause["words"] if w["message"]]
        repertoire = clause.get("repertoire")
        if repertoire and repertoire["message"]:
            parts.append(f"{repertoire['severity']}: {repertoire['message']}")
    return "; ".join(parts)


def _cut_captions(model):
    """A warning for each caption of the last generation longer than the text encoder reads (it reads the first
    max_words words and drops the rest)."""
    limit = _limits_of(model)["max_words"]
    plan = model.last_plan or {}
    out = []
    for segment in plan.get("segments", []):
        if model.info["reads_sentences"]:
            pieces = len(model.sentence_token_ids(segment["prompt"]))
            if pieces > limit:
                out.append(f"warning: '{' '.join(segment['prompt'].split()[:6])} ...' is {pieces} word pieces long and "
                           f"the text encoder reads {limit}, so its end is ignored; shorten it or split it into "
                           f"clauses (then, ;)")
            continue
        ids = model.encode_prompt(segment["prompt"])
        if len(ids) <= limit:
            continue
        words = _words_read(model, segment["prompt"], ids)
        out.append(f"warning: '{' '.join(words[:6])} ...' has {len(ids)} words and the text encoder reads {limit}, "
                   f"so '{' '.join(words[limit:])}' is ignored; shorten it or split it into clauses (then, ;)")
    return out


def _words_read(model, caption, ids):
    """The caption's words one per id, as written: the vocabulary's word, or for the words it lacks (listed in
    order by word_mappings) the word the user wrote."""
    vocabulary = model.vocabulary
    words = [vocabulary[i] for i in ids]
    at = 0
    for mapping in model.word_mappings(caption):
        read = mapping["mapped_to"] or "<unk>"
        at = next((k for k in range(at, len(words)) if words[k] == read), len(words))
        if at < len(words):
            words[at] = mapping["word"]
            at += 1
    return words


def report_level(report):
    """The Blender report type of an operator's report: 'WARNING' when the coverage report warns."""
    return 'WARNING' if "warning: " in report else 'INFO'


def action_name(prompt, index=0, count=1):
    name = " ".join(prompt.split())[:56] or "unconditional"
    return name if count == 1 else f"{name} #{index + 1}"


def decode(features, skeleton, foot_contacts=True):
    """Joint positions (T, 22, 3) in reference axes, feet pinned where the contact channels
    (L_ankle, L_foot, R_ankle, R_foot) say so."""
    joints = native.features_to_joints(features)
    if foot_contacts:
        joints = native.pin_feet(joints, np.asarray(features)[:, native.feature_slice("foot_contact")])
    return joints


def apply_features(scene, binding, features, name, foot_contacts=True, match_scene_fps=True):
    """Key one motion (frames, 263) onto the bound armature as a new action named `name`; foot_contacts: the
    foot cleanup (planted feet held, the pelvis height settled onto the rig's floor)."""
    joints = decode(features, binding.skeleton, False)
    contacts = np.asarray(features)[:, native.feature_slice("foot_contact")]
    return key_joints(scene, binding, joints, name, binding.skeleton.fps, match_scene_fps=match_scene_fps,
                      contacts=contacts, feet_on_floor=foot_contacts, pin_feet=foot_contacts)
