"""Text -> motion features through the native Generator, and features -> keyed action; no UI here, so the
operators and the batch script call the same functions."""
import os
import threading
from dataclasses import dataclass
from typing import Optional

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


@dataclass
class Request:
    prompt: str
    seconds: float = 4.0
    variations: int = 1
    guidance: Optional[float] = None  # None: the model's tuned default
    steps: int = 100
    seed: int = 0
    truncation: Optional[float] = None  # None: the model's tuned default

    def validate(self):
        """The request with a stripped prompt, or a ModdmError saying what is wrong."""
        prompt = (self.prompt or "").strip()
        if not prompt:
            raise ModdmError("the prompt is empty: describe the motion, e.g. 'a person walks forward'")
        fps = int(native.require("FPS"))
        max_frames = int(getattr(native.module(), "MAX_FRAMES", 196))
        if not (self.seconds > 0.0):
            raise ModdmError(f"the duration must be positive (got {self.seconds} s)")
        if self.seconds * fps > max_frames + 1e-6:
            raise ModdmError(f"the duration {self.seconds} s is longer than the model's {max_frames / fps:.1f} s")
        if self.variations < 1:
            raise ModdmError("ask for at least one variation")
        if self.steps < 1:
            raise ModdmError("use at least one diffusion step")
        if self.guidance is not None and self.guidance < 0.0:
            raise ModdmError("the guidance scale cannot be negative")
        if self.truncation is not None and not 0.0 < self.truncation <= 1.0:
            raise ModdmError(f"the truncation must be in (0, 1] (got {self.truncation})")
        return Request(prompt, float(self.seconds), int(self.variations), _float_or_none(self.guidance),
                       int(self.steps), int(self.seed), _float_or_none(self.truncation))


def generate(request, model_dir, progress=None):
    """Features (variations, frames, 263). progress(done, total) -> bool; False cancels (ModdmError)."""
    request = request.validate()
    callback = progress if progress is not None else (lambda done, total: True)
    with _generating:
        model = generator(model_dir)
        try:
            features = model.generate(request.prompt, seconds=request.seconds, steps=request.steps,
                                      guidance=request.guidance, seed=request.seed, count=request.variations,
                                      truncation=request.truncation, progress=callback)
        except (RuntimeError, ValueError) as error:
            raise ModdmError(f"generation failed: {error}") from None
    return np.asarray(features, dtype=np.float32)


def word_report(model_dir):
    """How the last prompt's words outside the model's vocabulary were read ("" when all were known)."""
    mappings = getattr(generator(model_dir), "last_word_mappings", [])
    words = [f"'{m['word']}' as '{m['mapped_to']}'" if m["mapped_to"] not in ("", "<unk>") else f"'{m['word']}' unknown"
             for m in mappings]
    return f"words read: {', '.join(words)}" if words else ""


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
    return key_joints(scene, binding, joints, name, binding.skeleton.fps, match_scene_fps=match_scene_fps)
