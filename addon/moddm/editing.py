"""Editing motion already on a rig: continue it, fill a gap, regenerate a frame range. The real motion (read back
from the rig) is given to the generator as tokens around the new part; the result is spliced so the kept frames
stay exactly as they were (but for a short blend next to the new motion) and keyed as a new action."""
from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import generation, native
from .native import ModdmError



def blend_frames():
    """Kept frames next to the new motion that fade into it (the native splice's own number)."""
    return int(native.require("SPLICE_BLEND_FRAMES"))


@dataclass
class Edit:
    """Real joints (frames, 22, 3), reference axes, 20 fps, around a new part of `seconds`; the timeline starts
    at scene frame `first_frame`. new_frames: the exact length the new part must have (regenerating a range
    keeps the frames after it in place), None to take what the model makes of `seconds`."""
    before: Optional[np.ndarray]
    after: Optional[np.ndarray]
    seconds: float
    first_frame: int
    name: str
    new_frames: Optional[int] = None

    def features(self):
        """(before, after) features for the generator: one row per given frame."""
        return tuple(None if joints is None else joints_features(joints) for joints in (self.before, self.after))

    @property
    def context_seconds(self):
        return sum(len(j) for j in (self.before, self.after) if j is not None) / float(native.require("FPS"))


def joints_features(joints):
    """HumanML3D features with one row per frame (the codec's last row needs the next frame: extrapolated)."""
    joints = np.asarray(joints, dtype=np.float64)
    extended = np.concatenate([joints, 2.0 * joints[-1:] - joints[-2:-1]])
    return np.asarray(native.require("joints_to_features")(np.ascontiguousarray(extended)), dtype=np.float32)


def check_part(joints, what):
    """A given part of at least one token (4 frames at 20 fps); None or empty passes through as None."""
    if joints is None or len(joints) == 0:
        return None
    per_token = int(native.require("FRAMES_PER_TOKEN"))
    fps = int(native.require("FPS"))
    if len(joints) < per_token:
        raise ModdmError(f"{what} is {len(joints)} frame(s) at {fps} fps, shorter than one token ({per_token} frames, "
                         f"{per_token / fps:.2f} s): make it longer or include it in the new part")
    return joints


def _retime(joints, count):
    """Linear resampling of (K, 22, 3) to `count` frames spanning the same first and last frame."""
    if len(joints) == count:
        return joints
    t = np.linspace(0.0, len(joints) - 1.0, count)
    i = np.minimum(np.floor(t).astype(int), len(joints) - 2)
    w = (t - i)[:, None, None]
    return joints[i] * (1.0 - w) + joints[i + 1] * w


def splice(edit, features, plan, skeleton, foot_contacts=True):
    """Joints (frames, 22, 3) of the whole new action from one generated timeline (frames, 263): the real frames
    before and after, the new part between them (turned and shifted to continue them), blended at the seams."""
    timeline = native.features_to_joints(features)
    bf, af = int(plan["before_frames"]), int(plan["after_frames"])
    begin, end = (int(x) for x in plan["new_frames"])
    before = edit.before[len(edit.before) - bf:] if bf else None
    after = edit.after[:af] if af else None
    spliced = np.asarray(native.require("splice_motion")(
        np.ascontiguousarray(timeline), before=None if before is None else np.ascontiguousarray(before),
        after=None if after is None else np.ascontiguousarray(after)), dtype=np.float64)
    if foot_contacts:  # only the new frames are cleaned up: the kept ones stay as they were
        contacts = np.zeros((len(spliced), 4), dtype=np.float32)
        contacts[begin:end] = np.asarray(features)[begin:end, native.feature_slice("foot_contact")]
        spliced = native.pin_feet(spliced, contacts)
    if edit.new_frames is not None and edit.new_frames != end - begin:
        lo, hi = begin - (1 if bf else 0), end + (1 if af else 0)
        middle = _retime(spliced[lo:hi], edit.new_frames + (hi - lo) - (end - begin))
        spliced = np.concatenate([spliced[:lo], middle, spliced[hi:]])
    parts = [edit.before[:len(edit.before) - bf] if edit.before is not None else None, spliced,
             edit.after[af:] if edit.after is not None else None]
    return np.concatenate([p for p in parts if p is not None and len(p)])


def run(edit, request, model_dir, progress=None):
    """Worker-thread part (no bpy): generate the new part (request's seconds or segments) around the given
    motion. Returns (features (variations, frames, 263), the generator's last_plan)."""
    before, after = edit.features()
    plan = {}
    features = generation.generate(request, model_dir, progress, before=before, after=after, plan=plan)
    return features, plan
