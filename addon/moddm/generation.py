"""Text -> motion features through the native Generator, and features -> keyed action; no UI here, so the
operators and the batch script call the same functions."""
import os
import threading
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from . import native
from .contacts import pin_feet
from .keying import key_joints
from .native import ModdmError

_generators = {}
_generating = threading.Lock()  # one native Generator is not for concurrent use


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
    if model_dir not in _generators:
        try:
            _generators[model_dir] = cls(model_dir)
        except (RuntimeError, ValueError) as error:
            raise ModdmError(f"could not load the model in '{model_dir}': {error}") from None
    return _generators[model_dir]


def _float_or_none(value):
    return None if value is None else float(value)


def limits(model_dir):
    """The model's duration limits (gen.info['limits']): min_seconds, max_seconds (whole timeline),
    window_seconds (one sampling window), context_seconds, min_tokens, max_tokens, frames_per_token."""
    return dict(generator(model_dir).info["limits"])


def sampling_defaults(model_dir):
    """The sampling settings the model was tuned with (guidance, truncation)."""
    return dict(generator(model_dir).info.get("sampling", {}))


# Durations are float properties: 9.8 s is stored as 9.800000190734863.
_TOLERANCE = 1e-4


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

    @property
    def total_seconds(self):
        return sum(s for _, s in self.segments) if self.segments else self.seconds

    @property
    def label(self):
        """A name for what is generated: the prompt, or the segments' captions joined by 'then'."""
        return self.prompt if not self.segments else ", then ".join(c for c, _ in self.segments)

    def validate(self, limits=None, context_seconds=0.0):
        """The request with a stripped prompt, or a ModdmError saying what is wrong. limits: the model's
        (generation.limits); without them only the model itself checks the duration. context_seconds: motion
        given around the new part (continuing or in-betweening), which counts towards the longest timeline and
        lets the new part be shorter than the shortest motion."""
        prompt = (self.prompt or "").strip()
        segments = None
        if self.segments:
            segments = []
            for i, (caption, seconds) in enumerate(self.segments, start=1):
                caption = (caption or "").strip()
                if not caption:
                    raise ModdmError(f"segment {i} has no caption: describe its motion or remove the row")
                if not seconds > 0.0:
                    raise ModdmError(f"segment {i} ('{caption}') needs a positive duration (got {seconds} s)")
                segments.append((caption, float(seconds)))
        elif not prompt:
            raise ModdmError("the prompt is empty: describe the motion, e.g. 'a person walks forward'")
        seconds = sum(s for _, s in segments) if segments else self.seconds
        if not (seconds > 0.0):
            raise ModdmError(f"the duration must be positive (got {seconds} s)")
        if limits is not None:
            shortest, longest = float(limits["min_seconds"]), float(limits["max_seconds"])
            if seconds + context_seconds > longest + _TOLERANCE:
                what = "with the motion around it " if context_seconds > 0.0 else ""
                raise ModdmError(f"the duration {seconds + context_seconds:.1f} s {what}is longer than the "
                                 f"model's {longest:g} s")
            if context_seconds <= 0.0 and seconds < shortest - _TOLERANCE:
                raise ModdmError(f"the duration {seconds:.2f} s is shorter than the model's {shortest:g} s")
        if self.variations < 1:
            raise ModdmError("ask for at least one variation")
        if self.steps is not None and self.steps < 1:
            raise ModdmError("use at least one diffusion step (or none given: all of the model's)")
        if self.guidance is not None and self.guidance < 0.0:
            raise ModdmError("the guidance scale cannot be negative")
        if self.truncation is not None and not 0.0 < self.truncation <= 1.0:
            raise ModdmError(f"the truncation must be in (0, 1] (got {self.truncation})")
        return Request(prompt, float(self.seconds), int(self.variations), _float_or_none(self.guidance),
                       None if self.steps is None else int(self.steps), int(self.seed),
                       _float_or_none(self.truncation), segments)


def generate(request, model_dir, progress=None, before=None, after=None, plan=None):
    """Features (variations, frames, 263) of the whole timeline. before / after: (frames, 263) features the new
    motion continues / leads into. plan: a dict that receives the generator's last_plan. progress(done, total)
    -> bool; False cancels (ModdmError)."""
    callback = progress if progress is not None else (lambda done, total: True)
    with _generating:
        model = generator(model_dir)
        context = sum(len(f) for f in (before, after) if f is not None) / float(native.require("FPS"))
        request = request.validate(dict(model.info["limits"]), context)
        kwargs = dict(segments=request.segments) if request.segments else dict(seconds=request.seconds)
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
    """How the model splits a prompt into (caption, seconds) segments, or None while the model is not loaded
    or busy (the panel must not wait for either)."""
    model = _generators.get(model_dir)
    if model is None or not _generating.acquire(blocking=False):
        return None
    try:
        return [(str(c), float(s)) for c, s in model.clauses(prompt, float(seconds))]
    except (RuntimeError, ValueError):
        return None
    finally:
        _generating.release()


def loaded_limits(model_dir):
    """The model's limits if it is loaded already, else None (for drawing)."""
    model = _generators.get(model_dir)
    return None if model is None else dict(model.info["limits"])


def word_report(model_dir):
    """How the last prompt's words outside the model's vocabulary were read, then what the model never or rarely saw
    in training (the coverage report: "warning: 'cartwheel' never appears in this model's training captions; ...";
    "" when all were known and common)."""
    model = generator(model_dir)
    mappings = getattr(model, "last_word_mappings", [])
    words = [f"'{m['word']}' as '{m['mapped_to']}'" if m["mapped_to"] not in ("", "<unk>") else f"'{m['word']}' unknown"
             for m in mappings]
    parts = [f"words read: {', '.join(words)}"] if words else []
    for clause in getattr(model, "last_coverage", []):
        parts += [f"{w['severity']}: {w['message']}" for w in clause["words"] if w["message"]]
    return "; ".join(parts)


def report_level(report):
    """The Blender report type of an operator's report: 'WARNING' when the coverage report warns."""
    return 'WARNING' if "warning: " in report else 'INFO'


def action_name(prompt, index=0, count=1):
    name = " ".join(prompt.split())[:56]
    return name if count == 1 else f"{name} #{index + 1}"


def decode(features, skeleton, foot_contacts=True):
    """Joint positions (T, 22, 3) in reference axes, feet pinned where the contact channels
    (L_ankle, L_foot, R_ankle, R_foot) say so."""
    joints = native.features_to_joints(features)
    if foot_contacts:
        joints = pin_feet(joints, np.asarray(features)[:, native.feature_slice("foot_contact")], skeleton)
    return joints


def apply_features(scene, binding, features, name, foot_contacts=True, match_scene_fps=True):
    """Key one motion (frames, 263) onto the bound armature as a new action named `name`."""
    joints = decode(features, binding.skeleton, foot_contacts)
    contacts = np.asarray(features)[:, native.feature_slice("foot_contact")]
    return key_joints(scene, binding, joints, name, binding.skeleton.fps, match_scene_fps=match_scene_fps,
                      contacts=contacts, feet_on_floor=foot_contacts)
