"""A rig's action read back as motion: bone heads sampled frame by frame, as skeleton joint positions in metres
and HumanML3D axes (Y up) at the model's 20 fps, the inverse of keying.key_joints."""
import math
from dataclasses import dataclass

import numpy as np

from . import keying
from .compat import action_slot, assign_action
from .native import H3D_TO_BLENDER, ModdmError, to_h3d


@dataclass
class Motion:
    """joints (T, 22, 3) at `fps`; joints[k] is the pose at scene frame first_frame + k * scene_fps / fps."""
    joints: np.ndarray
    fps: int
    first_frame: int
    scene_fps: float
    action_name: str


def action_frames(action):
    """(first, last) whole scene frames an action keys."""
    start, end = action.frame_range
    first, last = int(math.ceil(start - 1e-6)), int(math.floor(end + 1e-6))
    return first, max(first, last)


def current_action(obj):
    data = obj.animation_data
    action = data.action if data is not None else None
    if action is None:
        raise ModdmError(f"armature '{obj.name}' has no action: generate or key one first")
    return action


def _assign(obj, action):
    """Put `action` on obj; returns what to give _restore afterwards."""
    data = obj.animation_data or obj.animation_data_create()
    saved = (data.action, action_slot(data))
    if data.action != action:
        assign_action(data, action)
    return saved


def _restore(obj, saved):
    data = obj.animation_data
    if (data.action, action_slot(data)) != saved:
        assign_action(data, *saved)


def _pose_joints(obj, binding, order):
    """(22, 3) world-space joint positions of the evaluated pose, in Blender axes. Unmapped joints follow their
    parent's bone rotation from the rest offsets the binding solves against."""
    world = np.array(obj.matrix_world)
    world_rotation = np.array(obj.matrix_world.to_3x3().normalized())
    skeleton = binding.skeleton
    out = np.zeros((skeleton.count, 3))
    turns = {}
    for j in order:
        name = binding.mapping.get(j)
        if name is not None:
            bone = obj.pose.bones[name]
            out[j] = (world @ np.append(np.array(obj.pose.bones[binding.places[j]].head), 1.0))[:3]
            posed = world_rotation @ np.array(bone.matrix.to_3x3().normalized())
            rest = world_rotation @ np.array(bone.bone.matrix_local.to_3x3().normalized())
            turns[j] = posed @ rest.T  # world-space rotation of this bone from its rest
        else:
            p = skeleton.parents[j]
            offset = binding.rest[j] - binding.rest[p]  # reference axes, reference bone length
            offset_world = H3D_TO_BLENDER @ offset * binding.scale
            turns[j] = turns[p]
            out[j] = out[p] + turns[p] @ offset_world
    return out


def read_action(scene, binding, action=None, frames=None):
    """The bound rig's motion under `action` (default: its current one) over `frames` (first, last) scene frames
    (default: the action's range), resampled to the skeleton's 20 fps. Scene frame, assigned action and slot are
    restored afterwards."""
    obj = binding.object
    action = action if action is not None else current_action(obj)
    first, last = action_frames(action)
    if frames is not None:
        lo, hi = int(frames[0]), int(frames[1])
        if lo > hi:
            raise ModdmError(f"frame range {lo}-{hi} is empty: the first frame must not be after the last")
        if lo < first or hi > last:
            raise ModdmError(f"frames {lo}-{hi} are outside action '{action.name}' (frames {first}-{last})")
        first, last = lo, hi
    skeleton = binding.skeleton
    order = sorted(range(skeleton.count), key=lambda j: _depth(skeleton.parents, j))
    saved_frame, saved_sub = scene.frame_current, scene.frame_subframe
    saved = _assign(obj, action)
    try:
        world = np.empty((last - first + 1, skeleton.count, 3))
        for k, frame in enumerate(range(first, last + 1)):
            scene.frame_set(frame)
            world[k] = _pose_joints(obj, binding, order)
    finally:
        _restore(obj, saved)
        scene.frame_set(saved_frame, subframe=saved_sub)
    if "moddm_offset" in action:  # where keying put the motion on this rig (its rest place and floor)
        world -= np.asarray(action["moddm_offset"], dtype=np.float64)
    joints = to_h3d(world) / binding.scale
    scene_fps = scene.render.fps / scene.render.fps_base
    if len(joints) > 1:
        joints = keying.resample(joints, scene_fps, skeleton.fps)
    return Motion(joints, skeleton.fps, first, scene_fps, action.name)


def retarget(scene, source, target, action=None):
    """The source rig's action (default: its current one) read back as joints and put onto the target rig as a new
    action, over the same scene frames; the source rig and its action are left as they were."""
    motion = read_action(scene, source, action)
    name = f"{motion.action_name} on {target.object.name}"
    return keying.key_joints(scene, target, motion.joints, name, motion.fps, frame_start=motion.first_frame,
                             match_scene_fps=False)


def _depth(parents, j):
    depth = 0
    while parents[j] >= 0:
        j, depth = parents[j], depth + 1
    return depth
