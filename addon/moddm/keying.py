"""Joint positions -> the native rig-pose stage -> pose-bone keys, written as whole F-curves at once."""
import bpy
import numpy as np

from . import native
from .compat import SLOTTED_ACTIONS, assign_action
from .native import ModdmError

_LINEAR = 1  # index of 'LINEAR' in the keyframe interpolation enum (CONSTANT, LINEAR, BEZIER, ...)


def resample(joints, source_fps, target_fps):
    """Linear resampling of (T, J, 3) positions from source_fps to target_fps (the last frame may be dropped
    when the duration is not a whole number of target frames)."""
    if source_fps == target_fps:
        return joints
    frames = joints.shape[0]
    count = int(np.floor((frames - 1) * target_fps / source_fps + 1e-9)) + 1
    t = np.arange(count) * (source_fps / target_fps)
    i = np.minimum(np.floor(t).astype(int), frames - 2)
    w = (t - i)[:, None, None]
    return joints[i] * (1.0 - w) + joints[i + 1] * w


def solve(binding, joints, contacts=None, feet_on_floor=False, pin_feet=False):
    """The native rig-pose stage for the bound rig: Blender pose-bone quaternions (T, 4) per mapped joint and
    locations (T, 3) per located joint. A rig other than an exact one stands where it was at rest, its planted
    feet (contacts, else the lower foot) on its own floor (the lowest point of its feet at rest); feet_on_floor:
    frame by frame (the foot cleanup's pelvis height), not only on average; pin_feet: hold planted feet first
    (the cleanup's foot IK). Sets binding.offset (the world offset of the keyed motion), binding.joints (the
    joints as posed) and binding.follower_rotations ({bone name: (T, 4)} of the preset's followers)."""
    joints = np.ascontiguousarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (binding.skeleton.count, 3) or joints.shape[0] < 1:
        raise ModdmError(f"joint positions must have shape (frames, {binding.skeleton.count}, 3), got {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise ModdmError("joint positions contain NaN or infinity")
    try:
        pose = binding.rig.pose(joints, None if contacts is None else np.asarray(contacts, dtype=np.float64),
                                pin_feet, feet_on_floor)
    except (RuntimeError, ValueError) as error:
        raise ModdmError(f"pose solve failed: {error}") from None
    binding.offset = np.array(pose["offset"])
    binding.joints = pose["joints"]
    binding.follower_rotations = dict(zip(binding.followers, pose["follower_rotations"]))
    rotations = {j: q for j, q in zip(binding.bone_joints, pose["rotations"])}
    locations = {j: v for j, v in zip(binding.bone_joints, pose["locations"]) if v is not None}
    return rotations, locations


def new_action(obj, name):
    """A new action assigned to obj; the action it had is kept (fake user) rather than overwritten.
    Returns (action, fcurve factory (data_path, index, group) -> FCurve)."""
    data = obj.animation_data or obj.animation_data_create()
    if data.action is not None:
        data.action.use_fake_user = True
    action = bpy.data.actions.new(name)
    action.use_fake_user = True
    if SLOTTED_ACTIONS:
        slot = action.slots.new(id_type='OBJECT', name=obj.name)
        strip = action.layers.new("Layer").strips.new(type='KEYFRAME')
        channelbag = strip.channelbag(slot, ensure=True)
        groups = {}

        def new_fcurve(path, index, group):
            curve = channelbag.fcurves.new(path, index=index)
            if group not in groups:
                groups[group] = channelbag.groups.new(group)
            curve.group = groups[group]
            return curve
    else:
        action.id_root = 'OBJECT'

        def new_fcurve(path, index, group):
            return action.fcurves.new(path, index=index, action_group=group)
    assign_action(data, action)
    return action, new_fcurve


def write_curve(curve, frames, values):
    count = len(frames)
    curve.keyframe_points.add(count)
    co = np.empty(2 * count, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    curve.keyframe_points.foreach_set('co', co)
    curve.keyframe_points.foreach_set('interpolation', np.full(count, _LINEAR, dtype=np.int32))
    curve.update()


def write_pose(obj, name, frames, rotations, locations, properties=()):
    """One new action keying rotation_quaternion ({bone name: (T, 4)}) and location ({bone name: (T, 3)})
    on the given frames, and properties ((bone name, custom property, value)) held from the first frame."""
    action, new_fcurve = new_action(obj, name)
    for bone_name, quaternions in rotations.items():
        obj.pose.bones[bone_name].rotation_mode = 'QUATERNION'
        path = f'pose.bones["{bone_name}"].rotation_quaternion'
        for i in range(4):
            write_curve(new_fcurve(path, i, bone_name), frames, quaternions[:, i])
    for bone_name, values in locations.items():
        path = f'pose.bones["{bone_name}"].location'
        for i in range(3):
            write_curve(new_fcurve(path, i, bone_name), frames, values[:, i])
    for bone_name, prop, value in properties:
        write_curve(new_fcurve(f'pose.bones["{bone_name}"]["{prop}"]', 0, bone_name), frames[:1], [value])
    return action


def key_joints(scene, binding, joints, name, source_fps, frame_start=1, match_scene_fps=True, contacts=None,
               feet_on_floor=False, pin_feet=False):
    """Key (T, 22, 3) reference-axis joint positions onto the bound armature as a new action.
    match_scene_fps: set the scene to the motion's rate (one key per motion frame); otherwise resample
    the motion to the scene's rate. Sets the scene frame range to the motion. contacts: (T, 4) foot-contact
    channels of the motion, which say where the feet stand on the rig's floor (feet_on_floor: frame by frame) and,
    with pin_feet, which feet the cleanup holds."""
    if match_scene_fps:
        scene.render.fps, scene.render.fps_base = int(source_fps), 1.0
    else:
        scene_fps = scene.render.fps / scene.render.fps_base
        if pin_feet and contacts is not None and scene_fps != source_fps:  # the cleanup works at the motion's rate
            joints, pin_feet = native.pin_feet(joints, contacts), False
        if contacts is not None:
            contacts = resample(np.asarray(contacts, dtype=np.float64)[:, :, None], source_fps, scene_fps)[:, :, 0]
        joints = resample(joints, source_fps, scene_fps)
    rotations, locations = solve(binding, joints, contacts, feet_on_floor, pin_feet)
    frames = frame_start + np.arange(joints.shape[0], dtype=np.float64)
    action = write_pose(binding.object, name, frames,
                        dict({binding.mapping[j]: q for j, q in rotations.items()}, **binding.follower_rotations),
                        {binding.mapping[j]: v for j, v in locations.items()}, binding.properties)
    action["moddm_offset"] = [float(v) for v in binding.offset]
    scene.frame_start, scene.frame_end = frame_start, frame_start + joints.shape[0] - 1
    return action
